//! What a sampler samples: a prior and a log-likelihood, kept apart. The posterior is one
//! target; an emulated posterior (the surrogate's) is another. Log-likelihoods are asked
//! for in batches, so that the posterior's evaluator (threads, MPI) can spread them.

use pisces_core::{EvalCounts, Posterior, Stream};

/// A density prior × likelihood that a sampler can explore.
pub trait Target: Sync {
    /// Parameter names, in vector order.
    fn names(&self) -> &[String];
    /// Number of parameters.
    fn dim(&self) -> usize {
        self.names().len()
    }
    /// Whether θ is in the prior's support.
    fn in_support(&self, theta: &[f64]) -> bool;
    /// Log prior density.
    fn ln_prior(&self, theta: &[f64]) -> f64;
    /// Log-likelihoods of a batch, in order (−∞ for a failed evaluation); `done` is called
    /// once per finished point.
    fn ln_likelihood_batch(&self, thetas: &[Vec<f64>], done: &(dyn Fn() + Sync)) -> Vec<f64>;
    /// A prior draw.
    fn sample_prior(&self, rng: &mut Stream) -> Vec<f64>;
    /// Likelihood evaluations so far (what a stage's diagnostics report).
    fn counts(&self) -> EvalCounts;
}

impl Target for Posterior {
    fn names(&self) -> &[String] {
        Posterior::names(self)
    }
    fn in_support(&self, theta: &[f64]) -> bool {
        Posterior::in_support(self, theta)
    }
    fn ln_prior(&self, theta: &[f64]) -> f64 {
        Posterior::ln_prior(self, theta)
    }
    fn ln_likelihood_batch(&self, thetas: &[Vec<f64>], done: &(dyn Fn() + Sync)) -> Vec<f64> {
        Posterior::ln_likelihood_batch(self, thetas, done)
    }
    fn sample_prior(&self, rng: &mut Stream) -> Vec<f64> {
        Posterior::sample_prior(self, rng)
    }
    fn counts(&self) -> EvalCounts {
        Posterior::counts(self)
    }
}

/// ln L at the points that are `Some`, as one batch (in order); each comes back with its
/// value, `None` stays `None` (a proposal rejected without evaluation, a finished chain).
pub fn ln_likelihood_where<T: Target + ?Sized>(
    target: &T,
    points: Vec<Option<Vec<f64>>>,
    done: &(dyn Fn() + Sync),
) -> Vec<Option<(Vec<f64>, f64)>> {
    let present: Vec<bool> = points.iter().map(Option::is_some).collect();
    let batch: Vec<Vec<f64>> = points.into_iter().flatten().collect();
    let values = target.ln_likelihood_batch(&batch, done);
    let mut pairs = batch.into_iter().zip(values);
    present.into_iter().map(|p| if p { pairs.next() } else { None }).collect()
}
