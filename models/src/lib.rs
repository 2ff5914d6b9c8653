//! Pisces models: the 2-D Brinkman micro-swimmer and toy validation models with
//! analytic posteriors.

pub mod swimmer;
pub mod toy;
