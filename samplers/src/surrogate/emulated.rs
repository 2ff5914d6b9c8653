//! The emulated posterior: the prior and support of the posterior, the emulator in place
//! of its likelihood (a [`Target`] for TMCMC).

use super::emulator::Emulator;
use crate::target::Target;
use pisces_core::batch::par_map;
use pisces_core::{EvalCounts, Posterior, Stream};
use std::sync::atomic::{AtomicU64, Ordering};

/// The posterior with the emulator in place of the likelihood.
pub(super) struct Emulated<'a> {
    post: &'a Posterior,
    emu: &'a Emulator,
    /// Emulator predictions made.
    calls: AtomicU64,
}

impl Target for Emulated<'_> {
    fn names(&self) -> &[String] {
        self.post.names()
    }
    fn in_support(&self, theta: &[f64]) -> bool {
        self.post.in_support(theta)
    }
    fn ln_prior(&self, theta: &[f64]) -> f64 {
        self.post.ln_prior(theta)
    }
    /// Emulator predictions, in this process (they run no model).
    fn ln_likelihood_batch(&self, thetas: &[Vec<f64>], done: &(dyn Fn() + Sync)) -> Vec<f64> {
        self.calls.fetch_add(thetas.len() as u64, Ordering::Relaxed);
        par_map(thetas.len(), |i| {
            let v = self.emu.ln_likelihood(self.post, &thetas[i]);
            done();
            v
        })
    }
    fn sample_prior(&self, rng: &mut Stream) -> Vec<f64> {
        self.post.sample_prior(rng)
    }
    fn counts(&self) -> EvalCounts {
        EvalCounts { evaluations: self.calls.load(Ordering::Relaxed), failures: 0 }
    }
}

impl<'a> Emulated<'a> {
    /// The posterior `post` with the emulator `emu`, no predictions made yet.
    pub(super) fn new(post: &'a Posterior, emu: &'a Emulator) -> Self {
        Emulated { post, emu, calls: AtomicU64::new(0) }
    }

    /// Emulator predictions made so far.
    pub(super) fn calls(&self) -> u64 {
        self.calls.load(Ordering::Relaxed)
    }
}
