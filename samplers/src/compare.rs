//! Model comparison by evidence.

use crate::sampler::{LogEvidence, SamplerError};
use serde::Serialize;

/// One model in a comparison.
#[derive(Debug, Clone, Serialize)]
pub struct Candidate {
    pub name: String,
    pub log_evidence: LogEvidence,
    pub prior_probability: f64,
}

/// A comparison (not yet implemented).
#[derive(Debug, Clone, Serialize)]
pub struct Comparison {}

/// Compare candidates (not yet implemented).
pub fn compare(_candidates: &[Candidate]) -> Result<Comparison, SamplerError> {
    Err(SamplerError::Failed("compare is not implemented yet".into()))
}
