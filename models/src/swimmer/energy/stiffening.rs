//! Strain-stiffening bending, an alternative constitutive law for the flagellum:
//! `E = K · h · Σ [(κ_i − ζ_i)² + (κ_i − ζ_i)⁴ / κ_s²]`, which is the standard quadratic
//! law for small curvature errors and stiffens beyond the curvature scale `κ_s`.

use super::bending::{CurvatureTarget, curvature};
use super::{EnergyTerm, Gradient, Points};

/// Triples handled per call of [`CurvatureTarget::fill`] (a stack buffer: no allocation).
const CHUNK: usize = 64;

/// Stiffening bending energy over point triples `[P−, P, P+]`.
#[derive(Debug)]
pub struct StiffeningBending {
    name: String,
    triples: Vec<[usize; 3]>,
    /// Stiffness times the spacing h.
    weight: f64,
    /// `1/κ_s²`.
    inv_ks2: f64,
    target: Box<dyn CurvatureTarget>,
}

impl StiffeningBending {
    /// `E = weight · Σ (Δ² + Δ⁴/κ_s²)`, `Δ = κ − ζ(t)`; `kappa_s` must be finite and > 0.
    pub fn new(
        name: impl Into<String>,
        triples: Vec<[usize; 3]>,
        weight: f64,
        kappa_s: f64,
        target: Box<dyn CurvatureTarget>,
    ) -> Self {
        StiffeningBending { name: name.into(), triples, weight, inv_ks2: 1.0 / (kappa_s * kappa_s), target }
    }
}

impl EnergyTerm for StiffeningBending {
    fn name(&self) -> &str {
        &self.name
    }

    fn energy(&self, p: Points<'_>, t: f64) -> f64 {
        let mut zeta = [0.0; CHUNK];
        let mut e = 0.0;
        for (c, chunk) in self.triples.chunks(CHUNK).enumerate() {
            let zeta = &mut zeta[..chunk.len()];
            self.target.fill(t, c * CHUNK, zeta);
            for (&[m, i, q], &z) in chunk.iter().zip(zeta.iter()) {
                let d = curvature([p.x[m], p.y[m]], [p.x[i], p.y[i]], [p.x[q], p.y[q]]) - z;
                let d2 = d * d;
                e += d2 + d2 * d2 * self.inv_ks2;
            }
        }
        self.weight * e
    }

    fn add_gradient(&self, p: Points<'_>, t: f64, g: &mut Gradient<'_>) {
        let mut zeta = [0.0; CHUNK];
        let w = self.weight;
        for (c, chunk) in self.triples.chunks(CHUNK).enumerate() {
            let zeta = &mut zeta[..chunk.len()];
            self.target.fill(t, c * CHUNK, zeta);
            for (&[m, i, q], &z) in chunk.iter().zip(zeta.iter()) {
                // a = P+ − P−, b = P+ − 2P + P−, κ = 4 (a × b)/|a|³.
                let (ax, ay) = (p.x[q] - p.x[m], p.y[q] - p.y[m]);
                let (bx, by) = (p.x[q] - 2.0 * p.x[i] + p.x[m], p.y[q] - 2.0 * p.y[i] + p.y[m]);
                let inv_a2 = 1.0 / (ax * ax + ay * ay);
                let inv_a3 = inv_a2 * inv_a2.sqrt();
                let cross = ax * by - ay * bx;
                let d = 4.0 * cross * inv_a3 - z;
                // dE/dκ = w (2Δ + 4Δ³/κ_s²); ∂κ/∂a, ∂κ/∂b as in the quadratic term.
                let s = w * (2.0 * d + 4.0 * d * d * d * self.inv_ks2) * 4.0 * inv_a3;
                let r = 3.0 * cross * inv_a2;
                let (dax, day, dbx, dby) = (s * (by - r * ax), s * (-bx - r * ay), s * (-ay), s * ax);
                g.add(q, dax + dbx, day + dby);
                g.add(i, -2.0 * dbx, -2.0 * dby);
                g.add(m, dbx - dax, dby - day);
            }
        }
    }
}
