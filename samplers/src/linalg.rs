//! Sample moments and the small dense linear algebra of proposal covariances (a few to a
//! few tens of parameters): the one mean/variance, mean/covariance and Cholesky routine of
//! the samplers, the summary statistics and the test harness.
//!
//! Hand-rolled rather than faer's: every sum has a fixed order, so a seed gives the same
//! bits on every machine (faer picks SIMD kernels, and so a summation order, by the CPU it
//! runs on). faer is used where no sampled output depends on the bits: the exact reference
//! answers of the toy models and the surrogate's kriging systems.

use pisces_core::Stream;
use rand_distr::{Distribution, StandardNormal};

/// A symmetric positive-definite matrix factored as L·Lᵀ (row-major lower triangle).
#[derive(Debug, Clone, PartialEq)]
pub struct Cholesky {
    pub dim: usize,
    /// Row-major d×d; entries above the diagonal are zero.
    pub l: Vec<f64>,
    /// The diagonal jitter that had to be added to make the matrix positive definite.
    pub jitter: f64,
}

/// Plain Cholesky of a row-major symmetric d×d matrix; `None` if not positive definite.
pub fn cholesky_plain(a: &[f64], d: usize) -> Option<Vec<f64>> {
    let mut l = vec![0.0; d * d];
    for i in 0..d {
        for j in 0..=i {
            let mut s = a[i * d + j];
            for k in 0..j {
                s -= l[i * d + k] * l[j * d + k];
            }
            if i == j {
                if !(s > 0.0) || !s.is_finite() {
                    return None;
                }
                l[i * d + i] = s.sqrt();
            } else {
                l[i * d + j] = s / l[j * d + j];
            }
        }
    }
    Some(l)
}

impl Cholesky {
    /// Factor `a` (row-major, symmetric), adding diagonal jitter ε·(mean diagonal) with ε
    /// growing from 1e-10 by factors of 10 until the factorisation succeeds. A matrix of
    /// zeros (all samples equal) gets a jitter of 1e-12·max(1, scale²).
    pub fn new_regularised(a: &[f64], d: usize, scale: f64) -> Cholesky {
        if let Some(l) = cholesky_plain(a, d) {
            return Cholesky { dim: d, l, jitter: 0.0 };
        }
        let mean_diag = (0..d).map(|i| a[i * d + i].abs()).filter(|v| v.is_finite()).sum::<f64>() / d as f64;
        let base = if mean_diag > 0.0 { mean_diag } else { 1e-12 * scale.max(1.0).powi(2) };
        let mut eps = 1e-10;
        loop {
            let jitter = eps * base;
            let mut b: Vec<f64> = a.iter().map(|v| if v.is_finite() { *v } else { 0.0 }).collect();
            for i in 0..d {
                b[i * d + i] += jitter;
            }
            if let Some(l) = cholesky_plain(&b, d) {
                return Cholesky { dim: d, l, jitter };
            }
            eps *= 10.0;
            if eps > 1e12 {
                // Unreachable for finite input; fall back to a scaled identity.
                let mut l = vec![0.0; d * d];
                for i in 0..d {
                    l[i * d + i] = base.sqrt().max(1e-300);
                }
                return Cholesky { dim: d, l, jitter: base };
            }
        }
    }

    /// L·z.
    pub fn mul(&self, z: &[f64]) -> Vec<f64> {
        let d = self.dim;
        (0..d).map(|i| (0..=i).map(|k| self.l[i * d + k] * z[k]).sum()).collect()
    }

    /// Solve L·y = b (forward substitution).
    pub fn solve_lower(&self, b: &[f64]) -> Vec<f64> {
        let d = self.dim;
        let mut y = vec![0.0; d];
        for i in 0..d {
            let mut s = b[i];
            for k in 0..i {
                s -= self.l[i * d + k] * y[k];
            }
            y[i] = s / self.l[i * d + i];
        }
        y
    }

    /// ln det(L·Lᵀ).
    pub fn ln_det(&self) -> f64 {
        2.0 * (0..self.dim).map(|i| self.l[i * self.dim + i].ln()).sum::<f64>()
    }

    /// Draw x = mean + L·z, z standard normal.
    pub fn sample(&self, mean: &[f64], rng: &mut Stream) -> Vec<f64> {
        let z: Vec<f64> = (0..self.dim).map(|_| StandardNormal.sample(rng)).collect();
        let lz = self.mul(&z);
        mean.iter().zip(lz).map(|(m, v)| m + v).collect()
    }

    /// Log-density of N(mean, L·Lᵀ) at x.
    pub fn mvn_ln_pdf(&self, mean: &[f64], x: &[f64]) -> f64 {
        let diff: Vec<f64> = x.iter().zip(mean).map(|(a, b)| a - b).collect();
        let y = self.solve_lower(&diff);
        let q: f64 = y.iter().map(|v| v * v).sum();
        -0.5 * (q + self.ln_det() + self.dim as f64 * (2.0 * std::f64::consts::PI).ln())
    }
}

/// Arithmetic mean, summed in order (NaN for no values).
pub fn mean(x: &[f64]) -> f64 {
    x.iter().sum::<f64>() / x.len() as f64
}

/// Mean and sample variance (two-pass, divisor n − 1; variance 0 for fewer than 2 values).
pub fn mean_var(x: &[f64]) -> (f64, f64) {
    let n = x.len() as f64;
    let m = mean(x);
    let v = if n > 1.0 { x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (n - 1.0) } else { 0.0 };
    (m, v)
}

/// Weighted mean and covariance (row-major) of samples; `weights` need not be normalised.
/// Samples with zero weight are skipped.
pub fn weighted_mean_cov(samples: &[Vec<f64>], weights: &[f64]) -> (Vec<f64>, Vec<f64>) {
    let d = samples.first().map_or(0, |s| s.len());
    let total: f64 = weights.iter().sum();
    let mut mean = vec![0.0; d];
    for (s, &w) in samples.iter().zip(weights) {
        if w > 0.0 {
            for k in 0..d {
                mean[k] += w / total * s[k];
            }
        }
    }
    let mut cov = vec![0.0; d * d];
    for (s, &w) in samples.iter().zip(weights) {
        if w > 0.0 {
            let f = w / total;
            for i in 0..d {
                let di = s[i] - mean[i];
                for j in 0..=i {
                    cov[i * d + j] += f * di * (s[j] - mean[j]);
                }
            }
        }
    }
    for i in 0..d {
        for j in 0..i {
            cov[j * d + i] = cov[i * d + j];
        }
    }
    (mean, cov)
}

/// Unweighted mean and covariance (divisor n − 1).
pub fn mean_cov(samples: &[Vec<f64>]) -> (Vec<f64>, Vec<f64>) {
    let n = samples.len() as f64;
    let (mean, mut cov) = weighted_mean_cov(samples, &vec![1.0; samples.len()]);
    if n > 1.0 {
        for v in &mut cov {
            *v *= n / (n - 1.0);
        }
    }
    (mean, cov)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cholesky_reconstructs_and_regularises() {
        let a = [4.0, 2.0, 0.6, 2.0, 2.0, 0.5, 0.6, 0.5, 3.0];
        let c = Cholesky::new_regularised(&a, 3, 1.0);
        assert_eq!(c.jitter, 0.0);
        for i in 0..3 {
            for j in 0..3 {
                let v: f64 = (0..3).map(|k| c.l[i * 3 + k] * c.l[j * 3 + k]).sum();
                assert!((v - a[i * 3 + j]).abs() < 1e-12);
            }
        }
        // Singular (rank one) matrix: jitter makes it factorable.
        let s = [1.0, 1.0, 1.0, 1.0];
        let c = Cholesky::new_regularised(&s, 2, 1.0);
        assert!(c.jitter > 0.0 && c.jitter < 1e-6);
        // All zeros.
        let c = Cholesky::new_regularised(&[0.0; 4], 2, 1.0);
        assert!(c.jitter > 0.0 && c.l[0] > 0.0);
        // ln det and density of a diagonal normal.
        let c = Cholesky::new_regularised(&[4.0, 0.0, 0.0, 9.0], 2, 1.0);
        assert!((c.ln_det() - 36f64.ln()).abs() < 1e-12);
        let lp = c.mvn_ln_pdf(&[0.0, 0.0], &[2.0, 3.0]);
        let want = -1.0 - 36f64.ln() / 2.0 - (2.0 * std::f64::consts::PI).ln();
        assert!((lp - want).abs() < 1e-12);
    }
}
