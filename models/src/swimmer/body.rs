//! The swimmer's constitutive law (`[model.body]`, `type = "..."`): which energy terms
//! make one swimmer's body, with the standard sperm body (spec §3) as the default.
//!
//! A body names its own real-valued fields (which `infer` may name, like the fluid's); the
//! stiffnesses and beat shared by all bodies (`K_C`, `K_T`, …, `a`, `omega`) stay fields
//! of `[model]`. A new constitutive law is a new [`BodyConfig`] implementation.

use super::energy::{Elastic, EnergyTerm, Points, standard_terms, stiffening_terms};
use super::geometry::Layout;
use pisces_core::ModelError;
use serde::{Deserialize, Serialize};
use std::fmt::Debug;

/// The body of a swimmer model: named real values and the energy terms built from them.
#[typetag::serde(tag = "type")]
pub trait BodyConfig: Debug + Send + Sync {
    /// Names of the body's own real-valued fields (may be empty).
    fn names(&self) -> Vec<&'static str>;
    /// Their configured values, in the order of [`BodyConfig::names`].
    fn values(&self) -> Vec<f64>;
    /// Error unless `values` (in the order of `names`) are valid; names the field.
    fn check(&self, values: &[f64]) -> Result<(), ModelError>;
    /// The energy terms of one swimmer (local indices, rest shape `rest`).
    fn terms(&self, values: &[f64], layout: &Layout, e: &Elastic, rest: Points<'_>) -> Vec<Box<dyn EnergyTerm>>;
    /// A boxed copy.
    fn clone_box(&self) -> Box<dyn BodyConfig>;
}

/// The spec's sperm body (`type = "standard"`): quadratic bending of flagellum and head,
/// Hookean springs, neck springs and neck angle.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StandardBody {}

#[typetag::serde(name = "standard")]
impl BodyConfig for StandardBody {
    fn names(&self) -> Vec<&'static str> {
        Vec::new()
    }
    fn values(&self) -> Vec<f64> {
        Vec::new()
    }
    fn check(&self, _values: &[f64]) -> Result<(), ModelError> {
        Ok(())
    }
    fn terms(&self, _values: &[f64], layout: &Layout, e: &Elastic, rest: Points<'_>) -> Vec<Box<dyn EnergyTerm>> {
        standard_terms(layout, e, rest)
    }
    fn clone_box(&self) -> Box<dyn BodyConfig> {
        Box::new(self.clone())
    }
}

/// The standard body with strain-stiffening flagellum bending (`type = "stiffening"`):
/// `K_C ds Σ [(κ − ζ)² + (κ − ζ)⁴/κ_s²]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StiffeningBody {
    /// Curvature scale `κ_s > 0` at which the quartic part equals the quadratic. Default 5
    /// (the beat's largest preferred curvature is about 5.2; much smaller needs a smaller Δt).
    pub kappa_s: f64,
}

impl Default for StiffeningBody {
    fn default() -> Self {
        StiffeningBody { kappa_s: 5.0 }
    }
}

#[typetag::serde(name = "stiffening")]
impl BodyConfig for StiffeningBody {
    fn names(&self) -> Vec<&'static str> {
        vec!["kappa_s"]
    }
    fn values(&self) -> Vec<f64> {
        vec![self.kappa_s]
    }
    fn check(&self, values: &[f64]) -> Result<(), ModelError> {
        let k = values[0];
        if !(k.is_finite() && k > 0.0) {
            return Err(ModelError::config("kappa_s", format!("must be finite and > 0, got {k}")));
        }
        Ok(())
    }
    fn terms(&self, values: &[f64], layout: &Layout, e: &Elastic, rest: Points<'_>) -> Vec<Box<dyn EnergyTerm>> {
        stiffening_terms(layout, e, rest, values[0])
    }
    fn clone_box(&self) -> Box<dyn BodyConfig> {
        Box::new(self.clone())
    }
}
