//! The swimmer's elastic energy (spec §3), one term per file.
//!
//! Every term is a value with [`EnergyTerm::energy`] and an exact
//! [`EnergyTerm::add_gradient`]; a swimmer's [`Body`] sums them. Terms see one swimmer's
//! points (indices local to the swimmer), so swimmers interact only through the fluid.
//! An alternative constitutive law is a new term, or for bending a new [`Profile`] `φ`
//! for the [`Bending`] loop; another beat form is a new [`CurvatureTarget`].

mod bending;
mod neck_angle;
mod springs;
mod stiffening;

pub use bending::{Bending, ConstantCurvature, CurvatureTarget, Profile, Quadratic, TravelingWave, curvature};
pub use neck_angle::NeckAngle;
pub use springs::Springs;
pub use stiffening::{Stiffening, StiffeningBending};

use super::geometry::Layout;
use std::fmt::Debug;

/// Positions of one swimmer's points (structure of arrays).
#[derive(Debug, Clone, Copy)]
pub struct Points<'a> {
    pub x: &'a [f64],
    pub y: &'a [f64],
}

/// Gradient buffers of one swimmer's points, ∂E/∂x and ∂E/∂y.
#[derive(Debug)]
pub struct Gradient<'a> {
    pub x: &'a mut [f64],
    pub y: &'a mut [f64],
}

impl Gradient<'_> {
    /// Add `(gx, gy)` to point `i`.
    #[inline(always)]
    pub fn add(&mut self, i: usize, gx: f64, gy: f64) {
        self.x[i] += gx;
        self.y[i] += gy;
    }
}

/// One term of the elastic energy.
pub trait EnergyTerm: Send + Sync + Debug {
    /// Short name (for diagnostics and tests).
    fn name(&self) -> &str;
    /// The term's energy at time `t`.
    fn energy(&self, p: Points<'_>, t: f64) -> f64;
    /// Add the exact gradient ∂E/∂P of the term at time `t` to `g`.
    fn add_gradient(&self, p: Points<'_>, t: f64, g: &mut Gradient<'_>);
}

/// The elastic body of one swimmer: the sum of its energy terms.
#[derive(Debug)]
pub struct Body {
    pub terms: Vec<Box<dyn EnergyTerm>>,
}

impl Body {
    /// Total energy.
    pub fn energy(&self, p: Points<'_>, t: f64) -> f64 {
        self.terms.iter().map(|term| term.energy(p, t)).sum()
    }
    /// Overwrite `g` with the gradient of the total energy.
    pub fn gradient(&self, p: Points<'_>, t: f64, g: &mut Gradient<'_>) {
        g.x.fill(0.0);
        g.y.fill(0.0);
        for term in &self.terms {
            term.add_gradient(p, t, g);
        }
    }
}

/// Stiffnesses and beat form of the standard swimmer (spec §3).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Elastic {
    /// Flagellum bending stiffness `K_C`.
    pub k_c: f64,
    /// Flagellum spring stiffness `K_T`.
    pub k_t: f64,
    /// Head bending stiffness `K_HC`.
    pub k_hc: f64,
    /// Head spring stiffness `K_HT`.
    pub k_ht: f64,
    /// Neck spring stiffness `K_NT`.
    pub k_nt: f64,
    /// Neck angle stiffness `K_NA`.
    pub k_na: f64,
    /// Head radius `H_r` (target head curvature `1/H_r`).
    pub head_radius: f64,
    /// Preferred curvature of the flagellum.
    pub wave: TravelingWave,
}

/// The flagellum's bending triples (interior points X_2 … X_{N_F−1}) and their arc lengths.
fn flagellum_triples(layout: &Layout) -> (Vec<[usize; 3]>, Vec<f64>) {
    let (nf, ds) = (layout.n_flagellum, layout.ds());
    ((1..nf - 1).map(|i| [i - 1, i, i + 1]).collect(), (1..nf - 1).map(|i| i as f64 * ds).collect())
}

/// The spec's six terms with the flagellum's quadratic bending replaced by
/// [`StiffeningBending`] with curvature scale `kappa_s` (same stiffness `K_C` and beat).
pub fn stiffening_terms(layout: &Layout, e: &Elastic, rest: Points<'_>, kappa_s: f64) -> Vec<Box<dyn EnergyTerm>> {
    let mut terms = standard_terms(layout, e, rest);
    let (triples, s) = flagellum_triples(layout);
    let target = Box::new(e.wave.on_grid(&s));
    let (w, profile) = (e.k_c * layout.ds(), Stiffening::new(kappa_s));
    terms[0] = Box::new(StiffeningBending::with_profile("flagellum_bending", triples, w, profile, target));
    terms
}

/// The spec's six terms for one swimmer, rest lengths taken from `rest` (the swimmer's
/// initial points, local indices): flagellum bending and springs, head bending and
/// springs, neck springs, neck angle.
pub fn standard_terms(layout: &Layout, e: &Elastic, rest: Points<'_>) -> Vec<Box<dyn EnergyTerm>> {
    let nf = layout.n_flagellum;
    let nh = layout.n_head;
    let ds = layout.ds();
    let half = nh / 2;

    // Flagellum bending: interior points X_2 … X_{N_F−1}, h = ds, s_k = (k−1) ds.
    let (triples, s) = flagellum_triples(layout);
    let flag_bend = Bending::new("flagellum_bending", triples, e.k_c * ds, Box::new(e.wave.on_grid(&s)));

    // Flagellum springs X_k–X_{k+1}, rest length ds.
    let pairs: Vec<[usize; 2]> = (0..nf - 1).map(|i| [i, i + 1]).collect();
    let rest_ds = vec![ds; pairs.len()];
    let flag_springs = Springs::new("flagellum_springs", pairs, rest_ds, e.k_t);

    // Head bending around the circle, h_H = H_r dθ, target 1/H_r.
    let h = |m: usize| layout.head(m);
    let triples: Vec<[usize; 3]> = (0..nh).map(|m| [h(m + nh - 1), h(m), h(m + 1)]).collect();
    let head_bend = Bending::new(
        "head_bending",
        triples,
        e.k_hc * e.head_radius * layout.dtheta(),
        Box::new(ConstantCurvature(1.0 / e.head_radius)),
    );

    // Head springs: circle neighbours and opposite points; rest = initial distances.
    let mut pairs: Vec<[usize; 2]> = (0..nh).map(|m| [h(m), h(m + 1)]).collect();
    pairs.extend((0..half).map(|m| [h(m), h(m + half)]));
    let head_springs = Springs::at_rest("head_springs", pairs, e.k_ht, rest);

    // Neck springs: X_N–Y_{h−1}, X_N–Y_h, X_N–Y_{h+1}, X_{N−1}–Y_{h−1}, X_{N−1}–Y_{h+1}.
    let (xn, xn1) = (layout.neck(), layout.neck() - 1);
    let pairs = vec![[xn, h(half - 1)], [xn, h(half)], [xn, h(half + 1)], [xn1, h(half - 1)], [xn1, h(half + 1)]];
    let neck_springs = Springs::at_rest("neck_springs", pairs, e.k_nt, rest);

    // Neck angle: z1 = Y_h − X_N, z2 = Y_{h+1} − Y_{h−1}, weight K_NA ds.
    let neck_angle = NeckAngle::at_rest([xn, h(half)], [h(half - 1), h(half + 1)], e.k_na * ds, rest);

    vec![
        Box::new(flag_bend),
        Box::new(flag_springs),
        Box::new(head_bend),
        Box::new(head_springs),
        Box::new(neck_springs),
        Box::new(neck_angle),
    ]
}
