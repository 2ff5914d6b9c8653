//! Multivariate normal densities (Cholesky factor of the covariance) and mixtures of them.

use crate::math::log_sum_exp;
use crate::rng::Stream;
use rand::RngExt;
use rand_distr::Distribution;

const LN_2PI: f64 = 1.837_877_066_409_345_5;

/// A multivariate normal: `mean`, the lower Cholesky factor `chol` (row-major, n × n) of its
/// covariance, and the log of its normalising constant.
#[derive(Debug, Clone)]
pub(in crate::prior) struct Mvn {
    mean: Vec<f64>,
    chol: Vec<f64>,
    ln_norm: f64,
}

impl Mvn {
    /// The normal of `mean` and `cov` (symmetric, finite, of matching sizes); refused
    /// unless `cov` is positive definite, with its smallest eigenvalue in the message.
    pub fn new(mean: Vec<f64>, cov: &[Vec<f64>]) -> Result<Self, String> {
        let n = mean.len();
        let m = faer::Mat::<f64>::from_fn(n, n, |i, j| cov[i][j]);
        let smallest = m.self_adjoint_eigenvalues(faer::Side::Lower).ok().and_then(|e| e.first().copied());
        let refuse = || {
            let e = smallest.map_or("not computable".to_string(), |e| round(e).to_string());
            format!("covariance is not positive definite: its smallest eigenvalue is {e}")
        };
        if !smallest.is_some_and(|e| e > 0.0) {
            return Err(refuse());
        }
        let llt = m.llt(faer::Side::Lower).map_err(|_| refuse())?;
        let l = llt.L();
        let chol: Vec<f64> = (0..n * n).map(|k| if k % n <= k / n { l[(k / n, k % n)] } else { 0.0 }).collect();
        let ln_det_half: f64 = (0..n).map(|i| chol[i * n + i].ln()).sum();
        Ok(Mvn { mean, chol, ln_norm: -0.5 * n as f64 * LN_2PI - ln_det_half })
    }

    /// Normalised log-density; −∞ at a non-finite point.
    pub fn ln_pdf(&self, x: &[f64]) -> f64 {
        if !x.iter().all(|v| v.is_finite()) {
            return f64::NEG_INFINITY;
        }
        let n = self.mean.len();
        let mut z = vec![0.0; n];
        for i in 0..n {
            let s: f64 = (0..i).map(|j| self.chol[i * n + j] * z[j]).sum();
            z[i] = (x[i] - self.mean[i] - s) / self.chol[i * n + i];
        }
        let q: f64 = z.iter().map(|v| v * v).sum();
        if q.is_finite() { self.ln_norm - 0.5 * q } else { f64::NEG_INFINITY }
    }

    /// mean + L z, z standard normal (n draws from `rng`, in order).
    pub fn sample(&self, rng: &mut Stream) -> Vec<f64> {
        let n = self.mean.len();
        let z: Vec<f64> = (0..n).map(|_| rand_distr::StandardNormal.sample(rng)).collect();
        (0..n).map(|i| self.mean[i] + (0..=i).map(|j| self.chol[i * n + j] * z[j]).sum::<f64>()).collect()
    }
}

/// `v` to 12 significant digits, for messages (-0.49999999999999994 reads -0.5).
fn round(v: f64) -> f64 {
    format!("{v:.11e}").parse().unwrap_or(v)
}

/// A mixture of multivariate normals with weights summing to one.
#[derive(Debug, Clone)]
pub(in crate::prior) struct Mixture {
    weights: Vec<f64>,
    components: Vec<Mvn>,
}

impl Mixture {
    /// The mixture of `components` with `weights` (non-negative, summing to one).
    pub fn new(weights: Vec<f64>, components: Vec<Mvn>) -> Self {
        Mixture { weights, components }
    }

    /// Normalised log-density (log-sum-exp over the components).
    pub fn ln_pdf(&self, x: &[f64]) -> f64 {
        let terms: Vec<f64> = self.weights.iter().zip(&self.components).map(|(w, c)| w.ln() + c.ln_pdf(x)).collect();
        log_sum_exp(&terms)
    }

    /// A component picked by weight (one uniform from `rng`), then its draw.
    pub fn sample(&self, rng: &mut Stream) -> Vec<f64> {
        let u: f64 = rng.random();
        let mut acc = 0.0;
        let k = self.weights.iter().position(|w| {
            acc += w;
            u < acc
        });
        self.components[k.unwrap_or(self.components.len() - 1)].sample(rng)
    }
}

/// The normal of a `multivariate_normal` table, or why it is refused.
pub(super) fn from_table(params: &[String], mean: &[f64], cov: &[Vec<f64>]) -> Result<Mvn, String> {
    check_sizes(params, mean, cov)?;
    check_finite(params, mean, cov)?;
    check_symmetric(params, cov)?;
    let sym: Vec<Vec<f64>> =
        (0..cov.len()).map(|i| (0..cov.len()).map(|j| 0.5 * (cov[i][j] + cov[j][i])).collect()).collect();
    Mvn::new(mean.to_vec(), &sym)
}

fn check_sizes(params: &[String], mean: &[f64], cov: &[Vec<f64>]) -> Result<(), String> {
    let n = params.len();
    if n == 0 {
        return Err("`parameters` lists no parameter".into());
    }
    if mean.len() != n {
        return Err(format!("`mean` has {} entries for the {n} parameters {}", mean.len(), params.join(", ")));
    }
    if cov.len() != n {
        return Err(format!("`covariance` has {} rows for the {n} parameters {}", cov.len(), params.join(", ")));
    }
    match cov.iter().position(|r| r.len() != n) {
        Some(i) => Err(format!("`covariance` row {} (`{}`) has {} entries, not {n}", i + 1, params[i], cov[i].len())),
        None => Ok(()),
    }
}

fn check_finite(params: &[String], mean: &[f64], cov: &[Vec<f64>]) -> Result<(), String> {
    if let Some(i) = mean.iter().position(|v| !v.is_finite()) {
        return Err(format!("the mean of `{}` is not finite: {}", params[i], mean[i]));
    }
    for (i, row) in cov.iter().enumerate() {
        if let Some(j) = row.iter().position(|v| !v.is_finite()) {
            return Err(format!("covariance entry ({}, {}) is not finite: {}", params[i], params[j], row[j]));
        }
        if !(mean[i].abs() + 10.0 * row[i].abs().sqrt()).is_finite() {
            return Err(format!("`{}`: mean ± 10 sd overflows a 64-bit float", params[i]));
        }
    }
    Ok(())
}

/// Symmetric to a relative tolerance of 1e-10 of the largest |entry|.
fn check_symmetric(params: &[String], cov: &[Vec<f64>]) -> Result<(), String> {
    let tol = 1e-10 * cov.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs()));
    for i in 0..cov.len() {
        if let Some(j) = (0..i).find(|&j| (cov[i][j] - cov[j][i]).abs() > tol) {
            let (a, b) = (&params[j], &params[i]);
            return Err(format!(
                "covariance is not symmetric: entry ({a}, {b}) = {} but ({b}, {a}) = {}",
                cov[j][i], cov[i][j]
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::super::tests::normal2;
    use super::*;
    use crate::rng::stream;

    const M: [f64; 2] = [1.0, -2.0];
    const C: [[f64; 2]; 2] = [[4.0, 1.2], [1.2, 1.0]];

    fn mvn() -> Mvn {
        let names = ["a".to_string(), "b".to_string()];
        from_table(&names, &M, &[C[0].to_vec(), C[1].to_vec()]).unwrap()
    }

    #[test]
    fn ln_pdf_is_the_closed_form() {
        let m = mvn();
        for x in [[1.0, -2.0], [0.0, 0.0], [5.0, -3.5], [-3.0, 1.0]] {
            let want = normal2(x, M, C);
            assert!((m.ln_pdf(&x) - want).abs() < 1e-12, "{x:?}: {} vs {want}", m.ln_pdf(&x));
        }
        assert_eq!(m.ln_pdf(&[f64::NAN, 0.0]), f64::NEG_INFINITY);
    }

    /// Midpoint rule over ±10 sd in each coordinate (800 × 800 cells).
    #[test]
    fn density_is_normalised() {
        let m = mvn();
        let (n, h0, h1) = (800, 40.0 / 800.0, 20.0 / 800.0);
        let mut total = 0.0;
        for i in 0..n {
            for j in 0..n {
                let x = [M[0] - 20.0 + (i as f64 + 0.5) * h0, M[1] - 10.0 + (j as f64 + 0.5) * h1];
                total += m.ln_pdf(&x).exp() * h0 * h1;
            }
        }
        assert!((total - 1.0).abs() < 1e-6, "{total}");
    }

    /// 40 000 draws: the mean within 4 se (se = sqrt(C_ii / n)), each covariance entry within
    /// 4 se (se = sqrt((C_ii C_jj + C_ij²) / n), the normal's); the same seed, the same draws.
    #[test]
    fn draws_have_the_mean_and_covariance() {
        let m = mvn();
        let n = 40_000;
        let mut rng = stream(21, 0, 0);
        let xs: Vec<Vec<f64>> = (0..n).map(|_| m.sample(&mut rng)).collect();
        let nf = n as f64;
        let mean: Vec<f64> = (0..2).map(|i| xs.iter().map(|x| x[i]).sum::<f64>() / nf).collect();
        for i in 0..2 {
            assert!((mean[i] - M[i]).abs() < 4.0 * (C[i][i] / nf).sqrt(), "mean {i}: {}", mean[i]);
            for j in 0..2 {
                let c = xs.iter().map(|x| (x[i] - mean[i]) * (x[j] - mean[j])).sum::<f64>() / (nf - 1.0);
                let se = ((C[i][i] * C[j][j] + C[i][j] * C[i][j]) / nf).sqrt();
                assert!((c - C[i][j]).abs() < 4.0 * se, "cov {i}{j}: {c} vs {}", C[i][j]);
            }
        }
        let again: Vec<Vec<f64>> = (0..5).map(|_| 0).scan(stream(21, 0, 0), |r, _| Some(m.sample(r))).collect();
        assert_eq!(again, xs[..5]);
        assert_ne!(m.sample(&mut stream(22, 0, 0)), xs[0]);
    }
}
