//! Test support: a linear-Gaussian problem with analytic evidence and posterior.
#![allow(dead_code)]

use pisces_core::{Likelihood, ModelError, Posterior, ProductPrior, Univariate};
use rand_distr::{Distribution, StandardNormal};

/// y = A θ + ε, ε ~ N(0, σ² I); prior θ_k ~ N(μ_k, s_k²).
#[derive(Debug, Clone)]
pub struct LinearGaussian {
    pub a: Vec<Vec<f64>>,
    pub y: Vec<f64>,
    pub sigma: f64,
    pub prior_mean: Vec<f64>,
    pub prior_sd: Vec<f64>,
    /// Make every evaluation with θ_0 above this fail (to test failure handling).
    pub fail_above: Option<f64>,
}

impl Likelihood for LinearGaussian {
    fn param_names(&self) -> Vec<String> {
        (0..self.prior_mean.len()).map(|k| format!("t{k}")).collect()
    }
    fn ln_likelihood(&self, theta: &[f64]) -> Result<f64, ModelError> {
        if let Some(c) = self.fail_above
            && theta[0] > c
        {
            return Err(ModelError::Evaluation("test failure".into()));
        }
        let m = self.y.len() as f64;
        let ss: f64 = self
            .a
            .iter()
            .zip(&self.y)
            .map(|(row, y)| {
                let p: f64 = row.iter().zip(theta).map(|(a, t)| a * t).sum();
                (y - p).powi(2)
            })
            .sum();
        Ok(-0.5 * ss / (self.sigma * self.sigma)
            - 0.5 * m * (2.0 * std::f64::consts::PI * self.sigma * self.sigma).ln())
    }
}

/// Solve a symmetric positive-definite system by Cholesky (faer); returns (solution columns, ln det).
fn spd_solve(a: &[Vec<f64>], b: &[Vec<f64>]) -> (Vec<Vec<f64>>, f64) {
    use faer::linalg::solvers::Solve;
    let n = a.len();
    let llt = faer::Mat::<f64>::from_fn(n, n, |i, j| a[i][j]).llt(faer::Side::Lower).expect("positive definite");
    let ln_det = 2.0 * (0..n).map(|i| llt.L()[(i, i)].ln()).sum::<f64>();
    let x = llt.solve(faer::Mat::<f64>::from_fn(n, b.len(), |i, j| b[j][i]));
    ((0..b.len()).map(|j| (0..n).map(|i| x[(i, j)]).collect()).collect(), ln_det)
}

impl LinearGaussian {
    /// A problem in `d` dimensions with `m` observations, a correlated design, data drawn
    /// from θ* = prior mean + prior sd (seeded).
    pub fn new(d: usize, m: usize, sigma: f64, seed: u64) -> Self {
        let mut rng = pisces_core::rng::stream(seed, 1234, 0);
        let a: Vec<Vec<f64>> = (0..m)
            .map(|_| (0..d).map(|_| StandardNormal.sample(&mut rng)).collect::<Vec<f64>>())
            .map(|row: Vec<f64>| {
                // Mix in a common component so the posterior is correlated.
                let c = row[0];
                row.iter().enumerate().map(|(k, v)| if k == 0 { *v } else { 0.6 * c + 0.8 * v }).collect()
            })
            .collect();
        let prior_mean: Vec<f64> = (0..d).map(|k| 0.5 * k as f64 - 0.5).collect();
        let prior_sd: Vec<f64> = (0..d).map(|k| 1.0 + 0.5 * k as f64).collect();
        let truth: Vec<f64> = prior_mean.iter().zip(&prior_sd).map(|(m, s)| m + 0.7 * s).collect();
        let y = a
            .iter()
            .map(|row| {
                let e: f64 = StandardNormal.sample(&mut rng);
                row.iter().zip(&truth).map(|(a, t)| a * t).sum::<f64>() + sigma * e
            })
            .collect();
        LinearGaussian { a, y, sigma, prior_mean, prior_sd, fail_above: None }
    }

    pub fn dim(&self) -> usize {
        self.prior_mean.len()
    }

    pub fn posterior(&self) -> Posterior {
        Posterior::new(Box::new(self.prior()), Box::new(self.clone())).unwrap()
    }

    /// The prior θ_k ~ N(μ_k, s_k²).
    pub fn prior(&self) -> ProductPrior {
        ProductPrior::new(
            self.prior_mean
                .iter()
                .zip(&self.prior_sd)
                .enumerate()
                .map(|(k, (m, s))| (format!("t{k}"), Univariate::Normal { mean: *m, sd: *s }))
                .collect(),
        )
        .unwrap()
    }

    /// Analytic ln Z: y ~ N(A μ, σ² I + A S Aᵀ).
    pub fn ln_evidence(&self) -> f64 {
        let m = self.y.len();
        let d = self.dim();
        let cov: Vec<Vec<f64>> = (0..m)
            .map(|i| {
                (0..m)
                    .map(|j| {
                        let s: f64 = (0..d).map(|k| self.a[i][k] * self.a[j][k] * self.prior_sd[k].powi(2)).sum();
                        s + if i == j { self.sigma * self.sigma } else { 0.0 }
                    })
                    .collect()
            })
            .collect();
        let r: Vec<f64> =
            (0..m).map(|i| self.y[i] - (0..d).map(|k| self.a[i][k] * self.prior_mean[k]).sum::<f64>()).collect();
        let (sol, ln_det) = spd_solve(&cov, std::slice::from_ref(&r));
        let quad: f64 = sol[0].iter().zip(&r).map(|(a, b)| a * b).sum();
        -0.5 * (quad + ln_det + m as f64 * (2.0 * std::f64::consts::PI).ln())
    }

    /// Analytic posterior mean and covariance (rows).
    pub fn posterior_moments(&self) -> (Vec<f64>, Vec<Vec<f64>>) {
        let d = self.dim();
        let s2 = self.sigma * self.sigma;
        let prec: Vec<Vec<f64>> = (0..d)
            .map(|i| {
                (0..d)
                    .map(|j| {
                        let s: f64 = self.a.iter().map(|row| row[i] * row[j]).sum::<f64>() / s2;
                        s + if i == j { 1.0 / self.prior_sd[i].powi(2) } else { 0.0 }
                    })
                    .collect()
            })
            .collect();
        let b: Vec<f64> = (0..d)
            .map(|i| {
                self.prior_mean[i] / self.prior_sd[i].powi(2)
                    + self.a.iter().zip(&self.y).map(|(row, y)| row[i] * y).sum::<f64>() / s2
            })
            .collect();
        let eye: Vec<Vec<f64>> = (0..d).map(|i| (0..d).map(|j| if i == j { 1.0 } else { 0.0 }).collect()).collect();
        let mut cols = vec![b];
        cols.extend(eye);
        let (sol, _) = spd_solve(&prec, &cols);
        (sol[0].clone(), sol[1..].to_vec())
    }
}

/// Sample mean and covariance (rows).
pub fn moments(samples: &[Vec<f64>]) -> (Vec<f64>, Vec<Vec<f64>>) {
    let (mean, cov) = pisces_samplers::linalg::mean_cov(samples);
    let d = mean.len();
    (mean, cov.chunks(d).map(<[f64]>::to_vec).collect())
}

/// Exact posterior draws of a linear-Gaussian problem, as a SampleSet (evaluates ln L).
pub fn exact_posterior(p: &LinearGaussian, post: &Posterior, n: usize, seed: u64) -> pisces_samplers::SampleSet {
    let (m, c) = p.posterior_moments();
    let d = m.len();
    let chol = pisces_samplers::linalg::Cholesky::new_regularised(&c.concat(), d, 1.0);
    assert_eq!(chol.jitter, 0.0, "the exact posterior covariance is positive definite");
    let mut rng = pisces_core::rng::stream(seed, 77, 0);
    let samples: Vec<Vec<f64>> = (0..n).map(|_| chol.sample(&m, &mut rng)).collect();
    let ln_likelihood = samples.iter().map(|s| post.ln_likelihood(s)).collect();
    let ln_prior = samples.iter().map(|s| post.ln_prior(s)).collect();
    pisces_samplers::SampleSet { samples, ln_likelihood, ln_prior }
}
