//! The posterior: a prior and a likelihood over the same named parameters, kept apart
//! (tempering and the evidence need them separately), with evaluation counting. Likelihood
//! evaluations run in batches through its [`Evaluator`] (the rayon pool by default); while a
//! [`Journal`] is attached, journaled points are answered from it and slow new ones recorded.

use crate::batch::{Concurrent, Evaluator, Outcome, Quantity, Threads};
use crate::failures::Failures;
use crate::journal::Journal;
use crate::rng::Stream;
use crate::{Error, Likelihood, ModelError, Prior};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, RwLock};
use std::time::Instant;

/// Evaluations are journaled while a batch takes at least this long per finished point
/// (wall time): a write costs a few microseconds, so cheap models are not journaled.
const JOURNAL_MIN_SECONDS: f64 = 1e-4;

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
    evaluator: Box<dyn Evaluator>,
    journal: RwLock<Option<Arc<Journal>>>,
    evaluations: AtomicU64,
    failures: AtomicU64,
    failed: Mutex<Failures>,
    /// The first [`ModelError::Unavailable`] met: the run must stop (see [`Self::unavailable`]).
    unavailable: Mutex<Option<String>>,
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
        // A likelihood that asks for its own number of evaluations in flight (a remote
        // model) gets them on threads of their own; everything else runs in the rayon pool.
        let evaluator: Box<dyn Evaluator> = match likelihood.concurrency() {
            Some(workers) => Box::new(Concurrent { workers }),
            None => Box::new(Threads),
        };
        Ok(Posterior {
            prior,
            likelihood,
            names,
            evaluator,
            journal: RwLock::new(None),
            evaluations: AtomicU64::new(0),
            failures: AtomicU64::new(0),
            failed: Mutex::new(Failures::default()),
            unavailable: Mutex::new(None),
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

    /// Run likelihood evaluations through `evaluator` from now on (the default is
    /// [`Threads`], the current rayon pool, or [`Concurrent`] for a likelihood with its own
    /// [`concurrency`](Likelihood::concurrency)).
    pub fn set_evaluator(&mut self, evaluator: Box<dyn Evaluator>) {
        self.evaluator = evaluator;
    }

    /// Log-likelihoods of a batch of θ, in order, through the evaluator; `done` is called
    /// once per finished evaluation (for progress). Every point is counted; a failed
    /// evaluation (error, panic, NaN) gives −∞ and is counted as a failure, never
    /// aborting the run.
    pub fn ln_likelihood_batch(&self, thetas: &[Vec<f64>], done: &(dyn Fn() + Sync)) -> Vec<f64> {
        let outs = self.evaluate(Quantity::LnLikelihood, thetas, done);
        outs.into_iter()
            .map(|o| match o {
                Ok(v) if v.len() == 1 && !v[0].is_nan() => v[0],
                Ok(v) if v.len() == 1 => self.fail("log-likelihood is NaN".into()),
                Ok(v) => self.fail(format!("{} values where one log-likelihood was expected", v.len())),
                Err(e) => self.fail_with(&e),
            })
            .collect()
    }

    /// Log-likelihood of one θ (a batch of one).
    pub fn ln_likelihood(&self, theta: &[f64]) -> f64 {
        self.ln_likelihood_batch(&[theta.to_vec()], &|| {})[0]
    }

    /// Answer evaluations from `journal` and record new ones in it (`None`: detach). The
    /// sampler driver attaches the journal of a checkpointed run for the run's length.
    pub fn set_journal(&self, journal: Option<Arc<Journal>>) {
        *self.journal.write().unwrap_or_else(|p| p.into_inner()) = journal;
    }

    fn evaluate(&self, what: Quantity, points: &[Vec<f64>], done: &(dyn Fn() + Sync)) -> Vec<Outcome> {
        self.evaluations.fetch_add(points.len() as u64, Ordering::Relaxed);
        let lik = self.likelihood.as_ref();
        let journal = self.journal.read().unwrap_or_else(|p| p.into_inner()).clone();
        let Some(journal) = journal else {
            let outs = self.evaluator.evaluate_batch(lik, what, points, &|_, _| done());
            assert_eq!(outs.len(), points.len(), "the evaluator returned a result per point");
            return outs;
        };
        // Journaled points first (an evaluation is a pure function of its point), then the
        // rest through the evaluator, each recorded as it finishes.
        let mut outs: Vec<Option<Outcome>> = if journal.is_empty() {
            (0..points.len()).map(|_| None).collect()
        } else {
            points.iter().map(|x| journal.get(what, x).map(Ok)).collect()
        };
        let missing: Vec<usize> = (0..points.len()).filter(|&i| outs[i].is_none()).collect();
        for _ in 0..points.len() - missing.len() {
            done();
        }
        if !missing.is_empty() {
            let picked: Vec<Vec<f64>>;
            let xs: &[Vec<f64>] = if missing.len() == points.len() {
                points
            } else {
                picked = missing.iter().map(|&i| points[i].clone()).collect();
                &picked
            };
            let start = Instant::now();
            let finished = AtomicU64::new(0);
            let new = self.evaluator.evaluate_batch(lik, what, xs, &|i, o| {
                let k = finished.fetch_add(1, Ordering::Relaxed) + 1;
                if let Ok(v) = o
                    && start.elapsed().as_secs_f64() >= JOURNAL_MIN_SECONDS * k as f64
                {
                    journal.record(what, &xs[i], v);
                }
                done();
            });
            assert_eq!(new.len(), xs.len(), "the evaluator returned a result per point");
            for (i, o) in missing.into_iter().zip(new) {
                outs[i] = Some(o);
            }
        }
        outs.into_iter().map(|o| o.expect("every point answered")).collect()
    }

    /// A failed evaluation from its error; an unavailable model is also noted, so that the
    /// sampler driver stops the run.
    fn fail_with(&self, e: &ModelError) -> f64 {
        if let ModelError::Unavailable(m) = e {
            let mut u = self.unavailable.lock().unwrap_or_else(|p| p.into_inner());
            if u.is_none() {
                *u = Some(m.clone());
            }
        }
        self.fail(e.to_string())
    }

    fn fail(&self, msg: String) -> f64 {
        self.failures.fetch_add(1, Ordering::Relaxed);
        self.failed.lock().unwrap_or_else(|p| p.into_inner()).record(&msg);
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

    /// The expensive part at a batch of model parameters (each the first
    /// [`n_model`](Self::n_model) coordinates), in order, through the evaluator: the
    /// model's outputs, or `[ln L(m)]` without a split. Each point is counted as an
    /// evaluation; a failed run (error, panic, non-finite value) is counted and gives `None`.
    pub fn model_outputs_batch(&self, ms: &[Vec<f64>], done: &(dyn Fn() + Sync)) -> Vec<Option<Vec<f64>>> {
        let outs = self.evaluate(Quantity::ModelOutputs, ms, done);
        outs.into_iter()
            .map(|o| match o {
                Ok(v) if v.iter().all(|x| x.is_finite()) => Some(v),
                Ok(v) => {
                    let bad = v.iter().find(|x| !x.is_finite()).copied().unwrap_or(0.0);
                    self.fail(format!("non-finite value {bad}"));
                    None
                }
                Err(e) => {
                    self.fail_with(&e);
                    None
                }
            })
            .collect()
    }

    /// The expensive part at one point (a batch of one).
    pub fn model_outputs(&self, m: &[f64]) -> Option<Vec<f64>> {
        self.model_outputs_batch(&[m.to_vec()], &|| {}).pop().flatten()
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

    /// Why the model was unavailable, if an evaluation found it so: the sampler driver then
    /// stops the run before keeping the step (its results would count the model's absence
    /// as the parameters' failure).
    pub fn unavailable(&self) -> Option<String> {
        self.unavailable.lock().unwrap_or_else(|p| p.into_inner()).clone()
    }

    /// The message of the first failed evaluation, if any.
    pub fn first_failure(&self) -> Option<String> {
        self.failures().first
    }

    /// The failed evaluations of this process so far (not restored on a resume): the first
    /// one's message and the count per reason.
    pub fn failures(&self) -> Failures {
        self.failed.lock().unwrap_or_else(|p| p.into_inner()).clone()
    }
}
