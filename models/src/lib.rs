//! Pisces models: the 2-D Brinkman micro-swimmer, toy validation models with analytic
//! posteriors, and plug-ins (shared libraries, external programs).

pub mod plugin;
pub mod swimmer;
pub mod toy;
