//! Pisces models: the 2-D Brinkman micro-swimmer, toy validation models with analytic
//! posteriors, plug-ins (shared libraries, external programs) and UM-Bridge servers.

pub mod plugin;
pub mod swimmer;
pub mod toy;
pub mod umbridge;
