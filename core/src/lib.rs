//! Pisces core: the traits every model, noise model and sampler is written against.
//!
//! A [`Posterior`] ties a [`Prior`] to a [`Likelihood`]; the usual likelihood is a
//! [`ForwardModel`] plus a [`NoiseModel`] plus a [`Dataset`] ([`DataLikelihood`]).
//! Log-prior and log-likelihood stay separate all the way down, because tempering
//! and evidence estimation need them apart.

pub mod batch;
pub mod config;
pub mod dataset;
pub mod error;
pub mod failures;
pub mod file;
pub mod framed;
pub mod journal;
pub mod layers;
pub mod likelihood;
pub mod math;
pub mod model;
pub mod noise;
pub mod posterior;
pub mod prior;
pub mod rng;

pub use batch::{Evaluator, Quantity};
pub use config::{DataConfig, Problem, ProblemConfig};
pub use dataset::{Dataset, DatasetMeta};
pub use error::Error;
pub use failures::Failures;
pub use journal::Journal;
pub use likelihood::{DataLikelihood, Factored, Likelihood, TargetConfig};
pub use model::{BuildContext, ForwardModel, ModelConfig, ModelError, OutputLayout};
pub use noise::{
    GaussianNoise, GroupIndex, GroupParam, GroupValue, Groups, NoiseConfig, NoiseModel, NoiseParam, NoiseRole,
};
pub use posterior::{EvalCounts, Posterior};
pub use prior::{JointPrior, Prior, PriorTable, ProductPrior, Univariate, build_prior};
pub use rng::Stream;

// Re-exported so plug-in crates register configs with the same typetag version.
pub use typetag;
