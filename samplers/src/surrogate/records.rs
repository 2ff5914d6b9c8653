//! What the surrogate sampler keeps and reports: its state (the checkpoint), the record of
//! one step, the exact correction and the diagnostics of a finished run (with its cost).

use super::gp::Hyper;
use crate::record::{Cost, RunReport, RunSummary, StepReport, StepSummary};
use crate::sampler::null_as_nan;
use crate::tmcmc::{TmcmcDiagnostics, TmcmcStage, TmcmcState};
use serde::{Deserialize, Serialize};

/// What the exact correction found.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Correction {
    /// Final-stage sample indices the model ran at (ascending).
    pub indices: Vec<u32>,
    /// Their exact log-likelihoods (−∞ for a failed run).
    pub ln_likelihood: Vec<f64>,
    /// ln w = ln L_exact − ln L_emulator.
    pub ln_w: Vec<f64>,
    /// Distinct model-parameter vectors among them (the exact runs made).
    pub runs: usize,
    /// Kish effective sample size of the weights.
    pub ess: f64,
    /// ln mean w: the correction of ln Z.
    pub ln_mean_w: f64,
    /// Standard error of `ln_mean_w` (delta method: CoV(w)/sqrt(M)).
    pub std_error: f64,
}

/// The state between steps: TMCMC's state on the emulator plus the emulator's training set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SurrogateState {
    pub tmcmc: TmcmcState,
    /// Input normalisation of the model parameters (prior-sample mean and sd).
    pub center: Vec<f64>,
    pub scale: Vec<f64>,
    /// Training inputs (model parameters) and outputs.
    pub train_x: Vec<Vec<f64>>,
    pub train_y: Vec<Vec<f64>>,
    /// Model parameters whose exact run failed (not trained on, never picked again).
    pub failed_x: Vec<Vec<f64>>,
    /// Fitted ln correlation lengths.
    pub hyper: Hyper,
    /// Emulator predictions made.
    pub emulator_calls: u64,
    /// Refinements after a poor correction.
    pub refinements: usize,
    /// What plain TMCMC with the same N and tempering stages would have run.
    pub plain_equivalent: u64,
    /// Tempering stages (q increased).
    pub tempering_stages: usize,
    /// The accepted correction; the run is finished once it is set (or at q = 1 without one
    /// when `correct = false`).
    pub correction: Option<Correction>,
    pub done: bool,
}

/// What one step reports.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct SurrogateStage {
    /// TMCMC stage index after the step.
    pub stage: usize,
    /// "tempering" (q increased), "reweight" (q unchanged, emulator refined) or "correction".
    pub kind: String,
    /// Exponent after the step.
    #[serde(deserialize_with = "null_as_nan::number")]
    pub q: f64,
    /// ln S of the stage (ln mean w for a correction).
    #[serde(deserialize_with = "null_as_nan::number")]
    pub ln_s: f64,
    /// Running log-evidence.
    #[serde(deserialize_with = "null_as_nan::number")]
    pub log_evidence: f64,
    /// Acceptance rate of the stage's moves (0 for a correction).
    #[serde(deserialize_with = "null_as_nan::number")]
    pub acceptance: f64,
    /// Exact runs made during the step, and over the run so far.
    pub exact_runs: u64,
    pub exact_runs_total: u64,
    /// Failed exact runs during the step.
    pub exact_failures: u64,
    /// Training-set size after the step.
    pub training_runs: usize,
    /// Emulator predictions during the step.
    pub emulator_calls: u64,
    /// The `quantile` of q'·(ln L error bound) over the stage's samples, before and after
    /// the step's refinement (0 for a correction).
    #[serde(deserialize_with = "null_as_nan::number")]
    pub error_bound_before: f64,
    #[serde(deserialize_with = "null_as_nan::number")]
    pub error_bound: f64,
    /// The TMCMC stage's own record (tempering and reweight steps).
    pub tmcmc: Option<TmcmcStage>,
    /// Correction weights' effective sample size, and as a fraction of their number.
    pub correction_ess: Option<f64>,
    pub correction_ess_fraction: Option<f64>,
    /// Whether the correction was accepted (false: the emulator is refined and the last
    /// stage repeated).
    pub correction_accepted: Option<bool>,
}

/// What a finished surrogate run reports beside its samples and evidence.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SurrogateDiagnostics {
    /// Why the result is degenerate or unreliable.
    pub warnings: Vec<String>,
    /// TMCMC stages (tempering and re-weighting), and those that increased q.
    pub stages: usize,
    pub tempering_stages: usize,
    /// The corrected log-evidence and its standard error.
    #[serde(deserialize_with = "null_as_nan::number")]
    pub log_evidence: f64,
    #[serde(deserialize_with = "null_as_nan::number")]
    pub std_error: f64,
    /// The emulator's own log-evidence (before the correction) and its standard error.
    #[serde(deserialize_with = "null_as_nan::number")]
    pub emulator_log_evidence: f64,
    #[serde(deserialize_with = "null_as_nan::number")]
    pub emulator_std_error: f64,
    /// The accepted exact correction (`null` with `correct = false`).
    pub correction: Option<CorrectionSummary>,
    /// Refinements after a poor correction.
    pub refinements: usize,
    /// Exact model runs and failed ones.
    pub exact_runs: u64,
    pub exact_failures: u64,
    /// Training-set size at the end.
    pub training_runs: usize,
    /// What plain TMCMC with the same N and tempering stages would have run.
    pub plain_tmcmc_runs: u64,
    /// Emulator predictions made.
    pub emulator_calls: u64,
    /// Each step's error bound (`SurrogateStage::error_bound`).
    #[serde(deserialize_with = "null_as_nan::numbers")]
    pub error_bound_per_step: Vec<f64>,
    /// The fitted correlation lengths (normalised inputs).
    #[serde(deserialize_with = "null_as_nan::numbers")]
    pub kernel_lengths: Vec<f64>,
    /// The diagnostics of the TMCMC run on the emulator.
    pub tmcmc: TmcmcDiagnostics,
}

/// The exact correction of a finished surrogate run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CorrectionSummary {
    /// Final-stage samples the model ran at, and the distinct runs among them.
    pub samples: usize,
    pub model_runs: usize,
    /// Effective sample size of the correction weights, and as a fraction of `samples`.
    #[serde(deserialize_with = "null_as_nan::number")]
    pub ess: f64,
    #[serde(deserialize_with = "null_as_nan::number")]
    pub ess_fraction: f64,
    /// ln mean w, the correction of ln Z, and its standard error.
    #[serde(deserialize_with = "null_as_nan::number")]
    pub ln_mean_w: f64,
    #[serde(deserialize_with = "null_as_nan::number")]
    pub std_error: f64,
    /// Distinct samples in the corrected posterior.
    pub distinct_in_posterior: usize,
    /// A sized correction: the largest standard error of a reported quantity's correction
    /// term at the end (`correction_precision` is its target); absent for a fixed one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub precision: Option<f64>,
    /// A sized correction: whether the posterior is every final sample weighted by the
    /// difference estimator (`false`: no run had a positive weight, and it is the exact
    /// samples resampled ∝ w); absent for a fixed one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub weighted_all: Option<bool>,
    /// A sized correction whose plain difference estimator would give some sample a negative
    /// weight: its coefficient β < 1 (docs/surrogate.md); absent at β = 1 and for a fixed one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub coefficient: Option<f64>,
}

/// The exact correction moves no sample and its ln S is ln mean w, not a stage's: it
/// reports neither (drawn as a stage, it was a drop to acceptance 0 and ln S ≈ 0).
impl StepReport for SurrogateStage {
    fn summary(&self) -> StepSummary {
        let stage = self.kind != "correction";
        StepSummary {
            index: self.stage,
            exponent: Some(self.q),
            acceptance: stage.then_some(self.acceptance),
            ln_s: stage.then_some(self.ln_s),
            evaluations: self.exact_runs,
        }
    }
}

impl RunReport for SurrogateDiagnostics {
    fn summary(&self) -> RunSummary {
        RunSummary {
            warnings: self.warnings.clone(),
            cost: Some(Cost {
                exact_runs: self.exact_runs,
                plain_tmcmc_runs: self.plain_tmcmc_runs,
                emulator_calls: self.emulator_calls,
            }),
            ..Default::default()
        }
    }
}

crate::register_records!("tmcmc_surrogate", SurrogateStage, SurrogateDiagnostics);
