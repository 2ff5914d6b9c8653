//! Pisces: Bayesian uncertainty quantification for expensive simulators.
//!
//! A thin facade over the workspace crates, plus the run directory's files ([`run_dir`]),
//! the pictures ([`plot`]) and the command line ([`cli`]: `main` for your own binary).

pub use pisces_core as core;
pub use pisces_harness as harness;
pub use pisces_models as models;
pub use pisces_samplers as samplers;

pub mod cli;
pub mod plot;
pub mod run_dir;
