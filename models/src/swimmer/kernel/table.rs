//! Piecewise-polynomial tables of H1 and H2 in s = r² for one (α, δ) (docs/kernel.md §3).
//!
//! Intervals: octaves [2^e, 2^{e+1}) of s, each cut into `M` equal pieces; the interval of
//! s is read off the bits of the (clamped) double: `k = (bits(s) >> SHIFT) − base`. Below
//! `s0` (a power of two ≤ δ²/64) one polynomial covers [0, s0) (entry 0). On each interval
//! H1 and H2 are interpolated at `NC` Chebyshev nodes and stored as monomial coefficients
//! in t = s − c, c the interval centre (also read off the bits: no load, no rounding).

use super::bessel::Bessel;
use super::exact::{self, Blob};
use std::f64::consts::PI;

/// Polynomial degree + 1.
pub const NC: usize = 6;
/// log2 of the number of intervals per octave of s.
pub const LOG2M: u32 = 4;
pub const M: usize = 1 << LOG2M;
/// Shift taking the bits of s to (exponent, top LOG2M mantissa bits).
pub const SHIFT: u32 = 52 - LOG2M;
/// Bit pattern setting the mantissa bit just below the interval bits: the centre.
pub const HALF: u64 = 1 << (SHIFT - 1);
/// Coefficients stored per interval: H1 then H2.
pub const STRIDE: usize = 2 * NC;
/// Table covers s < 2^E_MAX (r < 2048).
pub const E_MAX: i32 = 22;

/// Gauss–Legendre points on [0, 1] used per panel (product integration with an
/// exponential weight, see `panel_weights`).
const NQ: usize = 5;
const GLX: [f64; NQ] = [
    0.046_910_077_030_668_004,
    0.230_765_344_947_158_45,
    0.5,
    0.769_234_655_052_841_6,
    0.953_089_922_969_332,
];

#[derive(Debug, Clone)]
pub struct Table {
    /// `STRIDE` coefficients per interval, ascending powers of t.
    pub coef: Vec<f64>,
    /// bits(s_lo) >> SHIFT.
    pub base: u64,
    /// Lower clamp: s0/2 (maps every s < s0 to entry 0).
    pub s_lo: f64,
    /// Upper clamp: largest double below 2^E_MAX.
    pub s_hi: f64,
    /// Constant removed from the tabulated H1 (added back as c · Σ f).
    pub h1_const: f64,
}

/// Chebyshev nodes (first kind) on [-1, 1], ascending.
fn cheb_nodes() -> [f64; NC] {
    let mut x = [0.0; NC];
    for (i, xi) in x.iter_mut().enumerate() {
        *xi = -((2 * i + 1) as f64 * PI / (2 * NC) as f64).cos();
    }
    x
}

/// Monomial coefficients (in u ∈ [-1, 1]) of the polynomial interpolating `vals` at the
/// Chebyshev nodes; then re-expanded in t = s − c where s = mid + half·u.
fn fit(vals: &[f64; NC], mid: f64, half: f64, c: f64, out: &mut [f64]) {
    // Chebyshev coefficients a_j = (2/N) Σ_i v_i T_j(x_i) (a_0 halved)
    let mut a = [0.0; NC];
    for (j, aj) in a.iter_mut().enumerate() {
        let mut acc = 0.0;
        for i in 0..NC {
            let theta = (2 * (NC - 1 - i) + 1) as f64 * PI / (2 * NC) as f64; // x_i = cos(theta)
            acc += vals[i] * (j as f64 * theta).cos();
        }
        *aj = acc * 2.0 / NC as f64;
    }
    a[0] *= 0.5;
    // Chebyshev -> monomials in u
    let mut p = [0.0; NC]; // result
    let mut tkm1 = [0.0; NC]; // T_{k-1}
    let mut tk = [0.0; NC]; // T_k
    tkm1[0] = 1.0;
    p[0] += a[0];
    if NC > 1 {
        tk[1] = 1.0;
        p[1] += a[1];
    }
    for coef in a.iter().skip(2) {
        let mut tn = [0.0; NC];
        for i in 0..NC {
            let mut v = -tkm1[i];
            if i > 0 {
                v += 2.0 * tk[i - 1];
            }
            tn[i] = v;
        }
        for i in 0..NC {
            p[i] += coef * tn[i];
        }
        tkm1 = tk;
        tk = tn;
    }
    // u = (t + c − mid)/half = t/half + e, e = (c − mid)/half: expand Σ p_k u^k in t
    let e = (c - mid) / half;
    // Taylor shift: q(w) = p(w + e), then scale t^k by half^{-k}
    let mut q = p;
    for i in 0..NC {
        for k in (i..NC - 1).rev() {
            q[k] += e * q[k + 1];
        }
    }
    let mut sc = 1.0;
    for k in 0..NC {
        out[k] = q[k] * sc;
        sc /= half;
    }
}

/// Weights w_i (i over GLX) with ∫_0^1 e^{x(1−θ)} g(θ) dθ ≈ Σ w_i g(θ_i), x ≤ 0: product
/// integration of the interpolant of g with the exponential weight.
fn panel_weights(x: f64) -> [f64; NQ] {
    // moments μ_k = ∫_0^1 e^{x(1−θ)} θ^k dθ = k! φ_{k+1}(x)
    let mut mu = [0.0; NQ];
    if x > -1.0 {
        // series: μ_k = Σ_n x^n ∫ (1−θ)^n θ^k / n! = Σ_n x^n k! /(n+k+1)!
        for (k, m) in mu.iter_mut().enumerate() {
            let mut term = 1.0 / (k as f64 + 1.0); // n = 0: k!/(k+1)! = 1/(k+1)
            let mut acc = term;
            for n in 1..40 {
                term *= x / (n + k + 1) as f64;
                acc += term;
                if term.abs() < 1e-18 * acc.abs() {
                    break;
                }
            }
            *m = acc;
        }
    } else {
        // recurrence: μ_0 = (e^x − 1)/x, μ_k = (k μ_{k−1} − 1)/x
        mu[0] = x.exp_m1() / x;
        for k in 1..NQ {
            mu[k] = (k as f64 * mu[k - 1] - 1.0) / x;
        }
    }
    // weights = V^{-T} μ with V_{ik} = θ_i^k: Lagrange basis integrals
    lagrange_weights(&mu)
}

/// Given moments μ_k = ∫ w θ^k, weights of the interpolatory rule at GLX.
fn lagrange_weights(mu: &[f64; NQ]) -> [f64; NQ] {
    let mut w = [0.0; NQ];
    for i in 0..NQ {
        // coefficients of l_i(θ) = Π_{j≠i} (θ − θ_j)/(θ_i − θ_j)
        let mut c = [0.0; NQ];
        c[0] = 1.0;
        let mut deg = 0;
        let mut den = 1.0;
        for j in 0..NQ {
            if j == i {
                continue;
            }
            // multiply by (θ − θ_j)
            for k in (0..=deg).rev() {
                c[k + 1] += c[k];
                c[k] *= -GLX[j];
            }
            deg += 1;
            den *= GLX[i] - GLX[j];
        }
        let mut acc = 0.0;
        for k in 0..NQ {
            acc += c[k] * mu[k];
        }
        w[i] = acc / den;
    }
    w
}

/// Integrands: qs-part ρ³ Q(αρ) e^{−αρ} φ(ρ) and k0s-part K0(αρ) e^{αρ} φ(ρ) ρ.
#[inline]
fn integrands(alpha: f64, blob: &Blob, rho: f64) -> (f64, f64) {
    let b = Bessel::at((alpha * rho).max(1e-300));
    let ph = blob.phi(rho);
    (rho * rho * rho * b.qs * ph, b.k0s * ph * rho)
}

impl Table {
    /// Table for α = 0 (closed-form Stokeslet values) or α > 0.
    pub fn new(alpha: f64, delta: f64) -> Table {
        let d2 = delta * delta;
        // s0: power of two <= δ²/64
        let e0 = (d2 / 64.0).log2().floor() as i32;
        let s0 = 2f64.powi(e0);
        let s_lo = 0.5 * s0;
        let base = s_lo.to_bits() >> SHIFT;
        let n_oct = (E_MAX - e0 + 1) as usize; // including the octave below s0
        let n_int = n_oct * M;
        let mut coef = vec![0.0; n_int * STRIDE];
        let s_hi = f64::from_bits(2f64.powi(E_MAX).to_bits() - 1);
        let h1_const = if alpha >= 1.0 { exact::h1_shift(alpha) } else { 0.0 };

        // intervals in use: entry 0 ([0, s0)) and entries M.. (s >= s0)
        let used: Vec<usize> = std::iter::once(0).chain(M..n_int).collect();
        let u = cheb_nodes();
        // node positions (ascending in s)
        let mut nodes = Vec::with_capacity(used.len() * NC);
        let mut geom = Vec::with_capacity(used.len());
        for &k in &used {
            let (a, b, c) = if k == 0 {
                (0.0, s0, f64::from_bits(((s_lo.to_bits() >> SHIFT) << SHIFT) | HALF))
            } else {
                let bits_lo = (base + k as u64) << SHIFT;
                let a = f64::from_bits(bits_lo);
                let b = f64::from_bits(bits_lo + (1u64 << SHIFT));
                (a, b, f64::from_bits(bits_lo | HALF))
            };
            let mid = 0.5 * (a + b);
            let half = 0.5 * (b - a);
            geom.push((k, mid, half, c));
            for &ui in &u {
                nodes.push(mid + half * ui);
            }
        }
        let vals = if alpha == 0.0 {
            nodes.iter().map(|&s| exact::stokes(delta, s.sqrt())).collect::<Vec<_>>()
        } else {
            brinkman_values(alpha, delta, &nodes)
        };
        for (n, &(k, mid, half, c)) in geom.iter().enumerate() {
            let mut v1 = [0.0; NC];
            let mut v2 = [0.0; NC];
            for i in 0..NC {
                v1[i] = vals[n * NC + i].0 - h1_const;
                v2[i] = vals[n * NC + i].1;
            }
            let off = k * STRIDE;
            fit(&v1, mid, half, c, &mut coef[off..off + NC]);
            fit(&v2, mid, half, c, &mut coef[off + NC..off + STRIDE]);
        }
        Table { coef, base, s_lo, s_hi, h1_const }
    }

    /// Largest s (exclusive) the table covers.
    pub fn s_max(&self) -> f64 {
        2f64.powi(E_MAX)
    }

    /// Tabulated (H1 − h1_const, H2) at s < s_max (scalar reference path of the hot loop).
    #[inline(always)]
    pub fn eval(&self, s: f64) -> (f64, f64) {
        let sc = s.max(self.s_lo).min(self.s_hi);
        let hi = sc.to_bits() >> SHIFT;
        let k = (hi - self.base) as usize;
        let c = f64::from_bits((hi << SHIFT) | HALF);
        let t = s - c;
        let cf = &self.coef[k * STRIDE..k * STRIDE + STRIDE];
        let mut h1 = cf[NC - 1];
        let mut h2 = cf[STRIDE - 1];
        for i in (0..NC - 1).rev() {
            h1 = h1.mul_add(t, cf[i]);
            h2 = h2.mul_add(t, cf[NC + i]);
        }
        (h1, h2)
    }
}

/// Exact (H1 with the continuity constant, H2) at the ascending nodes s_n (α > 0), with the
/// radial integrals accumulated panel by panel between consecutive nodes.
fn brinkman_values(alpha: f64, delta: f64, s: &[f64]) -> Vec<(f64, f64)> {
    let blob = Blob { delta };
    let n = s.len();
    let r: Vec<f64> = s.iter().map(|v| v.sqrt()).collect();
    // panel integrals between r_{k-1} and r_k (r_{-1} = 0), both integrands at once
    // as_(r_k) = e^{-α h} as_(r_{k-1}) + h ∫_0^1 e^{-αh(1−θ)} ga(r_{k-1} + hθ) dθ
    // cs(r_{k-1}) = e^{-α h} cs(r_k) + h ∫_0^1 e^{-αh(1-θ)} gc(r_k − hθ) dθ
    let mut pa = vec![0.0; n]; // panel contribution to as_ at r_k (from r_{k-1})
    let mut pc = vec![0.0; n]; // panel contribution to cs at r_{k-1} (from r_k)
    let mut decay = vec![0.0; n];
    let mut prev = 0.0;
    for k in 0..n {
        let (a, b) = (prev, r[k]);
        let h = b - a;
        let x = -alpha * h;
        let w = panel_weights(x);
        let mut ga = [0.0; NQ];
        let mut gc = [0.0; NQ];
        for i in 0..NQ {
            (ga[i], gc[i]) = integrands(alpha, &blob, a + h * GLX[i]);
        }
        let mut sa = 0.0;
        let mut sc = 0.0;
        for i in 0..NQ {
            sa += w[i] * ga[i];
            sc += w[NQ - 1 - i] * gc[i]; // gc at b − hθ_j with θ_j = 1 − θ_i
        }
        pa[k] = h * sa;
        pc[k] = h * sc;
        if k == 0 {
            // K0 has a log singularity at 0: integrate [0, r_0] adaptively (cs(0) is unscaled)
            let f = |rho: f64| integrands(alpha, &blob, rho).1 * (-alpha * rho).exp();
            let est = pc[0] * x.exp();
            pc[0] = exact::integrate(&f, 0.0, b, 1e-18 * est.abs());
            // stored as the contribution to cs(r_{-1} = 0) = e^{-αh} cs(r_0) + pc[0]
        }
        decay[k] = x.exp();
        prev = b;
    }
    // outer tail: cs at r_{n-1} by the adaptive routine
    let (_, mut cs) = exact::radial_integrals(alpha, delta, r[n - 1]);
    let mut cs_at = vec![0.0; n];
    for k in (0..n).rev() {
        cs_at[k] = cs;
        cs = decay[k] * cs + pc[k];
    }
    let c0 = cs; // C(0)
    let gamma = exact::taylor_gamma(alpha, delta, -c0, 40);
    let shift = exact::h1_shift(alpha);
    let mut as_ = 0.0;
    let mut out = Vec::with_capacity(n);
    for k in 0..n {
        as_ = decay[k] * as_ + pa[k];
        let (h1, h2) = if s[k] < exact::TAYLOR_S * delta * delta {
            exact::taylor_eval(&gamma, s[k])
        } else {
            exact::combine(alpha, delta, r[k], as_, cs_at[k])
        };
        out.push((h1 + shift, h2));
    }
    out
}
