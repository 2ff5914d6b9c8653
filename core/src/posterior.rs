//! The posterior: a prior and a likelihood over the same named parameters, kept apart
//! (tempering and the evidence need them separately), with evaluation counting.

use crate::rng::Stream;
use crate::{Error, Likelihood, Prior};
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};

/// How many likelihood evaluations ran and how many failed.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct EvalCounts {
    pub evaluations: u64,
    pub failures: u64,
}

impl std::ops::Sub for EvalCounts {
    type Output = EvalCounts;
    fn sub(self, o: EvalCounts) -> EvalCounts {
        EvalCounts { evaluations: self.evaluations - o.evaluations, failures: self.failures - o.failures }
    }
}

/// Prior × likelihood over named parameters.
#[derive(Debug)]
pub struct Posterior {
    prior: Box<dyn Prior>,
    likelihood: Box<dyn Likelihood>,
    names: Vec<String>,
    evaluations: AtomicU64,
    failures: AtomicU64,
    first_failure: Mutex<Option<String>>,
}

impl Posterior {
    /// Pair a prior with a likelihood; their parameter names must agree, in order.
    pub fn new(prior: Box<dyn Prior>, likelihood: Box<dyn Likelihood>) -> Result<Self, Error> {
        let names = likelihood.param_names();
        if prior.names() != names.as_slice() {
            return Err(Error::config(
                "prior",
                format!(
                    "prior parameters ({}) differ from the likelihood's ({})",
                    prior.names().join(", "),
                    names.join(", ")
                ),
            ));
        }
        if names.is_empty() {
            return Err(Error::config("prior", "the problem has no parameters"));
        }
        Ok(Posterior {
            prior,
            likelihood,
            names,
            evaluations: AtomicU64::new(0),
            failures: AtomicU64::new(0),
            first_failure: Mutex::new(None),
        })
    }

    /// Parameter names.
    pub fn names(&self) -> &[String] {
        &self.names
    }
    /// Number of parameters.
    pub fn dim(&self) -> usize {
        self.names.len()
    }
    /// The prior.
    pub fn prior(&self) -> &dyn Prior {
        self.prior.as_ref()
    }
    /// The likelihood.
    pub fn likelihood(&self) -> &dyn Likelihood {
        self.likelihood.as_ref()
    }
    /// Log prior density (−∞ outside the support).
    pub fn ln_prior(&self, theta: &[f64]) -> f64 {
        self.prior.ln_pdf(theta)
    }
    /// Whether θ is in the prior's support.
    pub fn in_support(&self, theta: &[f64]) -> bool {
        self.prior.in_support(theta)
    }
    /// A prior draw.
    pub fn sample_prior(&self, rng: &mut Stream) -> Vec<f64> {
        self.prior.sample(rng)
    }

    /// Log-likelihood, counted; a failed evaluation (error, NaN) gives −∞ and is counted
    /// as a failure, never aborting the run.
    pub fn ln_likelihood(&self, theta: &[f64]) -> f64 {
        self.evaluations.fetch_add(1, Ordering::Relaxed);
        match self.likelihood.ln_likelihood(theta) {
            Ok(v) if !v.is_nan() => v,
            Ok(_) => self.fail("log-likelihood is NaN".into()),
            Err(e) => self.fail(e.to_string()),
        }
    }

    fn fail(&self, msg: String) -> f64 {
        self.failures.fetch_add(1, Ordering::Relaxed);
        if let Ok(mut g) = self.first_failure.lock()
            && g.is_none()
        {
            *g = Some(msg);
        }
        f64::NEG_INFINITY
    }

    /// How many leading parameters the expensive part of the likelihood takes (the model's;
    /// all of them when the likelihood has no [`Factored`](crate::Factored) split).
    pub fn n_model(&self) -> usize {
        self.likelihood.factored().map_or(self.names.len(), |f| f.n_model())
    }

    /// Number of values an emulator has to reproduce: the model's outputs, or 1 (ln L
    /// itself) without a split.
    pub fn n_outputs(&self) -> usize {
        self.likelihood.factored().map_or(1, |f| f.n_outputs())
    }

    /// The expensive part at the model parameters `m` (the first [`n_model`](Self::n_model)
    /// coordinates): the model's outputs, or `[ln L(m)]` without a split. Counted as an
    /// evaluation; a failed run (error, non-finite value) is counted and gives `None`.
    pub fn model_outputs(&self, m: &[f64]) -> Option<Vec<f64>> {
        self.evaluations.fetch_add(1, Ordering::Relaxed);
        let out = match self.likelihood.factored() {
            Some(f) => f.outputs(m),
            None => self.likelihood.ln_likelihood(m).map(|v| vec![v]),
        };
        match out {
            Ok(v) if v.iter().all(|x| x.is_finite()) => Some(v),
            Ok(v) => {
                self.fail(format!("non-finite value {}", v.iter().find(|x| !x.is_finite()).copied().unwrap_or(0.0)));
                None
            }
            Err(e) => {
                self.fail(e.to_string());
                None
            }
        }
    }

    /// ln L from the expensive part's values (exact or emulated) and the remaining
    /// parameters `rest` (not counted: it runs no model).
    pub fn ln_likelihood_given(&self, outputs: &[f64], rest: &[f64]) -> f64 {
        let v = match self.likelihood.factored() {
            Some(f) => f.ln_likelihood_given(outputs, rest),
            None => outputs[0],
        };
        if v.is_nan() { f64::NEG_INFINITY } else { v }
    }

    /// A bound on the error of [`ln_likelihood_given`](Self::ln_likelihood_given) when the
    /// values are off by independent errors with these standard deviations.
    pub fn ln_likelihood_error(&self, outputs: &[f64], sd: &[f64], rest: &[f64]) -> f64 {
        match self.likelihood.factored() {
            Some(f) => f.ln_likelihood_error(outputs, sd, rest),
            None => sd[0],
        }
    }

    /// Evaluations and failures so far.
    pub fn counts(&self) -> EvalCounts {
        EvalCounts {
            evaluations: self.evaluations.load(Ordering::Relaxed),
            failures: self.failures.load(Ordering::Relaxed),
        }
    }

    /// Restore counts (when resuming from a checkpoint).
    pub fn set_counts(&self, c: EvalCounts) {
        self.evaluations.store(c.evaluations, Ordering::Relaxed);
        self.failures.store(c.failures, Ordering::Relaxed);
    }

    /// The message of the first failed evaluation, if any.
    pub fn first_failure(&self) -> Option<String> {
        self.first_failure.lock().ok().and_then(|g| g.clone())
    }
}
