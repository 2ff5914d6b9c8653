//! Pisces samplers: TMCMC with its evidence estimate, adaptive Metropolis, bridge
//! sampling from posterior samples, and model comparison. They know nothing about models:
//! they see a [`pisces_core::Posterior`].

pub mod sampler;

pub use sampler::{LogEvidence, Progress, RunResult, SampleSet, Sampler, SamplerError, Silent};
