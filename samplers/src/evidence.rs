//! Log-evidence from posterior samples: bridge sampling.

use crate::sampler::{LogEvidence, SampleSet, SamplerError};
use pisces_core::Posterior;

/// Bridge-sampling estimate of ln Z (not yet implemented).
pub fn bridge_sampling(_post: &Posterior, _posterior: &SampleSet, _seed: u64) -> Result<LogEvidence, SamplerError> {
    Err(SamplerError::Failed("bridge sampling is not implemented yet".into()))
}
