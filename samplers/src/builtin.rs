//! The in-tree samplers' `[sampler]` types and records: `tmcmc` (with or without a
//! `[sampler.surrogate]` table) and `metropolis`, registered exactly as a user's own
//! sampler would be (examples/own_sampler).

use crate::config::{MemoryEstimate, SamplerConfig, sample_bytes};
use crate::driver::{self, Checkpointing, Observer};
use crate::metropolis::{Metropolis, MetropolisBlock, MetropolisDiagnostics, MetropolisOptions};
use crate::record::{Cost, RunReport, RunSummary, StepReport, StepSummary};
use crate::sampler::{Progress, RunResult, SamplerError};
use crate::surrogate::{SurrogateDiagnostics, SurrogateStage, SurrogateTmcmc};
use crate::tmcmc::{Tmcmc, TmcmcDiagnostics, TmcmcOptions, TmcmcStage};
use pisces_core::Posterior;

#[typetag::serde(name = "tmcmc")]
impl SamplerConfig for TmcmcOptions {
    fn name(&self) -> &'static str {
        if self.surrogate.is_some() { "tmcmc_surrogate" } else { "tmcmc" }
    }
    fn seed(&self) -> u64 {
        self.seed
    }
    fn set_seed(&mut self, seed: u64) {
        self.seed = seed;
    }
    fn validate(&self) -> Result<(), SamplerError> {
        TmcmcOptions::validate(self)
    }
    fn check_checkpoint(&self, cp: &Checkpointing) -> Result<Option<usize>, SamplerError> {
        match self.surrogate {
            Some(_) => driver::steps_done(cp, &SurrogateTmcmc::new(self.clone())?),
            None => driver::steps_done(cp, &Tmcmc::new(self.clone())?),
        }
    }
    fn run(
        &self,
        post: &Posterior,
        checkpoint: Option<&Checkpointing>,
        progress: &dyn Progress,
        observer: &mut Observer,
    ) -> Result<RunResult, SamplerError> {
        match self.surrogate {
            Some(_) => driver::run(&SurrogateTmcmc::new(self.clone())?, post, checkpoint, progress, observer),
            None => driver::run(&Tmcmc::new(self.clone())?, post, checkpoint, progress, observer),
        }
    }
    fn memory_estimate(&self, dim: usize) -> MemoryEstimate {
        let (sample, text) = sample_bytes(dim);
        MemoryEstimate { bytes: self.samples as f64 * (4.0 * sample + text), fields: format!("`samples` = {}", self.samples) }
    }
    /// The samples, or the surrogate's `correction_samples` (its N final samples are
    /// resampled copies of those).
    fn distinct_draws(&self) -> usize {
        match &self.surrogate {
            Some(s) if s.correct => s.correction_samples.min(self.samples),
            _ => self.samples,
        }
    }
    fn clone_box(&self) -> Box<dyn SamplerConfig> {
        Box::new(self.clone())
    }
}

#[typetag::serde(name = "metropolis")]
impl SamplerConfig for MetropolisOptions {
    fn name(&self) -> &'static str {
        "metropolis"
    }
    fn seed(&self) -> u64 {
        self.seed
    }
    fn set_seed(&mut self, seed: u64) {
        self.seed = seed;
    }
    fn validate(&self) -> Result<(), SamplerError> {
        MetropolisOptions::validate(self)
    }
    fn check_checkpoint(&self, cp: &Checkpointing) -> Result<Option<usize>, SamplerError> {
        driver::steps_done(cp, &Metropolis::new(self.clone())?)
    }
    fn run(
        &self,
        post: &Posterior,
        checkpoint: Option<&Checkpointing>,
        progress: &dyn Progress,
        observer: &mut Observer,
    ) -> Result<RunResult, SamplerError> {
        driver::run(&Metropolis::new(self.clone())?, post, checkpoint, progress, observer)
    }
    /// Each chain's state (its covariance and Cholesky factor, d² each) and the draws kept.
    fn memory_estimate(&self, dim: usize) -> MemoryEstimate {
        let (sample, text) = sample_bytes(dim);
        let d = dim as f64;
        let c = self.chains as f64;
        let kept = (self.iterations / self.thin.max(1)) as f64;
        let chain = 3.0 * 8.0 * d * d + 8.0 * 8.0 * d + 400.0;
        let draws = c * kept * (4.0 * sample + text);
        let fields = if c * chain >= draws {
            format!("`chains` = {}", self.chains)
        } else {
            format!("`chains` × `iterations` / `thin` = {} × {} / {}", self.chains, self.iterations, self.thin)
        };
        MemoryEstimate { bytes: c * chain + draws, fields }
    }
    fn distinct_draws(&self) -> usize {
        self.chains * (self.iterations / self.thin.max(1))
    }
    fn clone_box(&self) -> Box<dyn SamplerConfig> {
        Box::new(self.clone())
    }
}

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

/// The mean acceptance over the chains with a finite rate (none if there is none).
impl StepReport for MetropolisBlock {
    fn summary(&self) -> StepSummary {
        let finite: Vec<f64> = self.acceptance.iter().copied().filter(|a| a.is_finite()).collect();
        StepSummary {
            index: self.block,
            exponent: None,
            acceptance: (!finite.is_empty()).then(|| crate::linalg::mean(&finite)),
            ln_s: None,
            evaluations: self.evaluations,
        }
    }
}

impl RunReport for MetropolisDiagnostics {
    fn summary(&self) -> RunSummary {
        RunSummary { chains: Some(self.chains), max_rhat: Some(self.max_rhat), ..Default::default() }
    }
}

crate::register_records!("tmcmc", TmcmcStage, TmcmcDiagnostics);
crate::register_records!("tmcmc_surrogate", SurrogateStage, SurrogateDiagnostics);
crate::register_records!("metropolis", MetropolisBlock, MetropolisDiagnostics);
