//! `gaussian_mixture`: an analytic multimodal target,
//! L(θ) = Σₖ wₖ N(θ; μₖ, diag(sₖ²)) (weights normalised to sum to one).
//!
//! ```toml
//! [target]
//! type = "gaussian_mixture"
//! weights = [0.3, 0.7]
//! means = [[-4.0, 0.0], [4.0, 1.0]]
//! sds = [1.0, [0.6, 1.2]]      # per component: one sd for every coordinate, or one per coordinate
//! names = ["x", "y"]           # optional; default theta1, theta2, …
//! ```
//!
//! Under a uniform box prior the posterior is a mixture of truncated normals, so its
//! evidence, moments and the mass of each mode are exact ([`GaussianMixture::analytic_box`]).

use super::{
    Analytic, ModeWeights, check_finite, default_names, ln_normal, normal_mass, param_names, truncated_normal,
};
use pisces_core::{BuildContext, Likelihood, ModelError, TargetConfig};
use serde::{Deserialize, Serialize};

/// Standard deviations of one component: isotropic or per coordinate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Sds {
    Isotropic(f64),
    Diagonal(Vec<f64>),
}

/// The `[target]` table of `type = "gaussian_mixture"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GaussianMixtureConfig {
    /// Component weights (positive; normalised to sum to one).
    pub weights: Vec<f64>,
    /// Component means, one vector per component.
    pub means: Vec<Vec<f64>>,
    /// Component standard deviations, one entry per component.
    pub sds: Vec<Sds>,
    /// Parameter names (default theta1, theta2, …).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub names: Option<Vec<String>>,
}

/// The mixture likelihood.
#[derive(Debug, Clone, PartialEq)]
pub struct GaussianMixture {
    names: Vec<String>,
    /// Normalised weights.
    weights: Vec<f64>,
    means: Vec<Vec<f64>>,
    sds: Vec<Vec<f64>>,
}

impl GaussianMixtureConfig {
    /// Validate and build the concrete likelihood.
    pub fn build_mixture(&self) -> Result<GaussianMixture, ModelError> {
        let k = self.weights.len();
        if k == 0 {
            return Err(ModelError::config("weights", "no components"));
        }
        if let Some(i) = self.weights.iter().position(|w| !(w.is_finite() && *w > 0.0)) {
            return Err(ModelError::config(
                "weights",
                format!("weight {} is {} (must be finite and > 0)", i + 1, self.weights[i]),
            ));
        }
        let total: f64 = self.weights.iter().sum();
        if !total.is_finite() {
            return Err(ModelError::config("weights", format!("the weights sum to {total}; scale them down")));
        }
        if self.means.len() != k {
            return Err(ModelError::config("means", format!("{} means for {k} weights", self.means.len())));
        }
        if self.sds.len() != k {
            return Err(ModelError::config("sds", format!("{} sds entries for {k} weights", self.sds.len())));
        }
        let d = self.means[0].len();
        if d == 0 {
            return Err(ModelError::config("means", "mean 1 is empty: the target needs at least one coordinate"));
        }
        for (i, m) in self.means.iter().enumerate() {
            if m.len() != d {
                return Err(ModelError::config(
                    "means",
                    format!("mean {} has {} coordinates, mean 1 has {d}", i + 1, m.len()),
                ));
            }
            check_finite("means", m, |j| format!("mean {} coordinate {}", i + 1, j + 1))?;
        }
        let mut sds = Vec::with_capacity(k);
        for (i, s) in self.sds.iter().enumerate() {
            let v = match s {
                Sds::Isotropic(v) => vec![*v; d],
                Sds::Diagonal(v) if v.len() == d => v.clone(),
                Sds::Diagonal(v) => {
                    return Err(ModelError::config(
                        "sds",
                        format!("entry {} has {} values, the means have {d} coordinates", i + 1, v.len()),
                    ));
                }
            };
            if let Some(j) = v.iter().position(|s| !(s.is_finite() && *s > 0.0)) {
                return Err(ModelError::config(
                    "sds",
                    format!("entry {} value {} is {} (must be finite and > 0)", i + 1, j + 1, v[j]),
                ));
            }
            sds.push(v);
        }
        let names = param_names("names", self.names.as_ref(), d, default_names("theta", d))?;
        let total: f64 = self.weights.iter().sum();
        Ok(GaussianMixture {
            names,
            weights: self.weights.iter().map(|w| w / total).collect(),
            means: self.means.clone(),
            sds,
        })
    }
}

#[typetag::serde(name = "gaussian_mixture")]
impl TargetConfig for GaussianMixtureConfig {
    fn build(&self, _ctx: &BuildContext) -> Result<Box<dyn Likelihood>, ModelError> {
        Ok(Box::new(self.build_mixture()?))
    }
}

impl GaussianMixture {
    /// Number of coordinates.
    pub fn dim(&self) -> usize {
        self.names.len()
    }

    /// ln of component k's density at θ, including its weight.
    fn ln_component(&self, k: usize, theta: &[f64]) -> f64 {
        self.weights[k].ln()
            + theta.iter().zip(&self.means[k]).zip(&self.sds[k]).map(|((x, m), s)| ln_normal(*x, *m, *s)).sum::<f64>()
    }

    /// The exact posterior under independent uniform priors on `[lo[i], hi[i]]`.
    ///
    /// Component k keeps mass Mₖ = Πᵢ [Φ((hiᵢ − μₖᵢ)/sₖᵢ) − Φ((loᵢ − μₖᵢ)/sₖᵢ)] inside the box,
    /// so Z = Σₖ wₖ Mₖ / Πᵢ(hiᵢ − loᵢ) and the posterior is the mixture of the truncated
    /// components with weights πₖ ∝ wₖ Mₖ. Modes: bins of the coordinate along which the
    /// component means spread most, cut half-way between consecutive distinct means; the
    /// mass of each bin is exact (not a nearest-mode approximation).
    pub fn analytic_box(&self, lo: &[f64], hi: &[f64]) -> Result<Analytic, ModelError> {
        let d = self.dim();
        if lo.len() != d || hi.len() != d {
            return Err(ModelError::config(
                "prior",
                format!("the box has {} / {} bounds for {d} coordinates", lo.len(), hi.len()),
            ));
        }
        let kk = self.weights.len();
        // Per component and coordinate: (mass, mean, var) of the truncated normal.
        let tn: Vec<Vec<(f64, f64, f64)>> = (0..kk)
            .map(|k| (0..d).map(|i| truncated_normal(self.means[k][i], self.sds[k][i], lo[i], hi[i])).collect())
            .collect();
        let ln_mass: Vec<f64> =
            (0..kk).map(|k| self.weights[k].ln() + tn[k].iter().map(|t| t.0.ln()).sum::<f64>()).collect();
        let top = ln_mass.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        if !top.is_finite() {
            return Err(ModelError::config("prior", "the prior box holds no likelihood mass"));
        }
        let rel: Vec<f64> = ln_mass.iter().map(|l| (l - top).exp()).collect();
        let sum: f64 = rel.iter().sum();
        let post_w: Vec<f64> = rel.iter().map(|r| r / sum).collect();
        let ln_volume: f64 = lo.iter().zip(hi).map(|(a, b)| (b - a).ln()).sum();
        let log_evidence = top + sum.ln() - ln_volume;

        let mean: Vec<f64> = (0..d).map(|i| (0..kk).map(|k| post_w[k] * tn[k][i].1).sum()).collect();
        let cov = (0..d)
            .map(|i| {
                (0..d)
                    .map(|j| {
                        let second: f64 = (0..kk)
                            .map(|k| post_w[k] * (tn[k][i].1 * tn[k][j].1 + if i == j { tn[k][i].2 } else { 0.0 }))
                            .sum();
                        second - mean[i] * mean[j]
                    })
                    .collect()
            })
            .collect();

        let spread = |i: usize| {
            let v = self.means.iter().map(|m| m[i]);
            v.clone().fold(f64::NEG_INFINITY, f64::max) - v.fold(f64::INFINITY, f64::min)
        };
        let axis = (0..d).max_by(|&a, &b| spread(a).total_cmp(&spread(b))).unwrap_or(0);
        let modes = if kk > 1 && spread(axis) > 0.0 {
            let mut centres: Vec<f64> = self.means.iter().map(|m| m[axis]).collect();
            centres.sort_by(f64::total_cmp);
            centres.dedup();
            let cuts: Vec<f64> = centres.windows(2).map(|w| 0.5 * (w[0] + w[1])).collect();
            let mut edges = vec![lo[axis]];
            edges.extend(cuts.iter().map(|c| c.clamp(lo[axis], hi[axis])));
            edges.push(hi[axis]);
            let weights = edges
                .windows(2)
                .map(|e| {
                    (0..kk)
                        .filter(|&k| post_w[k] > 0.0)
                        .map(|k| {
                            let (m, s) = (self.means[k][axis], self.sds[k][axis]);
                            post_w[k] * normal_mass((e[0] - m) / s, (e[1] - m) / s) / tn[k][axis].0
                        })
                        .sum()
                })
                .collect();
            Some(ModeWeights { axis, cuts, weights })
        } else {
            None
        };
        Ok(Analytic { names: self.names.clone(), mean, cov, log_evidence, modes })
    }
}

impl Likelihood for GaussianMixture {
    fn param_names(&self) -> Vec<String> {
        self.names.clone()
    }
    fn ln_likelihood(&self, theta: &[f64]) -> Result<f64, ModelError> {
        if theta.len() != self.dim() {
            return Err(ModelError::Dimension { expected: self.dim(), got: theta.len() });
        }
        let terms: Vec<f64> = (0..self.weights.len()).map(|k| self.ln_component(k, theta)).collect();
        Ok(pisces_core::math::log_sum_exp(&terms))
    }
}

/// The exact reference for a `[target] type = "gaussian_mixture"` table with uniform priors.
pub fn analytic_from_config(table: &toml::Table) -> Result<Analytic, ModelError> {
    let mix = super::section::<GaussianMixtureConfig>(table, "target")?.build_mixture()?;
    let (lo, hi) = super::uniform_box(table, &mix.names)?;
    mix.analytic_box(&lo, &hi)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn two_d() -> GaussianMixture {
        GaussianMixtureConfig {
            weights: vec![3.0, 7.0],
            means: vec![vec![-3.0, 0.0], vec![2.5, 1.0]],
            sds: vec![Sds::Isotropic(1.0), Sds::Diagonal(vec![0.6, 1.3])],
            names: None,
        }
        .build_mixture()
        .unwrap()
    }

    /// Evidence, moments and mode weights against midpoint quadrature of L over the box,
    /// with a box that truncates both components noticeably.
    #[test]
    fn analytic_box_matches_quadrature() {
        let mix = two_d();
        let (lo, hi) = (vec![-4.5, -2.0], vec![3.0, 3.5]);
        let a = mix.analytic_box(&lo, &hi).unwrap();
        let n = 1200;
        let h = [(hi[0] - lo[0]) / n as f64, (hi[1] - lo[1]) / n as f64];
        let (mut z, mut s1, mut s2, mut left) = (0.0, [0.0; 2], [[0.0; 2]; 2], 0.0);
        let cut = a.modes.as_ref().unwrap().cuts[0];
        for i in 0..n {
            for j in 0..n {
                let t = [lo[0] + (i as f64 + 0.5) * h[0], lo[1] + (j as f64 + 0.5) * h[1]];
                let w = mix.ln_likelihood(&t).unwrap().exp() * h[0] * h[1];
                z += w;
                if t[0] < cut {
                    left += w;
                }
                for a in 0..2 {
                    s1[a] += w * t[a];
                    for b in 0..2 {
                        s2[a][b] += w * t[a] * t[b];
                    }
                }
            }
        }
        let vol = (hi[0] - lo[0]) * (hi[1] - lo[1]);
        assert!((a.log_evidence - (z / vol).ln()).abs() < 1e-5, "{} vs {}", a.log_evidence, (z / vol).ln());
        for p in 0..2 {
            assert!((a.mean[p] - s1[p] / z).abs() < 1e-5, "mean {p}");
            for q in 0..2 {
                let c = s2[p][q] / z - (s1[p] / z) * (s1[q] / z);
                assert!((a.cov[p][q] - c).abs() < 1e-5, "cov {p}{q}: {} vs {c}", a.cov[p][q]);
            }
        }
        let m = a.modes.unwrap();
        assert_eq!((m.axis, m.cuts.len()), (0, 1));
        assert!((m.weights[0] - left / z).abs() < 1e-6, "{:?} vs {}", m.weights, left / z);
        assert!((m.weights.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        assert_eq!(m.bin(-5.0), 0);
        assert_eq!(m.bin(5.0), 1);
    }

    /// The likelihood is a normalised density: ∫ L = 1 over a box holding all the mass.
    #[test]
    fn likelihood_is_normalised() {
        let a = two_d().analytic_box(&[-12.0, -9.0], &[10.0, 10.0]).unwrap();
        assert!((a.log_evidence + (22.0f64 * 19.0).ln()).abs() < 1e-9, "{}", a.log_evidence);
        // Untruncated: the left bin (x < -0.25) holds 0.3 Φ(2.75) + 0.7 Φ(-2.75/0.6): the
        // configured weight less the overlap of the components across the cut.
        let m = a.modes.unwrap();
        let want = 0.3 * (1.0 - super::super::upper_tail(2.75)) + 0.7 * super::super::upper_tail(2.75 / 0.6);
        assert!((m.weights[0] - want).abs() < 1e-12 && (want - 0.2991).abs() < 1e-4, "{:?} vs {want}", m.weights);
    }

    #[test]
    fn config_errors_name_the_field() {
        let ok = GaussianMixtureConfig {
            weights: vec![1.0, 1.0],
            means: vec![vec![0.0, 0.0], vec![1.0, 1.0]],
            sds: vec![Sds::Isotropic(1.0), Sds::Isotropic(1.0)],
            names: None,
        };
        let mut c = ok.clone();
        c.weights = vec![1.0, -1.0];
        assert!(c.build_mixture().unwrap_err().to_string().contains("`weights`"));
        let mut c = ok.clone();
        c.means = vec![vec![0.0, 0.0], vec![1.0]];
        assert!(c.build_mixture().unwrap_err().to_string().contains("mean 2 has 1"));
        let mut c = ok.clone();
        c.sds = vec![Sds::Isotropic(1.0), Sds::Diagonal(vec![1.0, f64::NAN])];
        assert!(c.build_mixture().unwrap_err().to_string().contains("`sds`"));
        let mut c = ok.clone();
        c.sds.pop();
        assert!(c.build_mixture().unwrap_err().to_string().contains("`sds`"));
        let mut c = ok.clone();
        c.names = Some(vec!["a".into(), "b".into(), "c".into()]);
        assert!(c.build_mixture().unwrap_err().to_string().contains("`names`"));
        let t: toml::Table =
            "type = \"gaussian_mixture\"\nweights = [1.0]\nmeans = [[0.0]]\nsds = [1.0]\nsd = 2\n".parse().unwrap();
        let r: Result<Box<dyn TargetConfig>, _> = toml::Value::Table(t).try_into();
        assert!(r.is_err(), "unknown field `sd` must be rejected");
    }
}
