//! The options of the `tmcmc` sampler: its mutation kernel and the ranges they are checked against.

use crate::sampler::SamplerError;
use crate::surrogate::SurrogateOptions;
use serde::{Deserialize, Serialize};

/// The TMCMC mutation kernel.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Kernel {
    /// Independent-proposal + random-walk Metropolis per resampled copy, adaptive number
    /// of sweeps (the default).
    #[default]
    Adaptive,
    /// Ching & Chen's chains of random-walk steps (the paper's settings).
    Paper,
}

/// Options of the `tmcmc` sampler (`[sampler] type = "tmcmc"`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TmcmcOptions {
    /// Samples per stage (N); the paper uses 2000.
    pub samples: usize,
    /// Target coefficient of variation of the plausibility weights when choosing the next
    /// exponent (1.0 as in Ching & Chen; smaller means more, gentler stages).
    pub target_cov: f64,
    /// Scale b of the proposal covariance b²·Σ (Σ the weighted sample covariance); 0.2 as
    /// in Ching & Chen.
    pub scale: f64,
    /// Adapt b from stage to stage towards `target_acceptance`
    /// (ln b ← ln b + 2·(acceptance − target)), starting from `scale`. Off: b = `scale`
    /// throughout, as in Ching & Chen.
    pub adapt_scale: bool,
    /// Acceptance rate that `adapt_scale` steers towards.
    pub target_acceptance: f64,
    /// Extra Metropolis steps at the start of each chain before its states are kept.
    pub burn_in: usize,
    /// Longest chain: a sample chosen more often starts several chains (1 gives BASIS-like
    /// one-step chains). Unset: no limit.
    pub max_chain_length: Option<usize>,
    /// Most tempering stages; a run that has not reached q = 1 after this many stages
    /// fails (its per-stage samples are still written).
    pub max_stages: usize,
    /// Seed of every random stream of the run.
    pub seed: u64,
    /// The mutation: `"adaptive"` (the default: every resampled copy moves on its own,
    /// mixing independent proposals from a Gaussian fitted to the weighted samples with a
    /// random walk, for as many sweeps as it takes to decorrelate) or `"paper"` (Ching &
    /// Chen's chains of random-walk steps with scale `scale`, as in the paper).
    pub kernel: Kernel,
    /// Adaptive kernel: stop a stage's sweeps once every parameter's correlation between
    /// the chains' start and current positions is at most this.
    pub decorrelation: f64,
    /// Adaptive kernel: most sweeps (Metropolis steps per resampled copy) per stage.
    pub max_steps: usize,
    /// Adaptive kernel: probability that a step proposes from the fitted Gaussian (else a
    /// random-walk step with covariance (2.38²/d)·Σ, its scale adapted between stages).
    pub independent_fraction: f64,
    /// Adaptive kernel: the independent proposals are N(μ, f·Σ), μ and Σ the weighted
    /// mean and covariance of the samples at the next exponent, f this factor (1: the
    /// fitted Gaussian itself; docs/evidence.md measures why wider is worse). Not written
    /// into a run's effective configuration when 1.21, the fixed value before it was an
    /// option, so that run directories made then keep their fingerprint: resume those with
    /// `--set sampler.independent_inflation=1.21`.
    #[serde(skip_serializing_if = "is_legacy_inflation")]
    pub independent_inflation: f64,
    /// Adaptive kernel: a stage whose first sweep accepts fewer than this fraction of its
    /// independent proposals is far from Gaussian (a funnel, where a noise level sets the
    /// spread of the other parameters); it starts over with its exponent chosen for
    /// 0.7·`target_cov`, sweeps to 0.8·`decorrelation`, and proposals that mix the fitted
    /// Gaussian with Gaussians fitted to the samples re-weighted to exponents ahead
    /// (docs/evidence.md, "Funnels"). 0: off,
    /// the behaviour before this option existed; not written into a run's effective
    /// configuration when 0, so that run directories made before keep their fingerprint:
    /// resume those with `--set sampler.lookahead_acceptance=0`.
    #[serde(skip_serializing_if = "is_legacy_lookahead")]
    pub lookahead_acceptance: f64,
    /// Run the stages on an emulator of the model, refined by exact runs, with an exact
    /// correction at the end (`[sampler.surrogate]`; unset: plain TMCMC).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub surrogate: Option<SurrogateOptions>,
}

impl Default for TmcmcOptions {
    fn default() -> Self {
        TmcmcOptions {
            samples: 2000,
            target_cov: 1.0,
            scale: 0.2,
            adapt_scale: false,
            target_acceptance: 0.4,
            burn_in: 0,
            max_chain_length: None,
            max_stages: 100,
            seed: 1,
            kernel: Kernel::Adaptive,
            decorrelation: 0.25,
            max_steps: 20,
            independent_fraction: 0.9,
            independent_inflation: 1.0,
            lookahead_acceptance: 0.8,
            surrogate: None,
        }
    }
}

impl TmcmcOptions {
    /// Check ranges; errors name the field.
    pub fn validate(&self) -> Result<(), SamplerError> {
        if self.samples < 2 {
            return Err(SamplerError::options("samples", format!("must be at least 2, got {}", self.samples)));
        }
        if self.samples > u32::MAX as usize {
            return Err(SamplerError::options("samples", "too large"));
        }
        if !(self.target_cov.is_finite() && self.target_cov > 0.0) {
            return Err(SamplerError::options(
                "target_cov",
                format!("must be finite and > 0, got {}", self.target_cov),
            ));
        }
        if !(self.scale.is_finite() && self.scale > 0.0) {
            return Err(SamplerError::options("scale", format!("must be finite and > 0, got {}", self.scale)));
        }
        if !(self.target_acceptance > 0.0 && self.target_acceptance < 1.0) {
            return Err(SamplerError::options(
                "target_acceptance",
                format!("must be in (0, 1), got {}", self.target_acceptance),
            ));
        }
        if self.max_chain_length == Some(0) {
            return Err(SamplerError::options("max_chain_length", "must be at least 1 (leave it out for no limit)"));
        }
        if self.max_stages < 1 {
            return Err(SamplerError::options("max_stages", "must be at least 1"));
        }
        if !(self.decorrelation > 0.0 && self.decorrelation < 1.0) {
            return Err(SamplerError::options(
                "decorrelation",
                format!("must be in (0, 1), got {}", self.decorrelation),
            ));
        }
        if self.max_steps < 1 {
            return Err(SamplerError::options("max_steps", "must be at least 1"));
        }
        if !(self.independent_fraction >= 0.0 && self.independent_fraction <= 1.0) {
            return Err(SamplerError::options(
                "independent_fraction",
                format!("must be in [0, 1], got {}", self.independent_fraction),
            ));
        }
        if !(self.independent_inflation.is_finite()
            && self.independent_inflation > 0.0
            && self.independent_inflation <= 100.0)
        {
            return Err(SamplerError::options(
                "independent_inflation",
                format!("must be in (0, 100], got {}", self.independent_inflation),
            ));
        }
        if !(self.lookahead_acceptance >= 0.0 && self.lookahead_acceptance < 1.0) {
            return Err(SamplerError::options(
                "lookahead_acceptance",
                format!("must be in [0, 1) (0: off), got {}", self.lookahead_acceptance),
            ));
        }
        if self.kernel == Kernel::Adaptive && (self.burn_in > 0 || self.max_chain_length.is_some() || self.adapt_scale)
        {
            return Err(SamplerError::options(
                "kernel",
                "`burn_in`, `max_chain_length` and `adapt_scale` belong to kernel = \"paper\"; the adaptive kernel \
                 chooses its steps itself (`decorrelation`, `max_steps`)",
            ));
        }
        if let Some(s) = &self.surrogate {
            s.validate()?;
        }
        Ok(())
    }
}

/// The adaptive kernel's inflation of the independent proposals before it was an option.
const LEGACY_INFLATION: f64 = 1.21;

fn is_legacy_inflation(f: &f64) -> bool {
    *f == LEGACY_INFLATION
}

/// `lookahead_acceptance` before it was an option: no look-ahead.
fn is_legacy_lookahead(a: &f64) -> bool {
    *a == 0.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn options_validate_names_fields() {
        let e = TmcmcOptions { samples: 1, ..Default::default() }.validate().unwrap_err();
        assert!(e.to_string().contains("`samples`"), "{e}");
        let e = TmcmcOptions { max_chain_length: Some(0), ..Default::default() }.validate().unwrap_err();
        assert!(e.to_string().contains("max_chain_length"));
        assert!(TmcmcOptions { scale: -1.0, ..Default::default() }.validate().is_err());
        assert!(TmcmcOptions { target_cov: f64::NAN, ..Default::default() }.validate().is_err());
    }
}
