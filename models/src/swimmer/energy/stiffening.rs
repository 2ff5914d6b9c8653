//! Strain-stiffening bending, an alternative constitutive law for the flagellum:
//! `E = K · h · Σ [(κ_i − ζ_i)² + (κ_i − ζ_i)⁴ / κ_s²]`, which is the standard quadratic
//! law for small curvature errors and stiffens beyond the curvature scale `κ_s`.

use super::bending::{Bending, Profile};

/// Stiffening bending energy over point triples `[P−, P, P+]`: the [`Bending`] loop with
/// the profile [`Stiffening`].
pub type StiffeningBending = Bending<Stiffening>;

/// The stiffening profile `φ(Δ) = Δ² + Δ⁴/κ_s²`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stiffening {
    /// `1/κ_s²`.
    inv_ks2: f64,
}

impl Stiffening {
    /// The profile of curvature scale `kappa_s` (finite and > 0).
    pub fn new(kappa_s: f64) -> Self {
        Stiffening { inv_ks2: 1.0 / (kappa_s * kappa_s) }
    }
}

impl Profile for Stiffening {
    #[inline(always)]
    fn phi(&self, d: f64) -> f64 {
        let d2 = d * d;
        d2 + d2 * d2 * self.inv_ks2
    }
    #[inline(always)]
    fn w_dphi(&self, w: f64, d: f64) -> f64 {
        w * (2.0 * d + 4.0 * d * d * d * self.inv_ks2)
    }
}
