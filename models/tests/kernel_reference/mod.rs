//! Test-only reference for the regularized Brinkmanlet, by a route independent of the
//! production code: quadrature of the Hankel (Fourier) form of the kernel,
//!
//!   H1 = (1/4π) ∫_0^∞ F(k) (J0(kr) − J2(kr)) k dk,   r² H2 = (1/2π) ∫_0^∞ F(k) J2(kr) k dk,
//!   F(k) = φ̂(k)/(k² + α²),  φ̂(k) = (1 + kδ) e^{−kδ},
//!
//! (the natural H1, vanishing at infinity for α > 0), integrated between the asymptotic
//! zeros of the Bessel factor by adaptive Gauss–Kronrod, the alternating tail summed by
//! repeated averaging (Euler transform). H1 is returned with the same α → 0 constant
//! removed as in production: + (ln(α/2) + γ + 1/2)/(4π).

#![allow(dead_code)]

use std::f64::consts::PI;

const EULER_GAMMA: f64 = 0.577_215_664_901_532_9;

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

/// GK 7/15 of a pair of integrands: (Kronrod values, |Kronrod − Gauss| per component,
/// Kronrod integrals of |f| per component).
fn gk<F: Fn(f64) -> (f64, f64)>(f: &F, a: f64, b: f64) -> ((f64, f64), (f64, f64), (f64, f64)) {
    let c = 0.5 * (a + b);
    let h = 0.5 * (b - a);
    let fc = f(c);
    let (mut k1, mut k2) = (fc.0 * WGK[7], fc.1 * WGK[7]);
    let (mut g1, mut g2) = (fc.0 * WG[3], fc.1 * WG[3]);
    let (mut a1, mut a2) = (fc.0.abs() * WGK[7], fc.1.abs() * WGK[7]);
    for j in 0..7 {
        let x = h * XGK[j];
        let (l, r) = (f(c - x), f(c + x));
        k1 += WGK[j] * (l.0 + r.0);
        k2 += WGK[j] * (l.1 + r.1);
        a1 += WGK[j] * (l.0.abs() + r.0.abs());
        a2 += WGK[j] * (l.1.abs() + r.1.abs());
        if j % 2 == 1 {
            g1 += WG[j / 2] * (l.0 + r.0);
            g2 += WG[j / 2] * (l.1 + r.1);
        }
    }
    let h = h.abs();
    ((k1 * h, k2 * h), ((k1 - g1).abs() * h, (k2 - g2).abs() * h), (a1 * h, a2 * h))
}

/// Adaptive GK of a pair of integrands, component c to absolute tolerance `tol.c`; a piece
/// is also accepted once |K − G| is at the noise level of the integrand (1e-13 of ∫|f|
/// there: `puruspe`'s J0, J1 are accurate to ~1e-14..1e-13 at large arguments), so that an
/// unreachable tolerance cannot make the bisection run away. (|K − G| estimates the
/// 7-point Gauss error; the 15-point Kronrod value kept is far more accurate.)
fn adapt<F: Fn(f64) -> (f64, f64)>(f: &F, a: f64, b: f64, tol: (f64, f64), depth: u32) -> (f64, f64) {
    let (v, e, abs) = gk(f, a, b);
    let ok = |e: f64, t: f64, ab: f64| e <= t || e <= 1e-13 * ab;
    if (ok(e.0, tol.0, abs.0) && ok(e.1, tol.1, abs.1)) || depth >= 20 {
        return v;
    }
    let c = 0.5 * (a + b);
    let half = (0.5 * tol.0, 0.5 * tol.1);
    let l = adapt(f, a, c, half, depth + 1);
    let r = adapt(f, c, b, half, depth + 1);
    (l.0 + r.0, l.1 + r.1)
}

/// J2(x)/x² without cancellation at small x.
fn j2_over_x2(x: f64) -> f64 {
    if x < 8.0 {
        // J2(x)/x² = (1/4) Σ_k (−x²/4)^k / (k! (k+2)!)
        let t = -0.25 * x * x;
        let mut term: f64 = 0.5; // k = 0: 1/(0! 2!)
        let mut sum: f64 = term;
        let mut k = 0.0;
        while term.abs() > 1e-18 * sum.abs().max(1e-300) {
            k += 1.0;
            term *= t / (k * (k + 2.0));
            sum += term;
        }
        0.25 * sum
    } else {
        let j0 = puruspe::Jn(0, x);
        let j1 = puruspe::Jn(1, x);
        (2.0 * j1 / x - j0) / (x * x)
    }
}

/// Reference (H1, H2) for α > 0 at r ≥ 0.
pub fn coefficients(alpha: f64, delta: f64, r: f64) -> (f64, f64) {
    assert!(alpha > 0.0);
    let f = |k: f64| (1.0 + k * delta) * (-k * delta).exp() / (k * k + alpha * alpha);
    let shift = ((0.5 * alpha).ln() + EULER_GAMMA + 0.5) / (4.0 * PI);
    // integrands: (F (J0 − J2) k, F (J2/(kr)²) k³)  [the second times k² r²/r² = J2 k/r²]
    let g = |k: f64| {
        let x = k * r;
        let j0 = if x == 0.0 { 1.0 } else { puruspe::Jn(0, x) };
        let j2x = j2_over_x2(x);
        let j2 = j2x * x * x;
        let fk = f(k) * k;
        (fk * (j0 - j2), fk * j2x * k * k)
    };
    // scale of the integrals (for tolerances): ∫ F k dk
    let kmax = 60.0 / delta; // e^{-60} tail
    // breakpoints: α-scale and δ-scale, then (for r > 0) half periods of the oscillation
    let mut edges = vec![0.0];
    let mut p = alpha * 1e-6;
    while p < kmax.min(if r > 0.0 { 4.0 / r } else { kmax }) {
        edges.push(p);
        p *= 2.0;
    }
    let mut total = (0.0, 0.0);
    let tol = 1e-16;
    // non-oscillatory start
    let k_osc = if r > 0.0 { (4.0 / r).min(kmax) } else { kmax };
    edges.push(k_osc);
    edges.sort_by(|a, b| a.partial_cmp(b).unwrap());
    edges.dedup();
    // per-component scales: ∫|g| over the non-oscillatory part
    let scale = {
        let mut s = (0.0f64, 0.0f64);
        for w in edges.windows(2) {
            let ab = gk(&g, w[0], w[1]).2;
            s.0 += ab.0;
            s.1 += ab.1;
        }
        (s.0.max(1e-300), s.1.max(1e-300))
    };
    for w in edges.windows(2) {
        let v = adapt(&g, w[0], w[1], (tol * scale.0, tol * scale.1), 0);
        total.0 += v.0;
        total.1 += v.1;
    }
    if r > 0.0 && k_osc < kmax {
        // oscillatory part: pieces between successive half periods, kr = (m + 1/4) π
        let mut pieces: Vec<(f64, f64)> = Vec::new();
        let mut m = ((k_osc * r / PI) - 0.25).ceil();
        let mut a = k_osc;
        loop {
            let b = ((m + 0.25) * PI / r).min(kmax);
            if b > a {
                pieces.push(adapt(&g, a, b, (tol * scale.0 * 1e-2, tol * scale.1 * 1e-2), 0));
            }
            a = b;
            m += 1.0;
            if a >= kmax || pieces.len() >= 400 {
                break;
            }
        }
        let sum_direct = |ps: &[(f64, f64)]| ps.iter().fold((0.0, 0.0), |s, p| (s.0 + p.0, s.1 + p.1));
        if a >= kmax {
            let s = sum_direct(&pieces);
            total.0 += s.0;
            total.1 += s.1;
        } else {
            // Euler transform by repeated averaging of the last partial sums
            let head = pieces.len() - 64;
            let s0 = sum_direct(&pieces[..head]);
            let mut ps1 = Vec::new();
            let mut ps2 = Vec::new();
            let (mut c1, mut c2) = s0;
            for p in &pieces[head..] {
                c1 += p.0;
                c2 += p.1;
                ps1.push(c1);
                ps2.push(c2);
            }
            for _ in 0..40 {
                ps1 = ps1.windows(2).map(|w| 0.5 * (w[0] + w[1])).collect();
                ps2 = ps2.windows(2).map(|w| 0.5 * (w[0] + w[1])).collect();
            }
            total.0 += *ps1.last().unwrap();
            total.1 += *ps2.last().unwrap();
        }
    }
    (total.0 / (4.0 * PI) + shift, total.1 / (2.0 * PI))
}

/// The constant added to the natural H1 (zero at α = 0): (ln(α/2) + γ + 1/2)/(4π).
pub fn h1_shift(alpha: f64) -> f64 {
    if alpha == 0.0 { 0.0 } else { ((0.5 * alpha).ln() + EULER_GAMMA + 0.5) / (4.0 * PI) }
}

/// Reference velocities (targets = sources, self terms included) from per-pair
/// reference coefficients; α = 0 uses the closed-form Stokeslet.
pub fn velocities(alpha: f64, delta: f64, x: &[f64], y: &[f64], fx: &[f64], fy: &[f64]) -> (Vec<f64>, Vec<f64>) {
    let n = x.len();
    let mut u = vec![0.0; n];
    let mut v = vec![0.0; n];
    for i in 0..n {
        for j in i..n {
            let (dx, dy) = (x[i] - x[j], y[i] - y[j]);
            let r = (dx * dx + dy * dy).sqrt();
            let (h1, h2) = if alpha == 0.0 { stokes(delta, r) } else { coefficients(alpha, delta, r) };
            let fdj = fx[j] * dx + fy[j] * dy;
            u[i] += h1 * fx[j] + h2 * fdj * dx;
            v[i] += h1 * fy[j] + h2 * fdj * dy;
            if j != i {
                let fdi = fx[i] * dx + fy[i] * dy;
                u[j] += h1 * fx[i] + h2 * fdi * dx;
                v[j] += h1 * fy[i] + h2 * fdi * dy;
            }
        }
    }
    (u, v)
}

/// Closed-form regularized Stokeslet (Cortez 2001), written out again here.
pub fn stokes(delta: f64, r: f64) -> (f64, f64) {
    let rr = (r * r + delta * delta).sqrt();
    let h1 = -((rr + delta).ln() - delta * (rr + 2.0 * delta) / ((rr + delta) * rr)) / (4.0 * PI);
    let h2 = (rr + 2.0 * delta) / ((rr + delta) * (rr + delta) * rr) / (4.0 * PI);
    (h1, h2)
}

/// Singular (δ = 0) Brinkmanlet with the same constant convention.
pub fn singular(alpha: f64, r: f64) -> (f64, f64) {
    let z = alpha * r;
    let k0 = puruspe::Kn(0, z);
    let k1 = puruspe::Kn(1, z);
    let shift = ((0.5 * alpha).ln() + EULER_GAMMA + 0.5) / (4.0 * PI);
    let h1 = (k0 + k1 / z - 1.0 / (z * z)) / (2.0 * PI) + shift;
    let h2 = (2.0 / (z * z) - k0 - 2.0 * k1 / z) / (2.0 * PI * r * r);
    (h1, h2)
}

/// Deterministic uniform numbers in [−0.5, 0.5).
pub struct Rng(pub u64);
impl Rng {
    pub fn next(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    }
}

/// Random force-free forces (random minus their mean).
pub fn force_free(rng: &mut Rng, n: usize) -> (Vec<f64>, Vec<f64>) {
    let mut fx: Vec<f64> = (0..n).map(|_| rng.next()).collect();
    let mut fy: Vec<f64> = (0..n).map(|_| rng.next()).collect();
    let mx = fx.iter().sum::<f64>() / n as f64;
    let my = fy.iter().sum::<f64>() / n as f64;
    fx.iter_mut().for_each(|f| *f -= mx);
    fy.iter_mut().for_each(|f| *f -= my);
    (fx, fy)
}

/// max |a − b| / max |b| over both components.
pub fn rel_err(u: &[f64], v: &[f64], ur: &[f64], vr: &[f64]) -> f64 {
    let scale = ur.iter().chain(vr).fold(0.0f64, |m, a| m.max(a.abs()));
    let err = u.iter().zip(ur).chain(v.iter().zip(vr)).fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
    err / scale
}
