//! The `[sampler]` table of a run configuration: any sampler registered by its `type`.
//!
//! ```toml
//! [sampler]
//! type = "tmcmc"        # or "metropolis", or a sampler of your own binary
//! samples = 2000
//! seed = 7
//! ```
//!
//! A sampler of one's own registers its options with `#[typetag::serde(name = "...")]`
//! on an `impl SamplerConfig` (docs/plugins.md, examples/own_sampler): it then gets the
//! `[sampler]` table, progress, checkpoints, stage plots, `pisces sbc` and `pisces compare`.

use crate::driver::{Checkpointing, Observer};
use crate::sampler::{Progress, RunResult, SamplerError};
use crate::tmcmc::TmcmcOptions;
use pisces_core::Posterior;

/// A sampler's options, by the `[sampler]` table's `type`: validation, the run, and what
/// the CLI needs to know before running it.
#[typetag::serde(tag = "type")]
pub trait SamplerConfig: std::fmt::Debug + Send + Sync {
    /// The sampler's name as results call it (`RunResult::sampler`, checkpoints, and the
    /// key of its own log-evidence in `summary.json`): e.g. `tmcmc_surrogate` for TMCMC
    /// with a `[sampler.surrogate]` table.
    fn name(&self) -> &'static str;
    /// The seed of the run's random streams.
    fn seed(&self) -> u64;
    /// Replace the seed (`--seed`, SBC's replicates).
    fn set_seed(&mut self, seed: u64);
    /// Check the options; the error names the field.
    fn validate(&self) -> Result<(), SamplerError>;
    /// Read and check the checkpoint in `cp.dir` (integrity, sampler, fingerprint) without
    /// running anything: the steps it holds, `None` when there is none
    /// ([`driver::steps_done`](crate::driver::steps_done)).
    fn check_checkpoint(&self, cp: &Checkpointing) -> Result<Option<usize>, SamplerError>;
    /// Run the sampler through [`driver::run`](crate::driver::run).
    fn run(
        &self,
        post: &Posterior,
        checkpoint: Option<&Checkpointing>,
        progress: &dyn Progress,
        observer: &mut Observer,
    ) -> Result<RunResult, SamplerError>;
    /// A rough upper estimate of the memory a run on `dim` parameters needs, so that the
    /// CLI refuses one that cannot fit before anything is allocated.
    fn memory_estimate(&self, dim: usize) -> MemoryEstimate;
    /// How many distinct posterior draws a run gives: the most SBC's L may be.
    fn distinct_draws(&self) -> usize;
    /// A copy (for SBC's replicates, each with its own seed).
    fn clone_box(&self) -> Box<dyn SamplerConfig>;
}

impl Clone for Box<dyn SamplerConfig> {
    fn clone(&self) -> Self {
        self.clone_box()
    }
}

/// Plain TMCMC with its default options.
impl Default for Box<dyn SamplerConfig> {
    fn default() -> Self {
        Box::new(TmcmcOptions::default())
    }
}

/// What [`SamplerConfig::memory_estimate`] returns.
#[derive(Debug, Clone, PartialEq)]
pub struct MemoryEstimate {
    /// Bytes.
    pub bytes: f64,
    /// The options that set it, as the user wrote them (e.g. "`samples` = 2000").
    pub fields: String,
}

/// Bytes of one stored sample of `dim` parameters, in memory and as CSV text: a Vec (24
/// bytes + heap block, ~16 bytes of allocator overhead), its values, ln L, ln p and two
/// u32 lineage indices; as CSV text about 25 bytes a value. The sample sets of two steps,
/// the observer's copy and the checkpoint's encoding are four copies:
/// `4 · memory + text` per sample.
pub fn sample_bytes(dim: usize) -> (f64, f64) {
    let d = dim as f64;
    (40.0 + 8.0 * d + 24.0, 25.0 * (d + 2.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(s: &str) -> Result<Box<dyn SamplerConfig>, toml::de::Error> {
        toml::from_str(s)
    }

    #[test]
    fn tables_parse_with_defaults_and_reject_unknown_fields() {
        let c = parse("type = \"tmcmc\"\nsamples = 500\nmax_chain_length = 1\ntarget_cov = 1\n").unwrap();
        assert_eq!(c.name(), "tmcmc");
        assert_eq!(c.distinct_draws(), 500);
        let text = toml::to_string(&c).unwrap();
        let o: TmcmcOptions = toml::from_str(&text.replace("type = \"tmcmc\"\n", "")).unwrap();
        assert_eq!((o.samples, o.max_chain_length, o.target_cov, o.scale), (500, Some(1), 1.0, 0.2));
        // A sized correction (the default) can end with `correction_min` distinct samples, a
        // fixed one with `correction_samples`.
        let s = parse("type = \"tmcmc\"\nsamples = 500\n[surrogate]\ncorrection_samples = 300\n").unwrap();
        assert_eq!((s.name(), s.distinct_draws()), ("tmcmc_surrogate", 48));
        let s =
            parse("type = \"tmcmc\"\nsamples = 500\n[surrogate]\ncorrection_samples = 300\ncorrection = \"fixed\"\n")
                .unwrap();
        assert_eq!(s.distinct_draws(), 300);
        let mut m = parse("type = \"metropolis\"\nchains = 3\niterations = 100\nthin = 2\n").unwrap();
        assert_eq!(m.name(), "metropolis");
        m.set_seed(99);
        assert_eq!(m.seed(), 99);
        assert_eq!(m.clone().seed(), 99);
        assert!(m.validate().is_ok());
        assert_eq!(m.distinct_draws(), 3 * 50);
        let e = parse("type = \"tmcmc\"\nsample = 500\n").unwrap_err();
        assert!(e.to_string().contains("sample"), "{e}");
        assert!(parse("type = \"nuts\"\n").is_err());
        let bad = parse("type = \"tmcmc\"\nsamples = 1\n").unwrap();
        assert!(bad.validate().unwrap_err().to_string().contains("`samples`"));
        // Round trip through TOML.
        let back = parse(&text).unwrap();
        assert_eq!(toml::to_string(&back).unwrap(), text);
    }

    #[test]
    fn memory_grows_with_the_options_that_set_it() {
        let t = parse("type = \"tmcmc\"\nsamples = 1000\n").unwrap().memory_estimate(3);
        let t2 = parse("type = \"tmcmc\"\nsamples = 2000\n").unwrap().memory_estimate(3);
        assert!((t2.bytes / t.bytes - 2.0).abs() < 1e-12 && t.fields == "`samples` = 1000", "{t:?}");
        let m = parse("type = \"metropolis\"\nchains = 4\niterations = 100000\n").unwrap().memory_estimate(3);
        assert!(m.fields.contains("`iterations`"), "{m:?}");
    }
}
