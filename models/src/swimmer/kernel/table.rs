//! Piecewise-polynomial tables of H1 and H2 in s = r² for one (α, δ) (docs/kernel.md §3).
//!
//! Intervals: octaves [2^e, 2^{e+1}) of s, each cut into `M` equal pieces; the interval of
//! s is read off the bits of the (clamped) double: `k = (bits(s) >> SHIFT) − base`. Below
//! `s0` (a power of two ≤ δ²/64) one polynomial covers [0, s0) (entry 0). One polynomial
//! per interval represents A(s) = H1 − h1_const + s H2 (so H2 = −2A', H1 = A + 2sA'); it is
//! fitted to H2 (through A' = −H2/2) and to A at `NC` Chebyshev nodes (see `fit`) and
//! stored as monomial coefficients in t = s − c, c the interval centre (also read off the
//! bits: no load, no rounding).

use super::bessel::{self, Bessel};
use super::exact::{self, Blob};
use std::f64::consts::PI;

/// Polynomial degree + 1.
pub const NC: usize = 8;
/// log2 of the number of intervals per octave of s.
pub const LOG2M: u32 = 4;
pub const M: usize = 1 << LOG2M;
/// Shift taking the bits of s to (exponent, top LOG2M mantissa bits).
pub const SHIFT: u32 = 52 - LOG2M;
/// Bit pattern setting the mantissa bit just below the interval bits: the centre.
pub const HALF: u64 = 1 << (SHIFT - 1);
/// Doubles stored per interval (one 64-byte cache line; NC of them used).
pub const STRIDE: usize = 8;
/// Table covers s < 2^E_MAX (r < 1448).
pub const E_MAX: i32 = 21;

/// Gauss–Lobatto points on [0, 1] used per panel (product integration with an
/// exponential weight, see `panel_weights`); the end points are table nodes.
const NQ: usize = 4;
const LOB: [f64; NQ] = [0.0, 0.276_393_202_250_021, 0.723_606_797_749_979, 1.0];

/// One interval's coefficients (ascending powers of t), one cache line.
#[derive(Debug, Clone, Copy)]
#[repr(C, align(64))]
pub struct Line(pub [f64; STRIDE]);

#[derive(Debug, Clone)]
pub struct Table {
    /// Coefficients of A(s) = H1 − h1_const + s H2 per interval.
    pub coef: Vec<Line>,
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

/// What `fit` needs of the Chebyshev nodes: the nodes u_i and T_j(u_i) (computed once per
/// table, not per interval).
struct ChebBasis {
    u: [f64; NC],
    t: [[f64; NC]; NC],
}

impl ChebBasis {
    fn new() -> ChebBasis {
        let mut t = [[0.0; NC]; NC];
        for (j, row) in t.iter_mut().enumerate() {
            for (i, tji) in row.iter_mut().enumerate() {
                let theta = (2 * (NC - 1 - i) + 1) as f64 * PI / (2 * NC) as f64; // u_i = cos(theta)
                *tji = (j as f64 * theta).cos();
            }
        }
        ChebBasis { u: cheb_nodes(), t }
    }

    /// Chebyshev coefficients a_j = (2/N) Σ_i v_i T_j(u_i) (a_0 halved) of the polynomial
    /// interpolating `vals` at the nodes.
    fn coefs(&self, vals: &[f64; NC]) -> [f64; NC] {
        let mut a = [0.0; NC];
        for (j, aj) in a.iter_mut().enumerate() {
            let mut acc = 0.0;
            for (i, v) in vals.iter().enumerate() {
                acc += v * self.t[j][i];
            }
            *aj = acc * 2.0 / NC as f64;
        }
        a[0] *= 0.5;
        a
    }
}

/// Chebyshev series -> monomial coefficients (same variable u).
fn cheb_to_mono(a: &[f64; NC]) -> [f64; NC] {
    let mut p = [0.0; NC];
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
    p
}

/// Monomial coefficients in t = s − c of the degree NC−1 polynomial p(u), s = mid + half·u,
/// fitted from the values `vals` of A and the values `dvals` of dA/du at the Chebyshev
/// nodes u_i: p' is the discrete least-squares fit of degree NC−2 to `dvals` (the
/// Chebyshev interpolant with its last coefficient dropped) and p(0) makes the mean of
/// vals_i − p(u_i) vanish. Fitting the derivative data instead of interpolating the
/// values keeps A' = −H2/2 (hence H2) to ~1e-13 relative: differences of rounded values
/// of A would lose the digits of the large constant part of A (which dominates its
/// variation over an interval by up to ~1e4) in the derivative.
fn fit(cb: &ChebBasis, vals: &[f64; NC], dvals: &[f64; NC], mid: f64, half: f64, c: f64, out: &mut [f64]) {
    let mut b = cb.coefs(dvals);
    b[NC - 1] = 0.0;
    let q = cheb_to_mono(&b);
    let mut p = [0.0; NC];
    for k in 0..NC - 1 {
        p[k + 1] = q[k] / (k + 1) as f64;
    }
    let u = &cb.u;
    let mut c0 = 0.0;
    for i in 0..NC {
        let mut pu = 0.0;
        for k in (1..NC).rev() {
            pu = (pu + p[k]) * u[i];
        }
        c0 += vals[i] - pu;
    }
    p[0] = c0 / NC as f64;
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

/// Weights w_i (i over LOB) with ∫_0^1 e^{x(1−θ)} g(θ) dθ ≈ Σ w_i g(θ_i), x ≤ 0: product
/// integration of the cubic interpolant of g with the exponential weight.
fn panel_weights(x: f64, lag: &[[f64; NQ]; NQ]) -> [f64; NQ] {
    // moments μ_k = ∫_0^1 e^{x(1−θ)} θ^k dθ = k! φ_{k+1}(x)
    let mut mu = [0.0; NQ];
    if x > -2.0 {
        // series: μ_k = Σ_n x^n k!/(n+k+1)!
        for (k, m) in mu.iter_mut().enumerate() {
            let mut term = 1.0 / (k as f64 + 1.0);
            let mut acc = term;
            let mut n = 1;
            while term.abs() > 1e-17 * acc.abs() && n < 60 {
                term *= x / (n + k + 1) as f64;
                acc += term;
                n += 1;
            }
            *m = acc;
        }
    } else {
        // recurrence (stable for |x| >= 2): μ_0 = (e^x − 1)/x, μ_k = (k μ_{k−1} − 1)/x
        mu[0] = x.exp_m1() / x;
        for k in 1..NQ {
            mu[k] = (k as f64 * mu[k - 1] - 1.0) / x;
        }
    }
    let mut w = [0.0; NQ];
    for i in 0..NQ {
        for k in 0..NQ {
            w[i] += lag[i][k] * mu[k];
        }
    }
    w
}

/// Monomial coefficients of the Lagrange basis polynomials at LOB: l_i(θ) = Σ_k L[i][k] θ^k.
fn lagrange_matrix() -> [[f64; NQ]; NQ] {
    let mut out = [[0.0; NQ]; NQ];
    for (i, row) in out.iter_mut().enumerate() {
        let mut c = [0.0; NQ];
        c[0] = 1.0;
        let mut deg = 0;
        let mut den = 1.0;
        for j in 0..NQ {
            if j == i {
                continue;
            }
            for k in (0..=deg).rev() {
                c[k + 1] += c[k];
                c[k] *= -LOB[j];
            }
            deg += 1;
            den *= LOB[i] - LOB[j];
        }
        for k in 0..NQ {
            row[k] = c[k] / den;
        }
    }
    out
}

/// Integrands: ρ³ Q(αρ) e^{−αρ} φ(ρ) and K0(αρ) e^{αρ} φ(ρ) ρ.
#[inline]
fn integrands(alpha: f64, blob: &Blob, rho: f64) -> (f64, f64) {
    let (qs, k0s) = bessel::qs_k0s((alpha * rho).max(1e-300));
    let ph = blob.phi(rho);
    (rho * rho * rho * qs * ph, k0s * ph * rho)
}

/// The same from a full Bessel evaluation at a node.
#[inline]
fn integrands_from(b: &Bessel, blob: &Blob, rho: f64) -> (f64, f64) {
    let ph = blob.phi(rho);
    (rho * rho * rho * b.qs * ph, b.k0s * ph * rho)
}

impl Table {
    /// Table for α < `ALPHA_STOKES` (closed-form Stokeslet values) or α > 0.
    pub fn new(alpha: f64, delta: f64) -> Table {
        let d2 = delta * delta;
        // s0: power of two <= δ²/64
        let e0 = (d2 / 64.0).log2().floor() as i32;
        let s0 = 2f64.powi(e0);
        let s_lo = 0.5 * s0;
        let base = s_lo.to_bits() >> SHIFT;
        let n_oct = (E_MAX - e0 + 1) as usize; // including the octave below s0
        let n_int = n_oct * M;
        let mut flat = vec![0.0; n_int * STRIDE];
        let s_hi = f64::from_bits(2f64.powi(E_MAX).to_bits() - 1);
        let h1_const = if alpha >= 1.0 { exact::h1_shift(alpha) } else { 0.0 };

        // intervals: [0, s0) (fitted once, re-expanded about the centres of entries
        // 0..M, every s < s0 lands there) and entries M.. (s >= s0)
        let mut geom = Vec::with_capacity(n_int - M + 1);
        geom.push((0.0, s0));
        for k in M..n_int {
            let bits_lo = (base + k as u64) << SHIFT;
            geom.push((f64::from_bits(bits_lo), f64::from_bits(bits_lo + (1u64 << SHIFT))));
        }
        let u = cheb_nodes();
        let mut nodes = Vec::with_capacity(geom.len() * NC);
        for &(a, b) in &geom {
            for &ui in &u {
                nodes.push(0.5 * (a + b) + 0.5 * (b - a) * ui);
            }
        }
        let vals = if alpha < exact::ALPHA_STOKES {
            nodes.iter().map(|&s| exact::stokes(delta, s.sqrt())).collect::<Vec<_>>()
        } else {
            brinkman_values(alpha, delta, &nodes)
        };
        let cb = ChebBasis::new();
        for (n, &(a, b)) in geom.iter().enumerate() {
            // A(s) = H1 − c + s H2 (= −B'/r − c): H2 = −2 A', H1 − c = A + 2 s A'
            let (mid, half) = (0.5 * (a + b), 0.5 * (b - a));
            let mut v1 = [0.0; NC];
            let mut d1 = [0.0; NC];
            for i in 0..NC {
                let (h1, h2) = vals[n * NC + i];
                v1[i] = (h1 - h1_const) + nodes[n * NC + i] * h2;
                d1[i] = -0.5 * half * h2; // dA/du
            }
            let entries: Vec<usize> = if n == 0 { (0..M).collect() } else { vec![M + n - 1] };
            for k in entries {
                let c = f64::from_bits(((base + k as u64) << SHIFT) | HALF);
                let off = k * STRIDE;
                fit(&cb, &v1, &d1, mid, half, c, &mut flat[off..off + NC]);
            }
        }
        let coef = flat.chunks_exact(STRIDE).map(|c| Line(c.try_into().unwrap())).collect();
        Table { coef, base, s_lo, s_hi, h1_const }
    }

    /// (A, A') on interval k at t = s − centre (Horner with derivative).
    #[inline(always)]
    pub fn eval_a(&self, k: usize, t: f64) -> (f64, f64) {
        let cf = &self.coef[k].0;
        let mut a = cf[NC - 1];
        let mut d = 0.0f64;
        for i in (0..NC - 1).rev() {
            d = d.mul_add(t, a);
            a = a.mul_add(t, cf[i]);
        }
        (a, d)
    }

    /// Pointer to the coefficients (STRIDE doubles per interval, 64-byte aligned).
    pub fn ptr(&self) -> *const f64 {
        self.coef.as_ptr() as *const f64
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
        let (a, d) = self.eval_a(k, t);
        (a + (s + s) * d, -2.0 * d)
    }
}

/// Exact (H1 with the continuity constant, H2) at the ascending nodes s_n (α > 0), with the
/// radial integrals accumulated panel by panel between consecutive nodes (Lobatto points,
/// exponential weights integrated exactly); nodes with s < δ²/16 use the Taylor series.
fn brinkman_values(alpha: f64, delta: f64, s: &[f64]) -> Vec<(f64, f64)> {
    let blob = Blob { delta };
    let lag = lagrange_matrix();
    let n = s.len();
    let r: Vec<f64> = s.iter().map(|v| v.sqrt()).collect();
    // first node handled by the general formula
    let f0 = s.iter().position(|&v| v >= exact::TAYLOR_S * delta * delta).unwrap_or(n - 1);
    let bes: Vec<Bessel> = r[f0..].iter().map(|&rk| Bessel::at(alpha * rk)).collect();
    let m = n - f0;
    // panel k (1..m) spans [r_{f0+k-1}, r_{f0+k}]
    let mut pa = vec![0.0; m];
    let mut pc = vec![0.0; m];
    let mut decay = vec![0.0; m];
    let mut g_prev = integrands_from(&bes[0], &blob, r[f0]);
    for k in 1..m {
        let (a, b) = (r[f0 + k - 1], r[f0 + k]);
        let h = b - a;
        let x = -alpha * h;
        let w = panel_weights(x, &lag);
        let g1 = integrands(alpha, &blob, a + h * LOB[1]);
        let g2 = integrands(alpha, &blob, a + h * LOB[2]);
        let g3 = integrands_from(&bes[k], &blob, b);
        let ga = [g_prev.0, g1.0, g2.0, g3.0];
        let gc = [g_prev.1, g1.1, g2.1, g3.1];
        let mut sa = 0.0;
        let mut sc = 0.0;
        for i in 0..NQ {
            sa += w[i] * ga[i];
            sc += w[NQ - 1 - i] * gc[i]; // gc at b − hθ_j, θ_j = 1 − θ_i
        }
        pa[k] = h * sa;
        pc[k] = h * sc;
        decay[k] = x.exp();
        g_prev = g3;
    }
    // outer tail from the last node: geometric octaves, 8 panels each
    let r_end = r[n - 1];
    let mut cs = 0.0;
    {
        let mut edges = Vec::new();
        let mut lo = r_end;
        'oct: for _ in 0..24 {
            for q in 1..=8 {
                let e = lo * (1.0 + q as f64 / 8.0);
                edges.push(e);
                if alpha * (e - r_end) > 745.0 {
                    break 'oct;
                }
            }
            lo *= 2.0;
        }
        // accumulate from the far end inwards: cs(a) = e^{-α h} cs(b) + h Σ w gc(b − hθ)
        let mut b = *edges.last().unwrap();
        for idx in (0..edges.len()).rev() {
            let a = if idx == 0 { r_end } else { edges[idx - 1] };
            let h = b - a;
            let x = -alpha * h;
            let w = panel_weights(x, &lag);
            let mut sc = 0.0;
            for i in 0..NQ {
                sc += w[i] * integrands(alpha, &blob, b - h * LOB[i]).1;
            }
            cs = x.exp() * cs + h * sc;
            b = a;
        }
    }
    let mut cs_at = vec![0.0; m];
    for k in (0..m).rev() {
        cs_at[k] = cs;
        cs = decay[k] * cs + pc[k];
    }
    // cs is now cs(r_{f0}); the inner pieces [0, r_{f0}] adaptively (K0's log at 0)
    let rf = r[f0];
    let fk = |rho: f64| integrands(alpha, &blob, rho).1 * (-alpha * rho).exp();
    let c_rf = cs_at[0] * (-alpha * rf).exp();
    let c0 = c_rf + exact::integrate(&fk, 0.0, rf, 1e-17 * c_rf.abs());
    let fa = |rho: f64| integrands(alpha, &blob, rho).0 * (-alpha * (rf - rho)).exp();
    let as_est = exact::integrate(&fa, 0.0, rf, f64::INFINITY);
    let mut as_ = exact::integrate(&fa, 0.0, rf, 1e-17 * as_est.abs());
    let gamma = exact::taylor_gamma(alpha, delta, -c0, 40);
    let shift = exact::h1_shift(alpha);
    let mut out = Vec::with_capacity(n);
    for k in 0..f0 {
        let (h1, h2) = exact::taylor_eval(&gamma, s[k]);
        out.push((h1 + shift, h2));
    }
    for k in 0..m {
        if k > 0 {
            as_ = decay[k] * as_ + pa[k];
        }
        let (h1, h2) = exact::combine_with(&bes[k], alpha, delta, r[f0 + k], as_, cs_at[k]);
        out.push((h1 + shift, h2));
    }
    out
}
