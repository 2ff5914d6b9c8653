//! A linear-Gaussian problem built in code, of any dimension, with its exact answers.

use crate::Reference;
use pisces_core::{Likelihood, ModelError, Posterior, ProductPrior, Univariate};
use pisces_models::toy::linear_gaussian::{GaussianPosterior, analytic_posterior};
use pisces_samplers::SampleSet;
use rand_distr::{Distribution, StandardNormal};

/// y = A θ + ε, ε ~ N(0, σ² I); prior θ_k ~ N(μ_k, s_k²); parameters `t0, t1, …`.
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

impl LinearGaussian {
    /// A problem in `d` dimensions with `m` observations, a correlated design, data drawn
    /// from θ* = prior mean + 0.7 prior sd (seeded).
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

    /// The posterior: normal priors times this likelihood.
    pub fn posterior(&self) -> Posterior {
        Posterior::new(Box::new(self.prior()), Box::new(self.clone()))
            .expect("prior and likelihood name the same parameters")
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
        .expect("normal priors with sd > 0")
    }

    /// The exact posterior and evidence (`pisces_models::toy::linear_gaussian::analytic_posterior`).
    fn exact(&self) -> GaussianPosterior {
        let sigma = vec![self.sigma; self.y.len()];
        analytic_posterior(&self.a, &sigma, &self.y, &self.prior_mean, &self.prior_sd)
            .unwrap_or_else(|e| panic!("linear-Gaussian problem: {e}"))
    }

    /// Exact ln Z: y ~ N(A μ, σ² I + A S Aᵀ).
    pub fn ln_evidence(&self) -> f64 {
        self.exact().log_evidence
    }

    /// Exact posterior mean and covariance (rows).
    pub fn posterior_moments(&self) -> (Vec<f64>, Vec<Vec<f64>>) {
        let e = self.exact();
        (e.mean, e.cov)
    }

    /// The exact answer as a harness [`Reference`].
    pub fn reference(&self) -> Reference {
        let e = self.exact();
        Reference {
            names: self.param_names(),
            mean: e.mean,
            cov: e.cov,
            log_evidence: Some(e.log_evidence),
            modes: None,
        }
    }
}

/// Sample mean and covariance (rows, divisor n − 1).
pub fn moments(samples: &[Vec<f64>]) -> (Vec<f64>, Vec<Vec<f64>>) {
    let (mean, cov) = pisces_samplers::linalg::mean_cov(samples);
    let d = mean.len();
    (mean, cov.chunks(d).map(<[f64]>::to_vec).collect())
}

/// `n` exact, independent posterior draws of a linear-Gaussian problem (seeded), with
/// their ln L and ln π from `post`.
pub fn exact_posterior(p: &LinearGaussian, post: &Posterior, n: usize, seed: u64) -> SampleSet {
    let (m, c) = p.posterior_moments();
    let d = m.len();
    let chol = pisces_samplers::linalg::Cholesky::new_regularised(&c.concat(), d, 1.0);
    assert_eq!(chol.jitter, 0.0, "the exact posterior covariance is positive definite");
    let mut rng = pisces_core::rng::stream(seed, 77, 0);
    let samples: Vec<Vec<f64>> = (0..n).map(|_| chol.sample(&m, &mut rng)).collect();
    let ln_likelihood = samples.iter().map(|s| post.ln_likelihood(s)).collect();
    let ln_prior = samples.iter().map(|s| post.ln_prior(s)).collect();
    SampleSet { samples, ln_likelihood, ln_prior }
}
