//! `[sampler] type = "tmcmc"`: plain TMCMC, or with a `[sampler.surrogate]` table the
//! surrogate sampler (registered as a user's sampler would be: docs/plugins.md).

use super::{Tmcmc, TmcmcOptions};
use crate::config::{MemoryEstimate, SamplerConfig, sample_bytes};
use crate::driver::{self, Checkpointing, Observer};
use crate::sampler::{Progress, RunResult, SamplerError};
use crate::surrogate::SurrogateTmcmc;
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
        MemoryEstimate {
            bytes: self.samples as f64 * (4.0 * sample + text),
            fields: format!("`samples` = {}", self.samples),
        }
    }
    /// The samples, or the surrogate's `correction_samples` (its N final samples are
    /// resampled copies of those); for a sized correction `correction_min`, the fewest
    /// distinct samples it can end with (where it falls back to the runs it made).
    fn distinct_draws(&self) -> usize {
        match &self.surrogate {
            Some(s) if s.correct && s.correction == crate::surrogate::CorrectionMode::Sized => {
                s.correction_min.min(self.samples)
            }
            Some(s) if s.correct => s.correction_samples.min(self.samples),
            _ => self.samples,
        }
    }
    fn clone_box(&self) -> Box<dyn SamplerConfig> {
        Box::new(self.clone())
    }
}
