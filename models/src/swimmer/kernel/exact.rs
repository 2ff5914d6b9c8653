//! Slow, exact evaluation of the regularized Brinkmanlet coefficients (H1, H2) at one r,
//! by adaptive Gauss–Kronrod quadrature of the radial integrals (see docs/kernel.md §2).
//! Used for `r` beyond the table, for checks and for the bench's error column; the table
//! itself is built by `table.rs` from the same formulas with panel-wise cumulative
//! integrals.

use super::bessel::{Bessel, EULER_GAMMA};
use std::f64::consts::PI;

/// Gauss–Kronrod 7/15 nodes (non-negative half) and weights.
const XGK: [f64; 8] = [
    0.991_455_371_120_812_6,
    0.949_107_912_342_758_5,
    0.864_864_423_359_769_1,
    0.741_531_185_599_394_4,
    0.586_087_235_467_691_1,
    0.405_845_151_377_397_2,
    0.207_784_955_007_898_5,
    0.0,
];
const WGK: [f64; 8] = [
    0.022_935_322_010_529_22,
    0.063_092_092_629_978_55,
    0.104_790_010_322_250_2,
    0.140_653_259_715_525_9,
    0.169_004_726_639_267_9,
    0.190_350_578_064_785_4,
    0.204_432_940_075_298_9,
    0.209_482_141_084_727_8,
];
const WG: [f64; 4] =
    [0.129_484_966_168_869_7, 0.279_705_391_489_276_7, 0.381_830_050_505_118_9, 0.417_959_183_673_469_4];

fn gk15<F: Fn(f64) -> f64>(f: &F, a: f64, b: f64) -> (f64, f64) {
    let c = 0.5 * (a + b);
    let h = 0.5 * (b - a);
    let fc = f(c);
    let mut k = fc * WGK[7];
    let mut g = fc * WG[3];
    for j in 0..7 {
        let x = h * XGK[j];
        let s = f(c - x) + f(c + x);
        k += WGK[j] * s;
        if j % 2 == 1 {
            g += WG[j / 2] * s;
        }
    }
    (k * h, (k - g).abs() * h)
}

/// Adaptive Gauss–Kronrod quadrature of `f` over [a, b] to absolute tolerance `tol`.
pub fn integrate<F: Fn(f64) -> f64>(f: &F, a: f64, b: f64, tol: f64) -> f64 {
    fn rec<F: Fn(f64) -> f64>(f: &F, a: f64, b: f64, tol: f64, whole: (f64, f64), depth: u32) -> f64 {
        let (v, e) = whole;
        if e <= tol || e <= 1e-15 * v.abs() || depth > 40 || (b - a) <= 1e-13 * a.abs().max(b.abs()) {
            return v;
        }
        let c = 0.5 * (a + b);
        let l = gk15(f, a, c);
        let r = gk15(f, c, b);
        rec(f, a, c, 0.5 * tol, l, depth + 1) + rec(f, c, b, 0.5 * tol, r, depth + 1)
    }
    if a == b {
        return 0.0;
    }
    rec(f, a, b, tol, gk15(f, a, b), 0)
}

/// The blob and its mass function.
#[derive(Debug, Clone, Copy)]
pub struct Blob {
    pub delta: f64,
}

impl Blob {
    /// φ_δ(ρ) = 3δ³/(2π (ρ²+δ²)^{5/2}).
    pub fn phi(&self, rho: f64) -> f64 {
        let d = self.delta;
        let rr = (rho * rho + d * d).sqrt();
        let q = d / rr;
        3.0 * q * q * q / (2.0 * PI * rr * rr)
    }
    /// m(r) = ∫_0^r φ ρ dρ = (1 − δ³/R³)/(2π), without cancellation for r ≪ δ.
    pub fn mass(&self, r: f64) -> f64 {
        let x = (r / self.delta) * (r / self.delta);
        -(-1.5 * x.ln_1p()).exp_m1() / (2.0 * PI)
    }
}

/// Closed-form regularized Stokeslet (α = 0) coefficients (Cortez 2001, same blob).
pub fn stokes(delta: f64, r: f64) -> (f64, f64) {
    let rr = (r * r + delta * delta).sqrt();
    let h1 = -(1.0 / (4.0 * PI)) * ((rr + delta).ln() - delta * (rr + 2.0 * delta) / ((rr + delta) * rr));
    let h2 = (1.0 / (4.0 * PI)) * (rr + 2.0 * delta) / ((rr + delta) * (rr + delta) * rr);
    (h1, h2)
}

/// The additive constant dropped from H1 for continuity as α → 0: the natural
/// Brinkmanlet H1 (which vanishes at infinity for α > 0) plus this constant tends to the
/// regularized Stokeslet H1 of the spec as α → 0.
pub fn h1_shift(alpha: f64) -> f64 {
    ((0.5 * alpha).ln() + EULER_GAMMA + 0.5) / (4.0 * PI)
}

/// Integral of a non-negative `f` over the panels between consecutive `edges` (sorted),
/// adaptively, to ~1e-17 of the whole.
fn integrate_panels<F: Fn(f64) -> f64>(f: &F, edges: &[f64]) -> f64 {
    let est: f64 = edges.windows(2).map(|w| gk15(f, w[0], w[1]).0.abs()).sum();
    if est == 0.0 {
        return 0.0;
    }
    let tol = 1e-17 * est;
    edges.windows(2).map(|w| integrate(f, w[0], w[1], tol)).sum()
}

fn sorted_edges(mut e: Vec<f64>, lo: f64, hi: f64) -> Vec<f64> {
    e.retain(|&x| x > lo && x < hi);
    e.push(lo);
    e.push(hi);
    e.sort_by(f64::total_cmp);
    e.dedup();
    e
}

/// Scaled radial integrals at r for α > 0:
/// `as_ = e^{−αr} ∫_0^r ρ³ Q(αρ) φ dρ`, `cs = e^{αr} ∫_r^∞ K0(αρ) φ ρ dρ`.
pub fn radial_integrals(alpha: f64, delta: f64, r: f64) -> (f64, f64) {
    let blob = Blob { delta };
    let w = 1.0 / alpha;
    let mut as_ = 0.0;
    if r > 0.0 {
        let fa = |rho: f64| {
            let b = Bessel::at((alpha * rho).max(1e-300));
            rho * rho * rho * b.qs * (-(alpha * (r - rho))).exp() * blob.phi(rho)
        };
        let mut e = Vec::new();
        let mut p = r;
        while p > delta * 1e-7 {
            p *= 0.5;
            e.push(p);
        }
        let mut k = 0.125;
        while k * w < r {
            e.push(r - k * w);
            k *= 2.0;
        }
        as_ = integrate_panels(&fa, &sorted_edges(e, 0.0, r));
    }
    let fc = |rho: f64| {
        let b = Bessel::at((alpha * rho).max(1e-300));
        b.k0s * (-(alpha * (rho - r))).exp() * blob.phi(rho) * rho
    };
    let base = r.max(delta);
    let mut hi = base * 4_194_304.0; // 2^22: the tail beyond is < 1e-19 of the integral
    hi = hi.min(r + 745.0 * w);
    let mut e = vec![delta];
    let mut p = delta;
    while p > delta * 1e-8 && p > r {
        p *= 0.5;
        e.push(p);
    }
    let mut p = base;
    while p < hi {
        p *= 2.0;
        e.push(p);
    }
    let mut k = 0.125;
    while r + k * w < hi {
        e.push(r + k * w);
        k *= 2.0;
    }
    let cs = integrate_panels(&fc, &sorted_edges(e, r, hi));
    (as_, cs)
}

/// Slow exact evaluation of (H1, H2) for one (α, δ); α < `ALPHA_STOKES` is the closed-form
/// Stokeslet.
#[derive(Debug, Clone)]
pub struct Exact {
    pub alpha: f64,
    pub delta: f64,
    /// Taylor coefficients of G_B in s = r² (γ_k), α > 0 only.
    gamma: Vec<f64>,
}

/// Below this α the kernel is the closed-form Stokeslet: the Brinkman correction to
/// force-free velocities is O(α² r² ln(1/α)) < 1e-30 for r ≤ 1e3, far below rounding,
/// while the radial integrals would need Bessel functions at arguments αρ near the
/// underflow limit (α = 1e-300).
pub const ALPHA_STOKES: f64 = 1e-20;

/// Relative s/δ² below which the Taylor expansion at 0 is used.
pub const TAYLOR_S: f64 = 1.0 / 16.0;

impl Exact {
    pub fn new(alpha: f64, delta: f64) -> Exact {
        let mut gamma = Vec::new();
        if alpha >= ALPHA_STOKES {
            let (_, c0) = radial_integrals(alpha, delta, 0.0);
            gamma = taylor_gamma(alpha, delta, -c0, 40);
        }
        Exact { alpha, delta, gamma }
    }

    /// (H1, H2) at r, with H1's α → 0 divergent constant removed (see `h1_shift`).
    pub fn coefficients(&self, r: f64) -> (f64, f64) {
        let (alpha, delta) = (self.alpha, self.delta);
        if alpha < ALPHA_STOKES {
            return stokes(delta, r);
        }
        let s = r * r;
        if s < TAYLOR_S * delta * delta {
            let (h1, h2) = taylor_eval(&self.gamma, s);
            return (h1 + h1_shift(alpha), h2);
        }
        let (as_, cs) = radial_integrals(alpha, delta, r);
        let (h1, h2) = combine(alpha, delta, r, as_, cs);
        (h1 + h1_shift(alpha), h2)
    }
}

/// Taylor coefficients γ_k of G_B(s) = Σ γ_k s^k from (Δ − α²) G_B = φ: with
/// φ = Σ φ_k s^k, 4(k+1)² γ_{k+1} = φ_k + α² γ_k.
pub fn taylor_gamma(alpha: f64, delta: f64, gamma0: f64, n: usize) -> Vec<f64> {
    let d2 = delta * delta;
    let mut g = vec![0.0; n];
    g[0] = gamma0;
    let mut phik = 3.0 / (2.0 * PI * d2); // φ_0
    for k in 0..n - 1 {
        let kf = k as f64;
        g[k + 1] = (phik + alpha * alpha * g[k]) / (4.0 * (kf + 1.0) * (kf + 1.0));
        // binom(-5/2, k+1)/binom(-5/2, k) = (-5/2 - k)/(k+1)
        phik *= (-2.5 - kf) / ((kf + 1.0) * d2);
    }
    g
}

/// Natural (H1, H2) from the Taylor coefficients of G_B: with W = B'/r = Σ w_k s^k,
/// w_k = γ_k/(2(k+1)), H1 = −(W + 2sW') and H2 = 2W'.
pub fn taylor_eval(gamma: &[f64], s: f64) -> (f64, f64) {
    let n = gamma.len();
    let w = |k: usize| gamma[k] / (2.0 * (k as f64 + 1.0));
    let mut h1 = 0.0;
    let mut h2 = 0.0;
    for k in (0..n - 1).rev() {
        let kf = k as f64;
        h1 = h1 * s - (2.0 * kf + 1.0) * w(k);
        h2 = h2 * s + 2.0 * (kf + 1.0) * w(k + 1);
    }
    (h1, h2)
}

/// Natural (H1, H2) at r > 0 from the scaled radial integrals (docs/kernel.md §2):
/// B' = r P(z) m + α K1(z) Ã − r (I1(z)/z) C, G_B = −K0(z)(m + α² Ã) − I0(z) C,
/// B'' = G_B − B'/r, H1 = −B'', H2 = (r G_B − 2 B')/r³.
pub fn combine(alpha: f64, delta: f64, r: f64, as_: f64, cs: f64) -> (f64, f64) {
    combine_with(&Bessel::at(alpha * r), alpha, delta, r, as_, cs)
}

/// `combine` with the Bessel values at z = αr given.
pub fn combine_with(b: &Bessel, alpha: f64, delta: f64, r: f64, as_: f64, cs: f64) -> (f64, f64) {
    let m = Blob { delta }.mass(r);
    let bp = r * b.p * m + b.zk1s / r * as_ - r * b.i1zs * cs;
    let gb = -b.k0 * m - alpha * alpha * b.k0s * as_ - b.i0s * cs;
    let bpp = gb - bp / r;
    (-bpp, (r * gb - 2.0 * bp) / (r * r * r))
}
