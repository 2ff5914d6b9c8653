//! Multi-output kriging: one correlation function for every output (so one Cholesky
//! factorisation serves them all), a constant mean and an amplitude per output, and the
//! correlation lengths fitted by maximum (profile) likelihood with a deterministic search.
//!
//! For output k with training values y_k at inputs X (n points, already normalised):
//! μ_k = 1ᵀR⁻¹y_k / 1ᵀR⁻¹1 (generalised least squares), σ_k² = (y_k − μ_k)ᵀR⁻¹(y_k − μ_k)/n,
//! mean(x) = μ_k + r(x)ᵀR⁻¹(y_k − μ_k), var(x) = σ_k² [1 − rᵀR⁻¹r + (1 − 1ᵀR⁻¹r)²/1ᵀR⁻¹1]
//! (ordinary kriging). The profile log-likelihood of the lengths is
//! −½ Σ_k n ln σ_k² − ½ K ln|R| over the K outputs that vary. Linear algebra is faer's,
//! sequential, so results do not depend on the number of threads.

use faer::linalg::solvers::Solve;
use faer::{Mat, Par, Side};
use serde::{Deserialize, Serialize};

/// The correlation function.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Kernel {
    /// Matérn ν = 5/2 (twice differentiable; robust conditioning). The default.
    #[default]
    Matern52,
    /// Squared exponential (infinitely smooth; needs a larger nugget with dense points).
    Gaussian,
}

impl Kernel {
    /// Correlation at scaled distance² `r2`.
    #[inline]
    fn corr(self, r2: f64) -> f64 {
        match self {
            Kernel::Matern52 => {
                let r = (5.0 * r2).sqrt();
                (1.0 + r + r * r / 3.0) * (-r).exp()
            }
            Kernel::Gaussian => (-0.5 * r2).exp(),
        }
    }
}

/// Smallest correlation length searched (inputs are normalised to unit prior sd).
const LN_LEN_MIN: f64 = -6.9; // 0.001
/// Largest correlation length, as a multiple of the training inputs' extent in that
/// direction: longer lengths make R nearly singular, the amplitude explode and the
/// nugget's variance floor dominate the error estimate.
const LEN_MAX_PER_EXTENT: f64 = 2.0;
/// First nugget tried (relative to the unit correlation); multiplied by 100 until R + τI factors.
const NUGGET0: f64 = 1e-10;
const NUGGET_MAX: f64 = 1e-3;

/// A fitted model.
#[derive(Debug, Clone)]
pub struct Kriging {
    kernel: Kernel,
    inv_len: Vec<f64>,
    x: Vec<Vec<f64>>,
    /// Lower Cholesky factor of R + τI.
    l: Mat<f64>,
    /// R⁻¹(y_k − μ_k), column k.
    alpha: Mat<f64>,
    /// R⁻¹1 and 1ᵀR⁻¹1.
    rinv_one: Vec<f64>,
    one_rinv_one: f64,
    mu: Vec<f64>,
    amp2: Vec<f64>,
    /// Nugget used.
    pub nugget: f64,
    /// Profile log-likelihood at the fitted lengths.
    pub log_likelihood: f64,
}

/// Fitted hyperparameters: ln correlation length per input.
pub type Hyper = Vec<f64>;

fn corr_matrix(kernel: Kernel, x: &[Vec<f64>], inv_len: &[f64], nugget: f64) -> Mat<f64> {
    let n = x.len();
    let mut r = Mat::<f64>::zeros(n, n);
    for i in 0..n {
        r[(i, i)] = 1.0 + nugget;
        for j in 0..i {
            let v = kernel.corr(dist2(&x[i], &x[j], inv_len));
            r[(i, j)] = v;
            r[(j, i)] = v;
        }
    }
    r
}

#[inline]
fn dist2(a: &[f64], b: &[f64], inv_len: &[f64]) -> f64 {
    let mut s = 0.0;
    for ((p, q), w) in a.iter().zip(b).zip(inv_len) {
        let t = (p - q) * w;
        s += t * t;
    }
    s
}

impl Kriging {
    /// Fit at given ln-lengths: `None` if R cannot be factored even with the largest nugget.
    /// `y[i]` holds the K outputs at `x[i]`.
    pub fn with_hyper(kernel: Kernel, x: &[Vec<f64>], y: &[Vec<f64>], ln_len: &[f64]) -> Option<Kriging> {
        let n = x.len();
        let k_out = y.first().map_or(0, |v| v.len());
        let inv_len: Vec<f64> = ln_len.iter().map(|l| (-l).exp()).collect();
        let mut nugget = NUGGET0;
        let llt = loop {
            let r = corr_matrix(kernel, x, &inv_len, nugget);
            match r.llt(Side::Lower) {
                Ok(f) => break f,
                Err(_) if nugget < NUGGET_MAX => nugget *= 100.0,
                Err(_) => return None,
            }
        };
        let ones = Mat::<f64>::from_fn(n, 1, |_, _| 1.0);
        let rinv_one_m = llt.solve(&ones);
        let rinv_one: Vec<f64> = (0..n).map(|i| rinv_one_m[(i, 0)]).collect();
        let one_rinv_one: f64 = rinv_one.iter().sum();
        let ymat = Mat::<f64>::from_fn(n, k_out, |i, k| y[i][k]);
        let rinv_y = llt.solve(&ymat);
        let mut mu = vec![0.0; k_out];
        let mut amp2 = vec![0.0; k_out];
        let mut alpha = Mat::<f64>::zeros(n, k_out);
        let l = llt.L().to_owned();
        let ln_det: f64 = 2.0 * (0..n).map(|i| l[(i, i)].ln()).sum::<f64>();
        let mut ll = 0.0;
        let mut varying = 0usize;
        for k in 0..k_out {
            let s: f64 = (0..n).map(|i| rinv_y[(i, k)]).sum();
            mu[k] = s / one_rinv_one;
            for i in 0..n {
                alpha[(i, k)] = rinv_y[(i, k)] - mu[k] * rinv_one[i];
            }
            let q: f64 = (0..n).map(|i| (y[i][k] - mu[k]) * alpha[(i, k)]).sum();
            amp2[k] = (q / n as f64).max(0.0);
            let (lo, hi) = y.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v[k]), b.max(v[k])));
            if hi > lo && amp2[k] > 0.0 {
                ll += -0.5 * n as f64 * amp2[k].ln();
                varying += 1;
            }
        }
        ll -= 0.5 * varying as f64 * ln_det;
        if !ll.is_finite() {
            return None;
        }
        Some(Kriging {
            kernel,
            inv_len,
            x: x.to_vec(),
            l,
            alpha,
            rinv_one,
            one_rinv_one,
            mu,
            amp2,
            nugget,
            log_likelihood: ll,
        })
    }

    /// Fit the lengths by maximum profile likelihood: from `start` (a previous fit) a compass
    /// search with steps 0.5 … 1/32; without one, first the best common length on a grid.
    pub fn fit(kernel: Kernel, x: &[Vec<f64>], y: &[Vec<f64>], start: Option<&[f64]>) -> Option<(Kriging, Hyper)> {
        let d = x.first()?.len();
        let hi: Vec<f64> = (0..d)
            .map(|j| {
                let (lo, hi) =
                    x.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p[j]), b.max(p[j])));
                (LEN_MAX_PER_EXTENT * (hi - lo)).max(2.0 * LN_LEN_MIN.exp()).ln()
            })
            .collect();
        let lo_all = LN_LEN_MIN;
        let hi_all = hi.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let eval = |h: &[f64]| Kriging::with_hyper(kernel, x, y, h);
        let (mut best_h, mut best, mut step) = match start {
            Some(h) if h.len() == d => {
                let h: Vec<f64> = h.iter().zip(&hi).map(|(v, m)| v.clamp(LN_LEN_MIN, *m)).collect();
                let m = eval(&h);
                (h, m, 0.5)
            }
            _ => {
                let mut best: Option<(Hyper, Kriging)> = None;
                for g in 0..24 {
                    let l = lo_all + (hi_all - lo_all) * g as f64 / 23.0;
                    let h: Vec<f64> = hi.iter().map(|m| l.min(*m)).collect();
                    if let Some(m) = eval(&h)
                        && best.as_ref().is_none_or(|(_, b)| m.log_likelihood > b.log_likelihood)
                    {
                        best = Some((h, m));
                    }
                }
                let (h, m) = best?;
                (h, Some(m), 1.0)
            }
        };
        if best.is_none() {
            // The previous lengths no longer factor: start over from the grid.
            return Kriging::fit(kernel, x, y, None);
        }
        while step >= 1.0 / 32.0 {
            let mut improved = false;
            for j in 0..d {
                for sign in [1.0, -1.0] {
                    let mut h = best_h.clone();
                    h[j] = (h[j] + sign * step).clamp(LN_LEN_MIN, hi[j]);
                    if h[j] == best_h[j] {
                        continue;
                    }
                    if let Some(m) = eval(&h)
                        && m.log_likelihood > best.as_ref().map_or(f64::NEG_INFINITY, |b| b.log_likelihood)
                    {
                        best_h = h;
                        best = Some(m);
                        improved = true;
                        break;
                    }
                }
            }
            if !improved {
                step *= 0.5;
            }
        }
        best.map(|m| (m, best_h))
    }

    /// Number of training points.
    pub fn len(&self) -> usize {
        self.x.len()
    }

    /// Whether there are no training points.
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }

    /// Correlations of `x` with every training point.
    fn r(&self, x: &[f64]) -> Vec<f64> {
        self.x.iter().map(|t| self.kernel.corr(dist2(x, t, &self.inv_len))).collect()
    }

    /// Predictive means of every output at `x` (written into `out`).
    pub fn mean_into(&self, x: &[f64], out: &mut [f64]) {
        let r = self.r(x);
        let k_out = self.mu.len();
        for k in 0..k_out {
            let col = self.alpha.col(k);
            let mut s = self.mu[k];
            for (i, ri) in r.iter().enumerate() {
                s += ri * col[i];
            }
            out[k] = s;
        }
    }

    /// The correlation-scale predictive variance c(x) (output k's variance is σ_k²·c) and
    /// v = L⁻¹r (for incremental updates).
    pub fn unit_variance(&self, x: &[f64]) -> (f64, Vec<f64>) {
        let r = self.r(x);
        let n = r.len();
        let mut v = Mat::<f64>::from_fn(n, 1, |i, _| r[i]);
        faer::linalg::triangular_solve::solve_lower_triangular_in_place(self.l.as_ref(), v.as_mut(), Par::Seq);
        let vv: Vec<f64> = (0..n).map(|i| v[(i, 0)]).collect();
        let rr: f64 = vv.iter().map(|a| a * a).sum();
        let u: f64 = 1.0 - r.iter().zip(&self.rinv_one).map(|(a, b)| a * b).sum::<f64>();
        ((1.0 - rr + u * u / self.one_rinv_one).max(0.0), vv)
    }

    /// Predictive means and standard deviations of every output at `x`.
    pub fn predict(&self, x: &[f64]) -> (Vec<f64>, Vec<f64>) {
        let mut m = vec![0.0; self.mu.len()];
        self.mean_into(x, &mut m);
        let (c, _) = self.unit_variance(x);
        let sd = self.amp2.iter().map(|a| (a * c).sqrt()).collect();
        (m, sd)
    }

    /// Correlation between two points (the kernel at the fitted lengths).
    pub fn corr(&self, a: &[f64], b: &[f64]) -> f64 {
        self.kernel.corr(dist2(a, b, &self.inv_len))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An analytic function of two inputs is reproduced between the training points with
    /// an error inside ~4 predictive sds, and exactly (to the nugget) at them.
    #[test]
    fn interpolates_a_smooth_function_with_honest_errors() {
        let f = |x: &[f64]| vec![(1.3 * x[0]).sin() + 0.5 * x[1] * x[1], (x[0] - x[1]).exp()];
        let mut x = Vec::new();
        for i in 0..7 {
            for j in 0..7 {
                x.push(vec![-1.5 + 0.5 * i as f64, -1.5 + 0.5 * j as f64]);
            }
        }
        let y: Vec<Vec<f64>> = x.iter().map(|p| f(p)).collect();
        let (gp, h) = Kriging::fit(Kernel::Matern52, &x, &y, None).unwrap();
        assert_eq!(h.len(), 2);
        let (m, sd) = gp.predict(&x[10]);
        assert!((m[0] - y[10][0]).abs() < 1e-6 && sd[0] < 1e-3, "{m:?} {sd:?}");
        let mut worst: f64 = 0.0;
        for t in [[0.23, -0.61], [-1.1, 0.9], [0.77, 1.31], [-0.05, 0.02]] {
            let (m, sd) = gp.predict(&t);
            let e = f(&t);
            for k in 0..2 {
                assert!((m[k] - e[k]).abs() < 0.02, "{t:?}: {} vs {}", m[k], e[k]);
                worst = worst.max((m[k] - e[k]).abs() / sd[k]);
            }
        }
        assert!(worst < 4.0, "errors up to {worst} predictive sds");
        // Refit from the previous lengths gives the same optimum neighbourhood.
        let (gp2, _) = Kriging::fit(Kernel::Matern52, &x, &y, Some(&h)).unwrap();
        assert!(gp2.log_likelihood >= gp.log_likelihood - 1e-9);
    }

    #[test]
    fn constant_outputs_do_not_break_the_fit() {
        let x: Vec<Vec<f64>> = (0..6).map(|i| vec![i as f64 * 0.4]).collect();
        let y: Vec<Vec<f64>> = x.iter().map(|p| vec![2.0, p[0] * 3.0]).collect();
        let (gp, _) = Kriging::fit(Kernel::Gaussian, &x, &y, None).unwrap();
        let (m, sd) = gp.predict(&[0.9]);
        assert!((m[0] - 2.0).abs() < 1e-9 && sd[0] < 1e-9);
        assert!((m[1] - 2.7).abs() < 1e-3, "{}", m[1]);
    }
}
