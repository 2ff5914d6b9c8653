//! Bending energy `K · h · Σ (κ_i − ζ_i(t))²` over point triples (spec §3), with the
//! discrete curvature `κ = 4 (a × b) / |a|³`, `a = P+ − P−`, `b = P+ − 2P + P−`.

use super::{EnergyTerm, Gradient, Points};
use std::fmt::Debug;

/// Triples handled per call of [`CurvatureTarget::fill`] (a stack buffer: no allocation).
const CHUNK: usize = 64;

/// Preferred curvature of each triple of a [`Bending`] term as a function of time.
/// A new beat form is a new implementation of this trait.
pub trait CurvatureTarget: Send + Sync + Debug {
    /// Write the preferred curvature of triples `first .. first + out.len()` at time `t`.
    fn fill(&self, t: f64, first: usize, out: &mut [f64]);
}

/// The same preferred curvature everywhere, at all times (the head: `1/H_r`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ConstantCurvature(pub f64);

impl CurvatureTarget for ConstantCurvature {
    fn fill(&self, _t: f64, _first: usize, out: &mut [f64]) {
        out.fill(self.0);
    }
}

/// The spec's beat form: second s-derivative of `ŷ = a (1 − s) sin(ηs − ωt + φ)`,
/// `ζ̂(s, t) = −a [ 2η cos(ηs − ωt + φ) + (1 − s) η² sin(ηs − ωt + φ) ]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TravelingWave {
    /// Amplitude `a`.
    pub amplitude: f64,
    /// Wavenumber `η`.
    pub wavenumber: f64,
    /// Angular frequency `ω` (sign included).
    pub omega: f64,
    /// Phase `φ` (π mirrors the beat in y).
    pub phase: f64,
}

impl TravelingWave {
    /// `ζ̂(s, t)` evaluated directly.
    pub fn curvature(&self, s: f64, t: f64) -> f64 {
        let (a, eta) = (self.amplitude, self.wavenumber);
        let arg = eta * s - self.omega * t + self.phase;
        -a * (2.0 * eta * arg.cos() + (1.0 - s) * eta * eta * arg.sin())
    }
    /// The wave sampled at fixed arc lengths `s`: `ζ̂_k(t) = A_k cos ωt + B_k sin ωt`,
    /// so a time step costs one sine and cosine instead of one per point.
    pub fn on_grid(&self, s: &[f64]) -> WaveOnGrid {
        let (a, eta) = (self.amplitude, self.wavenumber);
        let mut ca = Vec::with_capacity(s.len());
        let mut cb = Vec::with_capacity(s.len());
        for &sk in s {
            let psi = eta * sk + self.phase;
            let (sp, cp) = psi.sin_cos();
            let w = (1.0 - sk) * eta * eta;
            ca.push(-a * (2.0 * eta * cp + w * sp));
            cb.push(-a * (2.0 * eta * sp - w * cp));
        }
        WaveOnGrid { omega: self.omega, ca, cb }
    }
}

/// A [`TravelingWave`] bound to the arc lengths of a bending term's triples.
#[derive(Debug, Clone, PartialEq)]
pub struct WaveOnGrid {
    omega: f64,
    ca: Vec<f64>,
    cb: Vec<f64>,
}

impl CurvatureTarget for WaveOnGrid {
    fn fill(&self, t: f64, first: usize, out: &mut [f64]) {
        let (s, c) = (self.omega * t).sin_cos();
        let n = out.len();
        let (ca, cb) = (&self.ca[first..first + n], &self.cb[first..first + n]);
        for ((o, &a), &b) in out.iter_mut().zip(ca).zip(cb) {
            *o = a * c + b * s;
        }
    }
}

/// Discrete curvature at `P` from its neighbours (`P−` the lower index).
pub fn curvature(pm: [f64; 2], p: [f64; 2], pp: [f64; 2]) -> f64 {
    let (ax, ay) = (pp[0] - pm[0], pp[1] - pm[1]);
    let (bx, by) = (pp[0] - 2.0 * p[0] + pm[0], pp[1] - 2.0 * p[1] + pm[1]);
    let a2 = ax * ax + ay * ay;
    4.0 * (ax * by - ay * bx) / (a2 * a2.sqrt())
}

/// The stiffness profile of a bending law: each triple's energy is `w φ(Δ)`, `Δ = κ − ζ(t)`.
/// A new constitutive law for bending is a new implementation, used as `Bending<P>`.
pub trait Profile: Send + Sync + Debug {
    /// `φ(Δ)`.
    fn phi(&self, d: f64) -> f64;
    /// `w φ′(Δ)`, the triple's ∂E/∂κ (w inside so each law keeps its own rounding order).
    fn w_dphi(&self, w: f64, d: f64) -> f64;
}

/// The spec's quadratic law, `φ(Δ) = Δ²`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Quadratic;

impl Profile for Quadratic {
    #[inline(always)]
    fn phi(&self, d: f64) -> f64 {
        d * d
    }
    #[inline(always)]
    fn w_dphi(&self, w: f64, d: f64) -> f64 {
        2.0 * w * d
    }
}

/// Bending energy over point triples `[P−, P, P+]`, with stiffness profile `P`.
#[derive(Debug)]
pub struct Bending<P = Quadratic> {
    name: String,
    triples: Vec<[usize; 3]>,
    /// Stiffness times the spacing h.
    weight: f64,
    profile: P,
    target: Box<dyn CurvatureTarget>,
    /// `Some(first)` when triple k is `[first + k, first + k + 1, first + k + 2]` (a chain:
    /// the flagellum), which takes a loop without index lookups.
    chain: Option<usize>,
}

/// Gradient of `w φ(κ − z)` in `a = P+ − P−` and `b = P+ − 2P + P−`: `(∂a, ∂b)`.
#[inline(always)]
fn bend_partials<P: Profile>(profile: &P, w: f64, z: f64, ax: f64, ay: f64, bx: f64, by: f64) -> (f64, f64, f64, f64) {
    let a2 = ax * ax + ay * ay;
    let inv_a2 = 1.0 / a2;
    let inv_a3 = inv_a2 * inv_a2.sqrt();
    let cross = ax * by - ay * bx;
    let kappa = 4.0 * cross * inv_a3;
    // dE/dκ = w φ′(κ − z); ∂κ/∂a = 4/|a|³ (b_y, −b_x) − 12 (a × b) a/|a|⁵; ∂κ/∂b = 4/|a|³ (−a_y, a_x).
    let s = profile.w_dphi(w, kappa - z) * 4.0 * inv_a3;
    let r = 3.0 * cross * inv_a2;
    (s * (by - r * ax), s * (-bx - r * ay), s * (-ay), s * ax)
}

impl Bending {
    /// `E = weight · Σ_i (κ_i − ζ_i(t))²`, `weight = K · h`.
    pub fn new(
        name: impl Into<String>,
        triples: Vec<[usize; 3]>,
        weight: f64,
        target: Box<dyn CurvatureTarget>,
    ) -> Self {
        Bending::with_profile(name, triples, weight, Quadratic, target)
    }
}

impl<P: Profile> Bending<P> {
    /// `E = weight · Σ_i φ(κ_i − ζ_i(t))`, `weight = K · h`, `φ` given by `profile`.
    pub fn with_profile(
        name: impl Into<String>,
        triples: Vec<[usize; 3]>,
        weight: f64,
        profile: P,
        target: Box<dyn CurvatureTarget>,
    ) -> Self {
        let chain = match triples.first() {
            Some(&[a, _, _]) if triples.iter().enumerate().all(|(k, &t)| t == [a + k, a + k + 1, a + k + 2]) => Some(a),
            _ => None,
        };
        Bending { name: name.into(), triples, weight, profile, target, chain }
    }
}

impl<P: Profile> EnergyTerm for Bending<P> {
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
                let k = curvature([p.x[m], p.y[m]], [p.x[i], p.y[i]], [p.x[q], p.y[q]]);
                e += self.profile.phi(k - z);
            }
        }
        self.weight * e
    }

    fn add_gradient(&self, p: Points<'_>, t: f64, g: &mut Gradient<'_>) {
        let mut zeta = [0.0; CHUNK];
        let (w, prof) = (self.weight, &self.profile);
        for (c, chunk) in self.triples.chunks(CHUNK).enumerate() {
            let first = c * CHUNK;
            let m = chunk.len();
            let zeta = &mut zeta[..m];
            self.target.fill(t, first, zeta);
            if let Some(a) = self.chain {
                let a = a + first;
                let (x, y) = (&p.x[a..a + m + 2], &p.y[a..a + m + 2]);
                let (gx, gy) = (&mut g.x[a..a + m + 2], &mut g.y[a..a + m + 2]);
                // Point k + 2 gets += (triple k), then −= (k + 1), then += (k + 2): the same
                // operations in the same order as updating gx in place, with the two points
                // still open carried in registers (g0 for k, g1 for k + 1), not through memory.
                let (mut g0x, mut g0y, mut g1x, mut g1y) = (gx[0], gy[0], gx[1], gy[1]);
                for k in 0..m {
                    let (ax, ay) = (x[k + 2] - x[k], y[k + 2] - y[k]);
                    let (bx, by) = (x[k + 2] - 2.0 * x[k + 1] + x[k], y[k + 2] - 2.0 * y[k + 1] + y[k]);
                    let (dax, day, dbx, dby) = bend_partials(prof, w, zeta[k], ax, ay, bx, by);
                    let g2x = gx[k + 2] + (dax + dbx);
                    let g2y = gy[k + 2] + (day + dby);
                    g1x -= 2.0 * dbx;
                    g1y -= 2.0 * dby;
                    gx[k] = g0x + (dbx - dax);
                    gy[k] = g0y + (dby - day);
                    (g0x, g0y, g1x, g1y) = (g1x, g1y, g2x, g2y);
                }
                (gx[m], gy[m], gx[m + 1], gy[m + 1]) = (g0x, g0y, g1x, g1y);
                continue;
            }
            for (&[m, i, q], &z) in chunk.iter().zip(zeta.iter()) {
                let (ax, ay) = (p.x[q] - p.x[m], p.y[q] - p.y[m]);
                let (bx, by) = (p.x[q] - 2.0 * p.x[i] + p.x[m], p.y[q] - 2.0 * p.y[i] + p.y[m]);
                let (dax, day, dbx, dby) = bend_partials(prof, w, z, ax, ay, bx, by);
                // a = P+ − P−, b = P+ − 2P + P−.
                g.add(q, dax + dbx, day + dby);
                g.add(i, -2.0 * dbx, -2.0 * dby);
                g.add(m, dbx - dax, dby - day);
            }
        }
    }
}
