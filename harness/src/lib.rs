//! The statistical test harness of Pisces: every sampler — ours and a user's — is validated
//! the same way, on problems whose answer is known exactly. Use it as a dev-dependency
//! (docs/toy-models.md, "Testing your own sampler").
//!
//! - [`Setup`]: a run configuration (a problem plus a `[sampler]` table, the format
//!   `pisces run` reads; the shipped ones are `examples/toy/*.toml`, [`Setup::example`])
//!   becomes a built posterior, a sampler and the exact [`Reference`]
//!   (`pisces_models::toy::analytic` of the same tables); [`Setup::run`] runs the
//!   configured sampler, [`Setup::run_sampler`] any [`pisces_samplers::Sampler`] — a
//!   user's own — through the same driver.
//! - [`Tables`]: the same configuration deserialized but not built, for checks that build
//!   the pieces themselves or have no exact answer.
//! - [`sbc`]: simulation-based calibration, the check of a sampler on a problem without an
//!   exact answer (ranks of the truth among posterior draws over replicates simulated from
//!   the prior); the engine of `pisces sbc`, so it returns typed errors ([`sbc::SbcError`])
//!   rather than panicking, and [`sbc::calibrate_sampler`] with
//!   [`sbc::Calibration::failures`] is the test of it.
//! - [`LinearGaussian`]: a seeded linear-Gaussian problem built in code (any dimension),
//!   with its exact posterior, evidence and exact posterior draws.
//! - [`check`] compares a run with a reference and returns a [`Report`]: one [`Check`] per
//!   posterior mean, covariance entry, log-evidence and mode weight, each with its observed
//!   error, its Monte Carlo standard error and its tolerance ([`Tolerances`]).
//!   [`Report::assert_passed`] and, for negative controls, [`Report::assert_failed`].
//!
//! Apart from [`sbc`], this is test support: bad input (a configuration that does not build, a problem with
//! no exact answer) panics with the problem's label, which fails the calling test.
//!
//! # Tolerances
//!
//! Moments: for a statistic g (θᵢ for a mean, (θᵢ − θ̄ᵢ)(θⱼ − θ̄ⱼ) for a covariance entry)
//! the Monte Carlo standard error of its sample average is se = sqrt(Var̂(g) / ESS_g) and
//! the tolerance is `k_sigma`·se (k = 4 by default: under a correct sampler and an exact
//! se, |error| > 4 se has probability 6e-5 per check). ESS_g comes from [`EssMethod`]:
//!
//! - Metropolis: Stan's multi-chain ESS of g over the split chains (the run's samples are
//!   its chains, concatenated in order; `diagnostics.chains` gives their number);
//! - TMCMC (and any other sampler): batch means over the sample order. TMCMC emits each
//!   stage's chains in the order of their starting sample, so by induction every
//!   genealogical subtree (every stage-0 "Eve" lineage in particular) is a contiguous block
//!   of the final samples. The correlation between samples (chain states, resampling
//!   duplicates, shared ancestors) is therefore between neighbours in this order, and batch
//!   means over large contiguous batches capture it. We take the larger se of 20 and 40
//!   batches. The batch-means se is itself uncertain (19 degrees of freedom: ±16 %
//!   relative), which k = 4 absorbs; `tmcmc_mean_standard_errors_are_calibrated` in
//!   tests/samplers.rs measures the coverage of this se over 20 seeds. A sampler of your
//!   own must emit correlated samples next to each other for this se to hold;
//! - `Inflation(f)`: ESS = N / f, a stated inflation factor.
//!
//! Log-evidence: an absolute tolerance (0.15 at N = 2000 for TMCMC by default); the
//! observed error is also given in units of the reported standard error.
//! Mode weights: the fraction of samples in each bin of
//! [`ModeWeights`](pisces_models::toy::ModeWeights) against the exact mass, absolute
//! tolerance 0.05 (the binomial se at N = 2000 is ≤ 0.011, so 0.05 allows a variance
//! inflation up to ~20 for the mode-weight estimate, which TMCMC's weights set early in the
//! run, on few lineages).

mod check;
mod linear;
pub mod sbc;
mod setup;

pub use check::{Check, EssMethod, Report, Tolerances, check, evidence_check, mc_se};
pub use linear::{LinearGaussian, exact_posterior, moments};
pub use setup::{Reference, Setup, Tables, examples_dir};
