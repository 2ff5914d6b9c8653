//! The posterior: a prior and a likelihood over the same named parameters, kept apart
//! (tempering and the evidence need them separately). Likelihood evaluations run in
//! batches through its evaluation [`Stack`](crate::layers::Stack): counting and checking,
//! the run journal, panic containment, over a backend ([`backend_for`]; the rayon pool for
//! most models).

use crate::batch::{Evaluator, Outcome, Quantity, backend_for};
use crate::failures::Failures;
use crate::journal::Journal;
use crate::layers::{Stack, stack};
use crate::rng::Stream;
use crate::{Error, Likelihood, Prior};
use std::sync::Arc;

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
    layers: Stack,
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
        let layers = stack(backend_for(likelihood.as_ref()));
        Ok(Posterior { prior, likelihood, names, layers })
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

    /// Run likelihood evaluations on `backend` from now on, under the same layers (the
    /// default is [`backend_for`] the likelihood).
    pub fn set_evaluator(&mut self, backend: Box<dyn Evaluator>) {
        self.layers.inner_mut().inner_mut().0 = backend;
    }

    /// Log-likelihoods of a batch of θ, in order, through the evaluator; `done` is called
    /// once per finished evaluation (for progress). Every point is counted; a failed
    /// evaluation (error, panic, NaN) gives −∞ and is counted as a failure, never
    /// aborting the run.
    pub fn ln_likelihood_batch(&self, thetas: &[Vec<f64>], done: &(dyn Fn() + Sync)) -> Vec<f64> {
        let outs = self.evaluate(Quantity::LnLikelihood, thetas, done);
        outs.into_iter().map(|o| o.map_or(f64::NEG_INFINITY, |v| v[0])).collect()
    }

    /// Log-likelihood of one θ (a batch of one).
    pub fn ln_likelihood(&self, theta: &[f64]) -> f64 {
        self.ln_likelihood_batch(&[theta.to_vec()], &|| {})[0]
    }

    /// Answer evaluations from `journal` and record new ones in it (`None`: detach). The
    /// sampler driver attaches the journal of a checkpointed run for the run's length.
    pub fn set_journal(&self, journal: Option<Arc<Journal>>) {
        self.layers.inner().set_journal(journal);
    }

    /// The batch through the layers; every result checked (a failure is an `Err`).
    fn evaluate(&self, what: Quantity, points: &[Vec<f64>], done: &(dyn Fn() + Sync)) -> Vec<Outcome> {
        self.layers.evaluate_batch(self.likelihood.as_ref(), what, points, &|_, _| done())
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
        self.evaluate(Quantity::ModelOutputs, ms, done).into_iter().map(Result::ok).collect()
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
        self.layers.counts()
    }

    /// Restore counts (when resuming from a checkpoint).
    pub fn set_counts(&self, c: EvalCounts) {
        self.layers.set_counts(c)
    }

    /// Why the model was unavailable, if an evaluation found it so: the sampler driver then
    /// stops the run before keeping the step (its results would count the model's absence
    /// as the parameters' failure).
    pub fn unavailable(&self) -> Option<String> {
        self.layers.unavailable()
    }

    /// The message of the first failed evaluation, if any.
    pub fn first_failure(&self) -> Option<String> {
        self.failures().first
    }

    /// The failed evaluations of this process so far (not restored on a resume): the first
    /// one's message and the count per reason.
    pub fn failures(&self) -> Failures {
        self.layers.failures()
    }
}
