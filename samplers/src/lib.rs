//! Pisces samplers: TMCMC with its evidence estimate, adaptive Metropolis, bridge
//! sampling from posterior samples, and model comparison. They know nothing about models:
//! they see a [`pisces_core::Posterior`].
//!
//! - [`driver::run`]: the loop around any [`Sampler`] (observers, checkpoint/resume);
//! - [`config::SamplerConfig`]: the `[sampler]` table, any registered sampler by its
//!   `type` ([`tmcmc::Tmcmc`], [`metropolis::Metropolis`], a user's own);
//! - [`record`]: what every step and run reports, beside each sampler's own record;
//! - [`evidence::bridge_sampling`]: a second log-evidence estimate from posterior samples;
//! - [`compare::compare`]: Bayes factors and posterior model probabilities;
//! - [`diagnostics`]: ESS, split R-hat, weight statistics;
//! - [`linalg`]: sample moments and the Cholesky factor of proposal covariances.

// NaN-aware comparisons (`!(x > 0.0)`) and index loops over small matrices are deliberate.
#![allow(clippy::neg_cmp_op_on_partial_ord, clippy::needless_range_loop)]

pub mod compare;
pub mod config;
pub mod diagnostics;
pub mod driver;
pub mod evidence;
pub mod linalg;
pub mod metropolis;
mod mh;
mod mixture;
pub mod record;
pub mod sampler;
pub mod surrogate;
pub mod target;
pub mod tmcmc;

pub use compare::{Candidate, Comparison, compare};
pub use config::{MemoryEstimate, SamplerConfig};
pub use driver::{Checkpointing, Observer};
pub use evidence::bridge_sampling;
#[doc(hidden)]
pub use inventory;
pub use metropolis::{Metropolis, MetropolisOptions};
pub use record::{Cost, RunReport, RunSummary, StepReport, StepSummary};
pub use sampler::{
    LogEvidence, Progress, RunDiagnostics, RunResult, SampleSet, Sampler, SamplerError, Silent, StepRecord,
};
pub use surrogate::{SurrogateOptions, SurrogateTmcmc};
pub use target::Target;
pub use tmcmc::{Tmcmc, TmcmcOptions};
