//! What TMCMC keeps and reports: the state between stages (the checkpoint), the record of
//! one stage and the diagnostics of a finished run.

use crate::record::{RunReport, RunSummary, StepReport, StepSummary};
use crate::sampler::null_as_nan;
use pisces_core::EvalCounts;
use serde::{Deserialize, Serialize};

/// The state between stages: plain data, the checkpoint.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TmcmcState {
    /// Index j of the current stage (0 = prior samples).
    pub stage: usize,
    /// Its exponent q_j.
    pub q: f64,
    pub samples: Vec<Vec<f64>>,
    pub ln_likelihood: Vec<f64>,
    pub ln_prior: Vec<f64>,
    /// Stage-0 ancestor of each sample.
    pub eve: Vec<u32>,
    /// Previous-stage sample each sample's chain started from.
    pub parent: Vec<u32>,
    /// ln S_j of every completed stage.
    pub ln_s: Vec<f64>,
    /// Σ_j Σ_{i: E(i)=e} d_{j,i} for each Eve index e (see the module docs).
    pub influence: Vec<f64>,
    /// Σ_j Σ_i d_{j,i}²: the variance as if all samples were independent.
    pub var_iid: f64,
    /// Σ_j Σ_parents (Σ_{i in parent} d_{j,i})²: clustered by parent, stage by stage.
    pub var_parent: f64,
    /// Evaluations of stage 0 (the prior samples).
    pub init_counts: EvalCounts,
    /// Proposal scale b for the next stage.
    pub scale: f64,
    /// Log-weights the next stage adds to the current samples', set by a caller whose
    /// target's likelihood changed since they were drawn (the surrogate's refined
    /// emulator): q_j·(ln L_new − ln L_old), with `ln_likelihood` already ln L_new. The
    /// step consumes it; never in a checkpoint (taken after a step, when it is `None`).
    #[serde(skip)]
    pub reweight: Option<Vec<f64>>,
}

/// What one stage reports.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TmcmcStage {
    /// Index of the stage produced (1, 2, …).
    pub stage: usize,
    /// Exponent of the previous stage.
    #[serde(deserialize_with = "null_as_nan::number")]
    pub q_previous: f64,
    /// Exponent of this stage.
    #[serde(deserialize_with = "null_as_nan::number")]
    pub q: f64,
    /// ln S_j = ln(Z_j/Z_{j−1}) estimated at this stage (mean weight, or the bridge: module docs).
    #[serde(deserialize_with = "null_as_nan::number")]
    pub ln_s: f64,
    /// Running log-evidence Σ ln S.
    #[serde(deserialize_with = "null_as_nan::number")]
    pub log_evidence: f64,
    /// Coefficient of variation the weights reached.
    #[serde(deserialize_with = "null_as_nan::number")]
    pub weight_cov: f64,
    /// Kish effective sample size of the weights.
    #[serde(deserialize_with = "null_as_nan::number")]
    pub weight_ess: f64,
    /// Distinct samples chosen by the resampling.
    pub distinct: usize,
    /// Chains run (distinct samples, more if chains were split).
    pub chains: usize,
    /// Accepted / proposed Metropolis moves.
    #[serde(deserialize_with = "null_as_nan::number")]
    pub acceptance: f64,
    /// Proposal scale b used in this stage.
    #[serde(deserialize_with = "null_as_nan::number")]
    pub scale: f64,
    /// Proposals outside the prior support (rejected without evaluation).
    pub out_of_support: u64,
    /// Jitter added to the proposal covariance's diagonal (0 if it was positive definite).
    #[serde(deserialize_with = "null_as_nan::number")]
    pub proposal_jitter: f64,
    /// Distinct stage-0 ancestors among this stage's samples.
    pub eve_lineages: usize,
    /// Likelihood evaluations during the stage.
    pub evaluations: u64,
    /// Failed evaluations during the stage.
    pub failures: u64,
    /// Metropolis steps per resampled copy (adaptive kernel: sweeps until decorrelated).
    /// This and the three below are absent from the summaries of the paper's kernel made
    /// before the adaptive one (results/smc_style): read back as 0 and NaN.
    #[serde(default)]
    pub steps: usize,
    /// Adaptive kernel: largest start-to-end correlation of a parameter after the sweeps.
    #[serde(default = "not_recorded", deserialize_with = "null_as_nan::number")]
    pub correlation: f64,
    /// Adaptive kernel: acceptance of the independent and of the random-walk proposals.
    #[serde(default = "not_recorded", deserialize_with = "null_as_nan::number")]
    pub acceptance_independent: f64,
    #[serde(default = "not_recorded", deserialize_with = "null_as_nan::number")]
    pub acceptance_walk: f64,
}

fn not_recorded() -> f64 {
    f64::NAN
}

/// What a finished TMCMC run reports beside its samples and evidence.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TmcmcDiagnostics {
    /// Why the result is degenerate or unreliable (few lineages, a stage that barely moved).
    pub warnings: Vec<String>,
    /// Stages run.
    pub stages: usize,
    /// The log-evidence and its standard error (as `RunResult::log_evidence`).
    #[serde(deserialize_with = "null_as_nan::number")]
    pub log_evidence: f64,
    #[serde(deserialize_with = "null_as_nan::number")]
    pub std_error: f64,
    /// The standard error's parts: as if the samples were independent, and from the
    /// variance between parents.
    #[serde(deserialize_with = "null_as_nan::number")]
    pub std_error_iid: f64,
    #[serde(deserialize_with = "null_as_nan::number")]
    pub std_error_parent: f64,
    /// How `std_error` is estimated, in words.
    pub std_error_method: String,
    /// Distinct stage-0 ancestors among the final samples.
    pub eve_lineages: usize,
    /// Evaluations of the prior stage (stage 0).
    pub prior_stage: EvalCounts,
    /// Mean acceptance rate over the stages.
    #[serde(deserialize_with = "null_as_nan::number")]
    pub acceptance_mean: f64,
}

/// Fewer surviving stage-0 lineages than this make the evidence standard error unreliable
/// (a warning in the run's diagnostics).
pub const MIN_LINEAGES: usize = 30;

impl StepReport for TmcmcStage {
    fn summary(&self) -> StepSummary {
        StepSummary {
            index: self.stage,
            exponent: Some(self.q),
            acceptance: Some(self.acceptance),
            ln_s: Some(self.ln_s),
            evaluations: self.evaluations,
        }
    }
}

impl RunReport for TmcmcDiagnostics {
    fn summary(&self) -> RunSummary {
        RunSummary { warnings: self.warnings.clone(), ..Default::default() }
    }
}

crate::register_records!("tmcmc", TmcmcStage, TmcmcDiagnostics);
