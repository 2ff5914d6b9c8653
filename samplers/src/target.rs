//! What a sampler samples: a prior and a log-likelihood, kept apart. The posterior is one
//! target; an emulated posterior (the surrogate's) is another.

use pisces_core::{EvalCounts, Posterior, Stream};

/// A density prior × likelihood that a sampler can explore.
pub trait Target: Sync {
    /// Number of parameters.
    fn dim(&self) -> usize;
    /// Whether θ is in the prior's support.
    fn in_support(&self, theta: &[f64]) -> bool;
    /// Log prior density.
    fn ln_prior(&self, theta: &[f64]) -> f64;
    /// Log-likelihood (−∞ for a failed evaluation).
    fn ln_likelihood(&self, theta: &[f64]) -> f64;
    /// A prior draw.
    fn sample_prior(&self, rng: &mut Stream) -> Vec<f64>;
    /// Likelihood evaluations so far (what a stage's diagnostics report).
    fn counts(&self) -> EvalCounts;
}

impl Target for Posterior {
    fn dim(&self) -> usize {
        Posterior::dim(self)
    }
    fn in_support(&self, theta: &[f64]) -> bool {
        Posterior::in_support(self, theta)
    }
    fn ln_prior(&self, theta: &[f64]) -> f64 {
        Posterior::ln_prior(self, theta)
    }
    fn ln_likelihood(&self, theta: &[f64]) -> f64 {
        Posterior::ln_likelihood(self, theta)
    }
    fn sample_prior(&self, rng: &mut Stream) -> Vec<f64> {
        Posterior::sample_prior(self, rng)
    }
    fn counts(&self) -> EvalCounts {
        Posterior::counts(self)
    }
}
