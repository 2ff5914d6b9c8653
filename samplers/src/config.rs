//! The `[sampler]` table of a run configuration.
//!
//! ```toml
//! [sampler]
//! type = "tmcmc"        # or "metropolis"
//! samples = 2000
//! seed = 7
//! ```

use crate::driver::{self, Checkpointing, Observer};
use crate::metropolis::{Metropolis, MetropolisOptions};
use crate::sampler::{Progress, RunResult, SamplerError};
use crate::surrogate::SurrogateTmcmc;
use crate::tmcmc::{Tmcmc, TmcmcOptions};
use pisces_core::Posterior;
use serde::{Deserialize, Serialize};

/// Which sampler, with its options; `type` picks the variant.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum SamplerConfig {
    /// Transitional MCMC: posterior samples and the log-evidence with its standard error.
    Tmcmc(TmcmcOptions),
    /// Adaptive random-walk Metropolis chains: posterior samples, R-hat and ESS.
    Metropolis(MetropolisOptions),
}

impl Default for SamplerConfig {
    fn default() -> Self {
        SamplerConfig::Tmcmc(TmcmcOptions::default())
    }
}

impl SamplerConfig {
    /// The sampler's name (`tmcmc`, `metropolis`).
    pub fn name(&self) -> &'static str {
        match self {
            SamplerConfig::Tmcmc(_) => "tmcmc",
            SamplerConfig::Metropolis(_) => "metropolis",
        }
    }

    /// The seed of the run's random streams.
    pub fn seed(&self) -> u64 {
        match self {
            SamplerConfig::Tmcmc(o) => o.seed,
            SamplerConfig::Metropolis(o) => o.seed,
        }
    }

    /// Replace the seed (e.g. from `--seed`).
    pub fn set_seed(&mut self, seed: u64) {
        match self {
            SamplerConfig::Tmcmc(o) => o.seed = seed,
            SamplerConfig::Metropolis(o) => o.seed = seed,
        }
    }

    /// Check the options; the error names the field.
    pub fn validate(&self) -> Result<(), SamplerError> {
        match self {
            SamplerConfig::Tmcmc(o) => o.validate(),
            SamplerConfig::Metropolis(o) => o.validate(),
        }
    }

    /// Read and check the checkpoint in `cp.dir` (integrity, sampler, fingerprint) without
    /// running anything: the steps it holds, `None` when there is none.
    pub fn check_checkpoint(&self, cp: &Checkpointing) -> Result<Option<usize>, SamplerError> {
        match self {
            SamplerConfig::Tmcmc(o) if o.surrogate.is_some() => {
                driver::load(cp, &SurrogateTmcmc::new(o.clone())?).map(|l| l.map(|l| l.steps_done))
            }
            SamplerConfig::Tmcmc(o) => driver::load(cp, &Tmcmc::new(o.clone())?).map(|l| l.map(|l| l.steps_done)),
            SamplerConfig::Metropolis(o) => {
                driver::load(cp, &Metropolis::new(o.clone())?).map(|l| l.map(|l| l.steps_done))
            }
        }
    }

    /// Run the sampler through [`driver::run`].
    pub fn run(
        &self,
        post: &Posterior,
        checkpoint: Option<&Checkpointing>,
        progress: &dyn Progress,
        observer: &mut Observer,
    ) -> Result<RunResult, SamplerError> {
        match self {
            SamplerConfig::Tmcmc(o) if o.surrogate.is_some() => {
                driver::run(&SurrogateTmcmc::new(o.clone())?, post, checkpoint, progress, observer)
            }
            SamplerConfig::Tmcmc(o) => driver::run(&Tmcmc::new(o.clone())?, post, checkpoint, progress, observer),
            SamplerConfig::Metropolis(o) => {
                driver::run(&Metropolis::new(o.clone())?, post, checkpoint, progress, observer)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(s: &str) -> Result<SamplerConfig, toml::de::Error> {
        toml::from_str(s)
    }

    #[test]
    fn tables_parse_with_defaults_and_reject_unknown_fields() {
        let c = parse("type = \"tmcmc\"\nsamples = 500\nmax_chain_length = 1\ntarget_cov = 1\n").unwrap();
        match &c {
            SamplerConfig::Tmcmc(o) => {
                assert_eq!(o.samples, 500);
                assert_eq!(o.max_chain_length, Some(1));
                assert_eq!(o.target_cov, 1.0);
                assert_eq!(o.scale, 0.2);
            }
            _ => panic!(),
        }
        let mut m = parse("type = \"metropolis\"\nchains = 3\n").unwrap();
        assert_eq!(m.name(), "metropolis");
        m.set_seed(99);
        assert_eq!(m.seed(), 99);
        assert!(m.validate().is_ok());
        let e = parse("type = \"tmcmc\"\nsample = 500\n").unwrap_err();
        assert!(e.to_string().contains("sample"), "{e}");
        assert!(parse("type = \"nuts\"\n").is_err());
        let bad = parse("type = \"tmcmc\"\nsamples = 1\n").unwrap();
        assert!(bad.validate().unwrap_err().to_string().contains("`samples`"));
        // Round trip through TOML.
        let text = toml::to_string(&c).unwrap();
        assert_eq!(parse(&text).unwrap(), c);
    }
}
