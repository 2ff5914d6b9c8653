//! Modified Bessel functions of orders 0 and 1 in the combinations the Brinkmanlet needs,
//! exponentially scaled so that no product overflows or underflows for z up to 1e300.
//!
//! * `z <= SMALL`: power series (with the logarithmic parts of K written out), which also
//!   give the cancellation-free combinations `P(z) = (z K1(z) - 1)/z²`,
//!   `Q(z) = (I0(z) - 1)/z²` and `I1(z)/z`.
//! * `SMALL < z <= LARGE`: `puruspe` (relative error ~2e-15), rescaled by `exp(±z)`.
//! * `z > LARGE`: the Hankel asymptotic expansions, scaled.

/// Euler–Mascheroni constant.
pub const EULER_GAMMA: f64 = 0.577_215_664_901_532_860_6;

/// Below this argument the power series are used.
pub const SMALL: f64 = 2.0;
/// Above this argument the Hankel expansions are used.
pub const LARGE: f64 = 60.0;

/// All the Bessel quantities at one argument `z > 0`, exponentially scaled:
/// `k0s = K0(z) e^z`, `k1s = z K1(z) e^z`, `i0s = I0(z) e^{-z}`, `i1zs = I1(z)/z e^{-z}`,
/// `qs = (I0(z) - 1)/z² e^{-z}`, and unscaled `k0 = K0(z)` and `p = (z K1(z) - 1)/z²`.
#[derive(Debug, Clone, Copy)]
pub struct Bessel {
    pub k0: f64,
    pub k0s: f64,
    pub zk1s: f64,
    pub i0s: f64,
    pub i1zs: f64,
    pub qs: f64,
    pub p: f64,
}

/// Power-series values for `z <= SMALL`: (I0, I1/z, Q, K0, P).
fn series(z: f64) -> (f64, f64, f64, f64, f64) {
    let t = 0.25 * z * z;
    let lz = (0.5 * z).ln();
    // term_k = t^k / (k!)^2 and u_k = t^k / (k! (k+1)!)
    let mut term = 1.0f64; // k = 0
    let mut i0 = 1.0f64;
    let mut q = 0.25f64; // Q = 1/4 * sum_k t^k/((k+1)!)^2
    let mut i1z = 0.5f64;
    let mut k0reg = 0.0f64; // sum_{k>=1} t^k H_k / (k!)^2
    let mut psum = 1.0 - 2.0 * EULER_GAMMA; // k = 0 term of sum [psi(k+1)+psi(k+2)] u_k
    let mut harm = 0.0f64; // H_k
    let mut u = 1.0f64;
    for k in 1..40 {
        let kf = k as f64;
        term *= t / (kf * kf);
        u *= t / (kf * (kf + 1.0));
        harm += 1.0 / kf;
        i0 += term;
        i1z += 0.5 * u;
        q += 0.25 * term / ((kf + 1.0) * (kf + 1.0));
        k0reg += term * harm;
        let h1 = harm + 1.0 / (kf + 1.0);
        psum += (2.0 * (-EULER_GAMMA) + harm + h1) * u;
        if term < 1e-18 * i0 && u < 1e-18 {
            break;
        }
    }
    let k0 = -(lz + EULER_GAMMA) * i0 + k0reg;
    let p = lz * i1z - 0.25 * psum;
    (i0, i1z, q, k0, p)
}

/// Hankel asymptotic sums `sum_k a_k(nu)/z^k` (sign `+1`, for K) or `sum (-1)^k a_k/z^k` (I).
fn hankel(nu2x4: f64, z: f64, sign: f64) -> f64 {
    let mut sum = 1.0f64;
    let mut term = 1.0f64;
    for k in 1..40 {
        let kf = k as f64;
        let odd = 2.0 * kf - 1.0;
        term *= (nu2x4 - odd * odd) / (kf * 8.0 * z) * sign;
        sum += term;
        if term.abs() < 1e-18 {
            break;
        }
    }
    sum
}

/// (Q(x) e^{−x}, K0(x) e^{x}) for x > 0: the two radial integrands' Bessel factors.
pub fn qs_k0s(x: f64) -> (f64, f64) {
    if x <= SMALL {
        let t = 0.25 * x * x;
        let mut term = 1.0f64;
        let mut i0 = 1.0f64;
        let mut q = 0.25f64;
        let mut k0reg = 0.0f64;
        let mut harm = 0.0f64;
        let mut k = 1.0f64;
        while term > 1e-18 * i0 {
            term *= t / (k * k);
            harm += 1.0 / k;
            i0 += term;
            q += 0.25 * term / ((k + 1.0) * (k + 1.0));
            k0reg += term * harm;
            k += 1.0;
        }
        let k0 = -((0.5 * x).ln() + EULER_GAMMA) * i0 + k0reg;
        let ex = x.exp();
        (q / ex, k0 * ex)
    } else if x <= LARGE {
        let ex = x.exp();
        let i0 = puruspe::In(0, x);
        let k0 = puruspe::Kn(0, x);
        ((i0 - 1.0) / (x * x) / ex, k0 * ex)
    } else {
        let b = Bessel::at(x);
        (b.qs, b.k0s)
    }
}

impl Bessel {
    /// Evaluate at `z > 0`.
    pub fn at(z: f64) -> Bessel {
        if z <= SMALL {
            let (i0, i1z, q, k0, p) = series(z);
            let ez = z.exp();
            let emz = 1.0 / ez;
            Bessel { k0, k0s: k0 * ez, zk1s: (1.0 + z * z * p) * ez, i0s: i0 * emz, i1zs: i1z * emz, qs: q * emz, p }
        } else if z <= LARGE {
            let ez = z.exp();
            let emz = (-z).exp();
            let k0 = puruspe::Kn(0, z);
            let k1 = puruspe::Kn(1, z);
            let i0 = puruspe::In(0, z);
            let i1 = puruspe::In(1, z);
            Bessel {
                k0,
                k0s: k0 * ez,
                zk1s: z * k1 * ez,
                i0s: i0 * emz,
                i1zs: i1 / z * emz,
                qs: (i0 * emz - emz) / (z * z),
                p: (z * k1 - 1.0) / (z * z),
            }
        } else {
            let c = (std::f64::consts::FRAC_PI_2 / z).sqrt();
            let k0s = c * hankel(0.0, z, 1.0);
            let k1s = c * hankel(4.0, z, 1.0);
            let d = 1.0 / (2.0 * std::f64::consts::PI * z).sqrt();
            let i0s = d * hankel(0.0, z, -1.0);
            let i1s = d * hankel(4.0, z, -1.0);
            let emz = (-z).exp();
            Bessel {
                k0: k0s * emz,
                k0s,
                zk1s: z * k1s,
                i0s,
                i1zs: i1s / z,
                qs: (i0s - emz) / (z * z),
                p: (z * k1s * emz - 1.0) / (z * z),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn branches_agree() {
        // series vs puruspe at the SMALL boundary, puruspe vs Hankel at LARGE. The two
        // arguments differ by 2e-12 relative, which moves these functions by up to ~4e-12
        // relative (|d ln f / d ln z| ≤ 2 here); a wrong branch is off by far more.
        for &(a, b) in &[(SMALL * (1.0 - 1e-12), SMALL * (1.0 + 1e-12)), (LARGE * (1.0 - 1e-12), LARGE * (1.0 + 1e-12))]
        {
            let x = Bessel::at(a);
            let y = Bessel::at(b);
            for (u, v) in [(x.k0s, y.k0s), (x.zk1s, y.zk1s), (x.i0s, y.i0s), (x.i1zs, y.i1zs), (x.qs, y.qs)] {
                assert!((u - v).abs() <= 1e-11 * u.abs(), "{a}: {u} vs {v}");
            }
        }
        let s = Bessel::at(1.0);
        assert!((s.k0 - 0.421_024_438_240_708_3).abs() < 1e-15);
        assert!((s.zk1s * (-1.0f64).exp() - 0.601_907_230_197_234_6).abs() < 1e-15);
    }
}
