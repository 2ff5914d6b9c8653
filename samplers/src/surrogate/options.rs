//! The options of the emulator (`[sampler.surrogate]`) and their ranges.

use super::gp::Kernel;
use crate::sampler::SamplerError;
use serde::{Deserialize, Serialize};

/// Options of the emulator (`[sampler.surrogate]` inside a TMCMC `[sampler]` table).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SurrogateOptions {
    /// Exact runs of the initial design (unset: 5·(model parameters + 1), at least 10).
    pub initial_runs: Option<usize>,
    /// Refine until this quantile of q·(ln L error bound) over a stage's samples is at most
    /// `tolerance` (ln L units).
    pub tolerance: f64,
    /// The quantile of the stage's samples at which the error bound is taken.
    pub quantile: f64,
    /// Exact runs per refinement batch (run in parallel).
    pub batch: usize,
    /// Most exact runs used for training over the whole run (design and refinements).
    pub max_training_runs: usize,
    /// How many final samples the exact correction runs the model at: `fixed` (exactly
    /// `correction_samples`) or `sized` (in batches until the reported quantities are
    /// known to `correction_precision`, the default; docs/surrogate.md).
    pub correction: CorrectionMode,
    /// Final samples at which the model runs for the exact correction (at most N): all of
    /// them when `fixed`, the most when `sized`.
    pub correction_samples: usize,
    /// `sized`: exact runs per batch (run in parallel; a multiple of the threads or ranks
    /// keeps them busy, and the answer does not depend on it beyond which batch stops).
    pub correction_batch: usize,
    /// `sized`: the least final samples run, whatever the precision says (the precision's
    /// own estimate needs a few dozen weights to be trusted).
    pub correction_min: usize,
    /// `sized`: stop once the standard error of the correction of every reported quantity
    /// is at most this: posterior means in units of their sd, sds relative, the 5/50/95 %
    /// quantiles in probability, ln Z in its own units.
    pub correction_precision: f64,
    /// Least effective sample size of the correction weights, as a fraction of
    /// `correction_samples`, accepted without refining the emulator.
    pub min_correction_ess: f64,
    /// Most refinements after a poor correction (low ESS, or a sized correction whose
    /// coefficient β < 1 leaves it needing many more runs) before the run accepts or refuses.
    pub max_refinements: usize,
    /// The correlation function: "matern52" or "gaussian".
    pub kernel: Kernel,
    /// Apply the exact correction. `false` reports the emulator's posterior and evidence
    /// uncorrected (approximate, like X-TMCMC): for diagnostics only.
    pub correct: bool,
}

impl Default for SurrogateOptions {
    fn default() -> Self {
        SurrogateOptions {
            initial_runs: None,
            tolerance: 0.5,
            quantile: 0.95,
            batch: 8,
            max_training_runs: 1000,
            correction: CorrectionMode::Sized,
            correction_samples: 500,
            correction_batch: 16,
            correction_min: 48,
            correction_precision: 0.02,
            min_correction_ess: 0.8,
            max_refinements: 3,
            kernel: Kernel::Matern52,
            correct: true,
        }
    }
}

/// How many exact runs the correction makes (`surrogate.correction`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CorrectionMode {
    /// Exactly `correction_samples`; the posterior is those samples resampled ∝ w.
    Fixed,
    /// In batches until the precision target; the posterior is every final sample, weighted
    /// by the difference estimator.
    #[default]
    Sized,
}

impl SurrogateOptions {
    /// Check ranges; errors name the field.
    pub fn validate(&self) -> Result<(), SamplerError> {
        let f = |name: &str| format!("surrogate.{name}");
        if self.initial_runs.is_some_and(|n| n < 2) {
            return Err(SamplerError::options(f("initial_runs"), "must be at least 2"));
        }
        if !(self.tolerance.is_finite() && self.tolerance > 0.0) {
            return Err(SamplerError::options(
                f("tolerance"),
                format!("must be finite and > 0, got {}", self.tolerance),
            ));
        }
        if !(self.quantile > 0.0 && self.quantile <= 1.0) {
            return Err(SamplerError::options(f("quantile"), format!("must be in (0, 1], got {}", self.quantile)));
        }
        if self.batch < 1 {
            return Err(SamplerError::options(f("batch"), "must be at least 1"));
        }
        if self.max_training_runs < 2 {
            return Err(SamplerError::options(f("max_training_runs"), "must be at least 2"));
        }
        if self.correction_samples < 2 {
            return Err(SamplerError::options(f("correction_samples"), "must be at least 2"));
        }
        if self.correction_batch < 1 {
            return Err(SamplerError::options(f("correction_batch"), "must be at least 1"));
        }
        if self.correction_min < 2 {
            return Err(SamplerError::options(f("correction_min"), "must be at least 2"));
        }
        if self.correction == CorrectionMode::Sized && self.correction_min > self.correction_samples {
            return Err(SamplerError::options(
                f("correction_min"),
                format!(
                    "must be at most `correction_samples` = {} (the most a sized correction runs), got {}",
                    self.correction_samples, self.correction_min
                ),
            ));
        }
        if !(self.correction_precision.is_finite() && self.correction_precision > 0.0) {
            return Err(SamplerError::options(
                f("correction_precision"),
                format!("must be finite and > 0, got {}", self.correction_precision),
            ));
        }
        if !(self.min_correction_ess > 0.0 && self.min_correction_ess <= 1.0) {
            return Err(SamplerError::options(
                f("min_correction_ess"),
                format!("must be in (0, 1], got {}", self.min_correction_ess),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn options_validate_names_fields() {
        let e = SurrogateOptions { tolerance: 0.0, ..Default::default() }.validate().unwrap_err();
        assert!(e.to_string().contains("surrogate.tolerance"), "{e}");
        let e = SurrogateOptions { min_correction_ess: 1.5, ..Default::default() }.validate().unwrap_err();
        assert!(e.to_string().contains("surrogate.min_correction_ess"), "{e}");
        assert!(SurrogateOptions::default().validate().is_ok());
        let sized = SurrogateOptions { correction: CorrectionMode::Sized, correction_min: 600, ..Default::default() };
        assert!(sized.validate().unwrap_err().to_string().contains("surrogate.correction_min"));
        let e = SurrogateOptions { correction_precision: f64::NAN, ..Default::default() }.validate().unwrap_err();
        assert!(e.to_string().contains("surrogate.correction_precision"), "{e}");
    }
}
