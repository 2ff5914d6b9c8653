//! The adaptive TMCMC kernel's independent proposal: a Gaussian fitted to the weighted
//! samples, optionally mixed with *look-ahead* Gaussians fitted to the same samples
//! re-weighted to exponents beyond the stage's (docs/evidence.md, "Funnels"). Those sit
//! where the tempered distributions are heading — the narrow neck of a funnel, say —
//! and let the independent proposals put particles there before the stages arrive.

use crate::linalg::{Cholesky, weighted_mean_cov};
use pisces_core::Stream;
use rand::RngExt;

/// Look-ahead exponents: q_next + m·Δq for these m (Δq the stage's increment).
const LOOKAHEAD_MULTIPLES: [f64; 5] = [2.0, 4.0, 8.0, 16.0, 32.0];
/// Mixture weight of each look-ahead component (the fitted Gaussian keeps the rest).
const LOOKAHEAD_WEIGHT: f64 = 0.18;

/// Σ_k π_k N(μ_k, L_k L_kᵀ); component 0 is the Gaussian fitted at the stage's exponent.
#[derive(Debug, Clone)]
pub(crate) struct Mixture {
    weights: Vec<f64>,
    means: Vec<Vec<f64>>,
    chols: Vec<Cholesky>,
}

impl Mixture {
    /// The fitted Gaussian alone.
    pub fn single(mean: Vec<f64>, chol: Cholesky) -> Self {
        Mixture { weights: vec![1.0], means: vec![mean], chols: vec![chol] }
    }

    /// Add look-ahead components: the samples' weighted mean and covariance (× `inflation`)
    /// under the log-weights `ln_w_k + m·dq·ln L_k`, for each multiple m in turn while the
    /// weights' effective sample size is at least d + 2.
    pub fn add_lookahead(
        &mut self,
        samples: &[Vec<f64>],
        ln_w: &[f64],
        ln_l: &[f64],
        dq: f64,
        inflation: f64,
        scale: f64,
    ) {
        let d = self.means[0].len();
        for m in LOOKAHEAD_MULTIPLES {
            let lw: Vec<f64> = ln_w
                .iter()
                .zip(ln_l)
                .map(|(w, l)| if l.is_finite() { w + m * dq * l } else { f64::NEG_INFINITY })
                .collect();
            let max = lw.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            if !max.is_finite() {
                break;
            }
            let w: Vec<f64> = lw.iter().map(|v| (v - max).exp()).collect();
            let ess = w.iter().sum::<f64>().powi(2) / w.iter().map(|v| v * v).sum::<f64>();
            if ess < (d + 2) as f64 {
                break;
            }
            let (mean, cov) = weighted_mean_cov(samples, &w);
            let cov: Vec<f64> = cov.iter().map(|v| v * inflation).collect();
            self.means.push(mean);
            self.chols.push(Cholesky::new_regularised(&cov, d, scale));
            self.weights.push(LOOKAHEAD_WEIGHT);
        }
        self.weights[0] = 1.0 - LOOKAHEAD_WEIGHT * (self.weights.len() - 1) as f64;
    }

    /// Number of components.
    pub fn len(&self) -> usize {
        self.weights.len()
    }

    /// Log-density at x.
    pub fn ln_pdf(&self, x: &[f64]) -> f64 {
        if self.len() == 1 {
            return self.chols[0].mvn_ln_pdf(&self.means[0], x);
        }
        let terms: Vec<f64> =
            (0..self.len()).map(|k| self.weights[k].ln() + self.chols[k].mvn_ln_pdf(&self.means[k], x)).collect();
        pisces_core::math::log_sum_exp(&terms)
    }

    /// A draw and the component it came from. With one component it takes d normals from
    /// `rng` (as a plain Gaussian draw), else one uniform more for the component.
    pub fn sample(&self, rng: &mut Stream) -> (Vec<f64>, usize) {
        let k = if self.len() == 1 {
            0
        } else {
            let u: f64 = rng.random();
            let mut c = 0.0;
            self.weights
                .iter()
                .position(|w| {
                    c += w;
                    u < c
                })
                .unwrap_or(self.len() - 1)
        };
        (self.chols[k].sample(&self.means[k], rng), k)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pisces_core::rng::stream;

    fn chol(v: f64) -> Cholesky {
        Cholesky::new_regularised(&[v, 0.0, 0.0, v], 2, 1.0)
    }

    /// The mixture density is the weighted sum of its components' densities, a single
    /// component draws as the plain Gaussian does, and component frequencies follow the
    /// weights (5 binomial standard errors over 20 000 draws).
    #[test]
    fn density_draws_and_weights() {
        let single = Mixture::single(vec![0.0, 0.0], chol(4.0));
        let x = [0.7, -1.1];
        assert_eq!(single.ln_pdf(&x), chol(4.0).mvn_ln_pdf(&[0.0, 0.0], &x));
        let (a, k) = single.sample(&mut stream(1, 2, 3));
        assert_eq!((a, k), (chol(4.0).sample(&[0.0, 0.0], &mut stream(1, 2, 3)), 0));

        // Samples on a line; ln L peaks at the right end, so look-ahead components move right.
        let samples: Vec<Vec<f64>> = (0..400).map(|i| vec![i as f64 / 100.0, (i % 7) as f64 / 7.0]).collect();
        let ln_l: Vec<f64> = samples.iter().map(|s| -(s[0] - 4.0).powi(2)).collect();
        let mut m = single.clone();
        m.add_lookahead(&samples, &vec![0.0; 400], &ln_l, 0.5, 1.0, 1.0);
        assert!(m.len() > 2, "{}", m.len());
        assert!((m.weights.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        assert!(m.means.windows(2).skip(1).all(|p| p[1][0] > p[0][0]), "{:?}", m.means);
        let direct: f64 = (0..m.len()).map(|k| m.weights[k] * m.chols[k].mvn_ln_pdf(&m.means[k], &x).exp()).sum();
        assert!((m.ln_pdf(&x) - direct.ln()).abs() < 1e-12);
        let mut rng = stream(4, 0, 0);
        let n = 20_000;
        let mut hits = vec![0usize; m.len()];
        for _ in 0..n {
            hits[m.sample(&mut rng).1] += 1;
        }
        for (h, w) in hits.iter().zip(&m.weights) {
            let se = (w * (1.0 - w) / n as f64).sqrt();
            assert!((*h as f64 / n as f64 - w).abs() < 5.0 * se, "{hits:?} vs {:?}", m.weights);
        }
        // Weights so concentrated that no look-ahead fit has d + 2 effective samples: none added.
        let mut none = single.clone();
        none.add_lookahead(&samples, &vec![0.0; 400], &ln_l, 1e4, 1.0, 1.0);
        assert_eq!(none.len(), 1);
    }
}
