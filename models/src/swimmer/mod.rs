//! The micro-swimmer forward model (`../shared/spec/swimmer-model.md`): elastic swimmers
//! in a 2-D Brinkman fluid, `[model] type = "swimmer"` (`docs/models.md`).
//!
//! Pieces: [`geometry`] (initial points, index layout), [`energy`] (one term per file,
//! exact gradients), [`kernel`] (the fluid), [`integrate`] (forward Euler, failure
//! detection), [`observe`] (head velocities, distances, trajectories), [`model`] (the
//! configuration and the [`ForwardModel`](pisces_core::ForwardModel)).

pub mod energy;
pub mod geometry;
pub mod integrate;
pub mod kernel;
pub mod model;
pub mod observe;

pub use model::{BrinkmanletConfig, FluidConfig, Observe, SwimmerConfig, SwimmerModel};
