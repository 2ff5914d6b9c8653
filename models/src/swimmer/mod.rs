//! The micro-swimmer forward model (`../shared/spec/swimmer-model.md`).

pub mod energy;
pub mod geometry;
pub mod kernel;
