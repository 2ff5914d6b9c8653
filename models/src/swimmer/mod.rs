//! The micro-swimmer forward model (`../shared/spec/swimmer-model.md`): elastic swimmers
//! in a 2-D Brinkman fluid, `[model] type = "swimmer"` (`docs/models.md`).
//!
//! Pieces: [`geometry`] (initial points, index layout), [`energy`] (one term per file,
//! exact gradients), [`body`] (the configurable constitutive law), [`kernel`] (the fluid),
//! [`integrate`] (forward Euler, failure detection), [`observe`] (head velocities,
//! distances, trajectories), [`model`] (the configuration and the
//! [`ForwardModel`](pisces_core::ForwardModel)).

pub mod body;
pub mod energy;
pub mod geometry;
pub mod integrate;
pub mod kernel;
pub mod model;
pub mod observe;

pub use body::{BodyConfig, StandardBody, StiffeningBody};
pub use model::{BrinkmanletConfig, FluidConfig, Observe, StokesletConfig, SwimmerConfig, SwimmerModel};
