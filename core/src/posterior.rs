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
