//! `banana`: a twisted ("Rosenbrock-like") Gaussian target in two coordinates,
//!
//! L(θ) = N(θ₁; 0, a²) · N(θ₂ − b(θ₁² − a²); 0, c²).
//!
//! L is a normalised density on ℝ² (substitute u = θ₂ − b(θ₁² − a²), Jacobian 1), with
//! E θ₁ = E θ₂ = 0, Var θ₁ = a², Var θ₂ = c² + 2a⁴b², Cov(θ₁, θ₂) = b E[θ₁³] = 0,
//! although θ₂ depends strongly on θ₁ (E[θ₂ | θ₁] = b(θ₁² − a²)).
//!
//! ```toml
//! [target]
//! type = "banana"
//! a = 1.0          # sd of θ₁ (default 1)
//! b = 1.0          # twist (default 1; 0 gives an uncorrelated Gaussian)
//! c = 1.0          # sd of θ₂ about the curve (default 1)
//! names = ["x", "y"]   # optional; default theta1, theta2
//! ```
//!
//! Under a uniform box prior, [`Banana::analytic_box`] gives the evidence and moments of the
//! truncated posterior: the θ₂ integral is a truncated normal (closed form) and the θ₁
//! integral is done by composite Simpson quadrature on 40 000 intervals (error far below
//! 1e-10 for these smooth integrands).

use super::{Analytic, default_names, ln_normal, param_names, truncated_normal};
use pisces_core::{BuildContext, Likelihood, ModelError, TargetConfig};
use serde::{Deserialize, Serialize};

fn one() -> f64 {
    1.0
}

/// The `[target]` table of `type = "banana"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BananaConfig {
    /// Standard deviation of θ₁.
    #[serde(default = "one")]
    pub a: f64,
    /// Twist: θ₂ follows b(θ₁² − a²).
    #[serde(default = "one")]
    pub b: f64,
    /// Standard deviation of θ₂ about the curve.
    #[serde(default = "one")]
    pub c: f64,
    /// Parameter names (default theta1, theta2).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub names: Option<Vec<String>>,
}

/// The banana likelihood.
#[derive(Debug, Clone, PartialEq)]
pub struct Banana {
    names: Vec<String>,
    a: f64,
    b: f64,
    c: f64,
}

impl BananaConfig {
    /// Validate and build the concrete likelihood.
    pub fn build_banana(&self) -> Result<Banana, ModelError> {
        for (field, v) in [("a", self.a), ("c", self.c)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(ModelError::config(field, format!("must be finite and > 0, got {v}")));
            }
        }
        if !self.b.is_finite() {
            return Err(ModelError::config("b", format!("must be finite, got {}", self.b)));
        }
        let names = param_names("names", self.names.as_ref(), 2, default_names("theta", 2))?;
        Ok(Banana { names, a: self.a, b: self.b, c: self.c })
    }
}

#[typetag::serde(name = "banana")]
impl TargetConfig for BananaConfig {
    fn build(&self, _ctx: &BuildContext) -> Result<Box<dyn Likelihood>, ModelError> {
        Ok(Box::new(self.build_banana()?))
    }
}

impl Banana {
    /// Mean and covariance of L itself (no truncation): (0, 0), diag(a², c² + 2a⁴b²).
    pub fn moments(&self) -> (Vec<f64>, Vec<Vec<f64>>) {
        let (a, b, c) = (self.a, self.b, self.c);
        (vec![0.0, 0.0], vec![vec![a * a, 0.0], vec![0.0, c * c + 2.0 * a.powi(4) * b * b]])
    }

    /// Exact posterior under uniform priors on `[lo[i], hi[i]]` (see the module docs).
    pub fn analytic_box(&self, lo: &[f64], hi: &[f64]) -> Result<Analytic, ModelError> {
        if lo.len() != 2 || hi.len() != 2 {
            return Err(ModelError::config("prior", "the banana has two coordinates"));
        }
        let (a, b, c) = (self.a, self.b, self.c);
        // Beyond 14 a the θ₁ factor is below e^-98 relative to its peak.
        let (x0, x1) = (lo[0].max(-14.0 * a), hi[0].min(14.0 * a));
        if x0 >= x1 {
            return Err(ModelError::config("prior", "the prior box holds no likelihood mass"));
        }
        let n = 40_000usize;
        let h = (x1 - x0) / n as f64;
        // Sums of w·[1, θ₁, θ₁², θ₂, θ₂², θ₁θ₂].
        let mut s = [0.0f64; 6];
        for i in 0..=n {
            let x = x0 + i as f64 * h;
            let wq = if i == 0 || i == n {
                1.0
            } else if i % 2 == 1 {
                4.0
            } else {
                2.0
            };
            let (m2, e2, v2) = truncated_normal(b * (x * x - a * a), c, lo[1], hi[1]);
            let w = wq * ln_normal(x, 0.0, a).exp() * m2;
            s[0] += w;
            s[1] += w * x;
            s[2] += w * x * x;
            s[3] += w * e2;
            s[4] += w * (v2 + e2 * e2);
            s[5] += w * x * e2;
        }
        let z = s[0] * h / 3.0;
        if !(z > 0.0) {
            return Err(ModelError::config("prior", "the prior box holds no likelihood mass"));
        }
        let e: Vec<f64> = s.iter().map(|v| v / s[0]).collect();
        let mean = vec![e[1], e[3]];
        let cov = vec![vec![e[2] - e[1] * e[1], e[5] - e[1] * e[3]], vec![e[5] - e[1] * e[3], e[4] - e[3] * e[3]]];
        let ln_volume = (hi[0] - lo[0]).ln() + (hi[1] - lo[1]).ln();
        Ok(Analytic { names: self.names.clone(), mean, cov, log_evidence: z.ln() - ln_volume, modes: None })
    }
}

impl Likelihood for Banana {
    fn param_names(&self) -> Vec<String> {
        self.names.clone()
    }
    fn ln_likelihood(&self, theta: &[f64]) -> Result<f64, ModelError> {
        let &[x, y] = theta else {
            return Err(ModelError::Dimension { expected: 2, got: theta.len() });
        };
        Ok(ln_normal(x, 0.0, self.a) + ln_normal(y - self.b * (x * x - self.a * self.a), 0.0, self.c))
    }
}

/// The exact reference for a `[target] type = "banana"` table with uniform priors.
pub fn analytic_from_config(table: &toml::Table) -> Result<Analytic, ModelError> {
    let banana = super::section::<BananaConfig>(table, "target")?.build_banana()?;
    let (lo, hi) = super::uniform_box(table, &banana.names)?;
    banana.analytic_box(&lo, &hi)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn banana(a: f64, b: f64, c: f64) -> Banana {
        BananaConfig { a, b, c, names: None }.build_banana().unwrap()
    }

    /// A box holding all the mass reproduces the closed-form moments and Z = 1/volume.
    #[test]
    fn wide_box_gives_untruncated_moments() {
        let bn = banana(1.2, 0.8, 0.7);
        let (lo, hi) = ([-15.0, -20.0], [15.0, 150.0]);
        let an = bn.analytic_box(&lo, &hi).unwrap();
        let (m, c) = bn.moments();
        assert!((an.log_evidence + (30.0f64 * 170.0).ln()).abs() < 1e-10, "{}", an.log_evidence);
        for i in 0..2 {
            assert!((an.mean[i] - m[i]).abs() < 1e-9, "mean {i}: {}", an.mean[i]);
            for j in 0..2 {
                assert!((an.cov[i][j] - c[i][j]).abs() < 1e-8, "cov {i}{j}: {} vs {}", an.cov[i][j], c[i][j]);
            }
        }
    }

    /// A truncating box against brute-force midpoint quadrature of L in both coordinates.
    #[test]
    fn truncated_box_matches_quadrature() {
        let bn = banana(1.0, 1.5, 1.0);
        let (lo, hi) = ([-2.5, -3.0], [3.0, 4.0]);
        let an = bn.analytic_box(&lo, &hi).unwrap();
        let n = 1500;
        let h = [(hi[0] - lo[0]) / n as f64, (hi[1] - lo[1]) / n as f64];
        let mut s = [0.0f64; 6];
        for i in 0..n {
            for j in 0..n {
                let (x, y) = (lo[0] + (i as f64 + 0.5) * h[0], lo[1] + (j as f64 + 0.5) * h[1]);
                let w = bn.ln_likelihood(&[x, y]).unwrap().exp() * h[0] * h[1];
                for (k, f) in [1.0, x, x * x, y, y * y, x * y].into_iter().enumerate() {
                    s[k] += w * f;
                }
            }
        }
        let vol = (hi[0] - lo[0]) * (hi[1] - lo[1]);
        assert!((an.log_evidence - (s[0] / vol).ln()).abs() < 1e-5, "{} vs {}", an.log_evidence, (s[0] / vol).ln());
        let e: Vec<f64> = s.iter().map(|v| v / s[0]).collect();
        assert!((an.mean[0] - e[1]).abs() < 1e-5 && (an.mean[1] - e[3]).abs() < 1e-5, "{:?} vs {e:?}", an.mean);
        assert!((an.cov[0][0] - (e[2] - e[1] * e[1])).abs() < 1e-5);
        assert!((an.cov[1][1] - (e[4] - e[3] * e[3])).abs() < 1e-5);
        assert!((an.cov[0][1] - (e[5] - e[1] * e[3])).abs() < 1e-5);
    }

    #[test]
    fn config_errors_name_the_field() {
        assert!(
            BananaConfig { a: 0.0, b: 1.0, c: 1.0, names: None }
                .build_banana()
                .unwrap_err()
                .to_string()
                .contains("`a`")
        );
        assert!(
            BananaConfig { a: 1.0, b: f64::NAN, c: 1.0, names: None }
                .build_banana()
                .unwrap_err()
                .to_string()
                .contains("`b`")
        );
        let e = BananaConfig { a: 1.0, b: 1.0, c: 1.0, names: Some(vec!["x".into()]) }
            .build_banana()
            .unwrap_err()
            .to_string();
        assert!(e.contains("`names`"), "{e}");
        assert!(matches!(banana(1.0, 1.0, 1.0).ln_likelihood(&[1.0]), Err(ModelError::Dimension { .. })));
    }
}
