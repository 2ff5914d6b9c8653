//! Noise models: the log-likelihood of data given predictions, with σ per channel group.

use crate::{Dataset, Error};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// The log-likelihood of observed data given model predictions and noise parameters.
pub trait NoiseModel: Send + Sync + std::fmt::Debug {
    /// Names of the noise parameters it estimates (possibly none), in vector order.
    fn param_names(&self) -> Vec<String>;
    /// ln p(data | predictions, noise parameters). −∞ for non-positive σ.
    fn ln_likelihood(&self, data: &[f64], predictions: &[f64], noise: &[f64]) -> f64;
    /// A bound on the change of ln p when each prediction is off by an independent
    /// N(0, sd_i²) error (emulators use it). Default: one-sided finite differences of ln p
    /// at ±sd_i, combined in quadrature, plus their mean (the curvature's shift).
    fn ln_likelihood_error(&self, data: &[f64], predictions: &[f64], sd: &[f64], noise: &[f64]) -> f64 {
        let base = self.ln_likelihood(data, predictions, noise);
        if !base.is_finite() {
            return 0.0;
        }
        let mut p = predictions.to_vec();
        let (mut lin, mut curv) = (0.0, 0.0);
        for i in 0..p.len() {
            if sd[i] == 0.0 {
                continue;
            }
            p[i] = predictions[i] + sd[i];
            let up = self.ln_likelihood(data, &p, noise) - base;
            p[i] = predictions[i] - sd[i];
            let down = self.ln_likelihood(data, &p, noise) - base;
            p[i] = predictions[i];
            let slope = 0.5 * (up - down);
            lin += slope * slope;
            curv += 0.5 * (up + down);
        }
        lin.sqrt() + curv.abs()
    }
}

/// How outputs are grouped for noise: `"all"` (one group named `all`), `"per_channel"`
/// (a group per channel, named after it), or a table `{ group = ["channel", ...] }`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Groups {
    Named(String),
    Explicit(BTreeMap<String, Vec<String>>),
}

impl Default for Groups {
    fn default() -> Self {
        Groups::Named("all".into())
    }
}

impl Groups {
    /// Group names and the group index of every output, given the outputs' channels.
    pub fn assign(&self, channels: &[String]) -> Result<(Vec<String>, Vec<usize>), Error> {
        match self {
            Groups::Named(s) if s == "all" => Ok((vec!["all".into()], vec![0; channels.len()])),
            Groups::Named(s) if s == "per_channel" => {
                let mut names: Vec<String> = Vec::new();
                let idx = channels
                    .iter()
                    .map(|c| match names.iter().position(|n| n == c) {
                        Some(i) => i,
                        None => {
                            names.push(c.clone());
                            names.len() - 1
                        }
                    })
                    .collect();
                Ok((names, idx))
            }
            Groups::Named(s) => Err(Error::config(
                "noise.groups",
                format!("`{s}` is not a grouping; use \"all\", \"per_channel\" or a table {{ group = [channels] }}"),
            )),
            Groups::Explicit(map) => {
                let names: Vec<String> = map.keys().cloned().collect();
                let mut idx = Vec::with_capacity(channels.len());
                for c in channels {
                    let hits: Vec<usize> =
                        map.values().enumerate().filter(|(_, cs)| cs.contains(c)).map(|(i, _)| i).collect();
                    match hits.as_slice() {
                        [i] => idx.push(*i),
                        [] => return Err(Error::config("noise.groups", format!("channel `{c}` is in no group"))),
                        _ => return Err(Error::config("noise.groups", format!("channel `{c}` is in several groups"))),
                    }
                }
                Ok((names, idx))
            }
        }
    }
}

/// The `[noise]` table of a configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum NoiseConfig {
    /// Gaussian with known σ per group: `sigma = 0.1` (all groups) or `sigma = { vx = 0.1, vy = 0.2 }`.
    GaussianKnown {
        sigma: Sigma,
        #[serde(default)]
        groups: Groups,
    },
    /// Gaussian with σ estimated per group: parameters `sigma` (one group) or `sigma_GROUP`.
    Gaussian {
        #[serde(default)]
        groups: Groups,
    },
    /// Relative Gaussian σ_c = s_c·β_c, β_c from the data set's metadata, s_c estimated:
    /// parameters `s` (one group) or `s_GROUP`.
    Relative {
        #[serde(default)]
        groups: Groups,
    },
}

/// A known σ: one value for every group, or one per group.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Sigma {
    All(f64),
    PerGroup(BTreeMap<String, f64>),
}

impl NoiseConfig {
    /// The grouping of outputs.
    pub fn groups(&self) -> &Groups {
        match self {
            NoiseConfig::GaussianKnown { groups, .. }
            | NoiseConfig::Gaussian { groups }
            | NoiseConfig::Relative { groups } => groups,
        }
    }

    /// Bind to a data set (its channels and β metadata).
    pub fn build(&self, data: &Dataset) -> Result<GaussianNoise, Error> {
        let (names, group_of) = self.groups().assign(&data.channels)?;
        let param = |base: &str, relative: bool| -> Vec<NoiseParam> {
            if names.len() == 1 && names[0] == "all" {
                vec![NoiseParam { name: base.to_string(), group: None, relative }]
            } else {
                names
                    .iter()
                    .map(|g| NoiseParam { name: format!("{base}_{g}"), group: Some(g.clone()), relative })
                    .collect()
            }
        };
        let scale = match self {
            NoiseConfig::GaussianKnown { sigma, .. } => {
                let s: Vec<f64> = match sigma {
                    Sigma::All(v) => vec![*v; names.len()],
                    Sigma::PerGroup(map) => names
                        .iter()
                        .map(|g| {
                            map.get(g).copied().ok_or_else(|| Error::config(format!("noise.sigma.{g}"), "missing"))
                        })
                        .collect::<Result<_, _>>()?,
                };
                if let Some(v) = s.iter().find(|v| !(v.is_finite() && **v > 0.0)) {
                    return Err(Error::config("noise.sigma", format!("must be finite and > 0, got {v}")));
                }
                Scale::Known(s)
            }
            NoiseConfig::Gaussian { .. } => {
                Scale::Estimated { params: param("sigma", false), beta: vec![1.0; names.len()] }
            }
            NoiseConfig::Relative { .. } => {
                let beta = names
                    .iter()
                    .map(|g| {
                        data.meta.beta.get(g).copied().ok_or_else(|| {
                            Error::config(
                                "noise.groups",
                                format!(
                                    "relative noise needs β for group `{g}` in the data set's meta.beta (it has: {})",
                                    data.meta.beta.keys().cloned().collect::<Vec<_>>().join(", ")
                                ),
                            )
                        })
                    })
                    .collect::<Result<_, _>>()?;
                Scale::Estimated { params: param("s", true), beta }
            }
        };
        Ok(GaussianNoise { group_of, n_groups: names.len(), scale })
    }
}

#[derive(Debug, Clone)]
enum Scale {
    Known(Vec<f64>),
    /// σ_g = parameter_g · beta_g.
    Estimated {
        params: Vec<NoiseParam>,
        beta: Vec<f64>,
    },
}

/// An estimated noise parameter: the σ of which outputs it sets, and how. This, not the
/// parameter's name, tells a noise parameter from a model parameter.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NoiseParam {
    pub name: String,
    /// Its group of outputs; `None` when one parameter covers all outputs (`groups = "all"`).
    pub group: Option<String>,
    /// `relative` noise: σ = value · β of the group (the data set's `meta.beta`); else
    /// (`gaussian`) σ = value.
    pub relative: bool,
}

/// Independent Gaussian noise with one σ per group of outputs.
#[derive(Debug, Clone)]
pub struct GaussianNoise {
    group_of: Vec<usize>,
    n_groups: usize,
    scale: Scale,
}

impl GaussianNoise {
    /// The estimated noise parameters, in vector order (none for known σ).
    pub fn params(&self) -> &[NoiseParam] {
        match &self.scale {
            Scale::Known(_) => &[],
            Scale::Estimated { params, .. } => params,
        }
    }

    /// σ of every group at the noise parameters `noise`.
    fn sigmas(&self, noise: &[f64]) -> Vec<f64> {
        match &self.scale {
            Scale::Known(s) => s.clone(),
            Scale::Estimated { beta, .. } => noise.iter().zip(beta).map(|(p, b)| p * b).collect(),
        }
    }

    /// Data drawn from this noise model around `predictions`: d_k = g_k + σ_{c(k)} ε_k with
    /// ε_k standard normal draws from `rng`, in output order (for simulation-based
    /// calibration). `None` when a σ is not finite and > 0 or a value is not finite.
    pub fn simulate(&self, predictions: &[f64], noise: &[f64], rng: &mut crate::Stream) -> Option<Vec<f64>> {
        use rand_distr::Distribution as _;
        let sigma = self.sigmas(noise);
        if sigma.len() != self.n_groups || sigma.iter().any(|s| !(*s > 0.0 && s.is_finite())) {
            return None;
        }
        let data: Vec<f64> = predictions
            .iter()
            .zip(&self.group_of)
            .map(|(g, &k)| {
                let z: f64 = rand_distr::StandardNormal.sample(rng);
                g + sigma[k] * z
            })
            .collect();
        data.iter().all(|d| d.is_finite()).then_some(data)
    }
}

impl NoiseModel for GaussianNoise {
    fn param_names(&self) -> Vec<String> {
        self.params().iter().map(|p| p.name.clone()).collect()
    }

    fn ln_likelihood(&self, data: &[f64], predictions: &[f64], noise: &[f64]) -> f64 {
        let mut sigma = [0.0f64; 16];
        let mut heap;
        let sigma: &mut [f64] = if self.n_groups <= 16 {
            &mut sigma[..self.n_groups]
        } else {
            heap = vec![0.0; self.n_groups];
            &mut heap
        };
        match &self.scale {
            Scale::Known(s) => sigma.copy_from_slice(s),
            Scale::Estimated { beta, .. } => {
                for ((s, p), b) in sigma.iter_mut().zip(noise).zip(beta) {
                    *s = p * b;
                }
            }
        }
        if sigma.iter().any(|s| !(*s > 0.0 && s.is_finite())) {
            return f64::NEG_INFINITY;
        }
        let ln_2pi = (2.0 * std::f64::consts::PI).ln();
        let mut total = 0.0;
        for ((d, g), &k) in data.iter().zip(predictions).zip(&self.group_of) {
            let s = sigma[k];
            let z = (d - g) / s;
            total += z * z + ln_2pi + 2.0 * s.ln();
        }
        -0.5 * total
    }

    /// With r = d − ĝ and g = ĝ + ε: ln p changes by Σ r_i ε_i/σ_i² − ½ Σ ε_i²/σ_i², whose
    /// sd is about sqrt(Σ (r_i s_i/σ_i²)² + ½ Σ s_i⁴/σ_i⁴) and mean −½ Σ s_i²/σ_i²; the bound
    /// is the sd plus |mean|.
    fn ln_likelihood_error(&self, data: &[f64], predictions: &[f64], sd: &[f64], noise: &[f64]) -> f64 {
        let sigma = self.sigmas(noise);
        if sigma.iter().any(|s| !(*s > 0.0 && s.is_finite())) {
            return 0.0;
        }
        let (mut lin, mut quad, mut shift) = (0.0, 0.0, 0.0);
        for (((d, g), s), &k) in data.iter().zip(predictions).zip(sd).zip(&self.group_of) {
            let v = sigma[k] * sigma[k];
            let a = (d - g) * s / v;
            let b = s * s / v;
            lin += a * a;
            quad += 0.5 * b * b;
            shift += 0.5 * b;
        }
        (lin + quad).sqrt() + shift
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::DatasetMeta;

    fn data() -> Dataset {
        let mut meta = DatasetMeta::default();
        meta.beta.insert("tail".into(), 2.0);
        meta.beta.insert("head".into(), 0.5);
        Dataset::new(vec![1.0, 0.0, 2.0, 1.0], vec!["tail".into(), "head".into(), "tail".into(), "head".into()], meta)
            .unwrap()
    }

    #[test]
    fn relative_per_channel_matches_hand_computation() {
        let d = data();
        let cfg = NoiseConfig::Relative { groups: Groups::Named("per_channel".into()) };
        let n = cfg.build(&d).unwrap();
        assert_eq!(n.param_names(), vec!["s_tail", "s_head"]);
        assert_eq!(n.params()[1], NoiseParam { name: "s_head".into(), group: Some("head".into()), relative: true });
        let one = NoiseConfig::Gaussian { groups: Groups::default() }.build(&d).unwrap();
        assert_eq!(one.params(), &[NoiseParam { name: "sigma".into(), group: None, relative: false }]);
        let pred = [0.5, 0.5, 2.5, 0.0];
        let (st, sh) = (0.1 * 2.0, 0.2 * 0.5);
        let lp = |x: f64, s: f64| -0.5 * (x * x / (s * s) + (2.0 * std::f64::consts::PI * s * s).ln());
        let want = lp(0.5, st) + lp(-0.5, sh) + lp(-0.5, st) + lp(1.0, sh);
        let got = n.ln_likelihood(&d.values, &pred, &[0.1, 0.2]);
        assert!((got - want).abs() < 1e-12, "{got} vs {want}");
        assert_eq!(n.ln_likelihood(&d.values, &pred, &[0.0, 0.2]), f64::NEG_INFINITY);
    }

    #[test]
    fn simulated_residuals_have_the_groups_sigma() {
        // 20 000 outputs alternating between two groups with β = 2 (tail) and 0.5 (head):
        // the residual sd of each group is s·β within 4 standard errors (se ≈ sd/sqrt(2n)).
        let n = 20_000;
        let channels: Vec<String> = (0..n).map(|i| if i % 2 == 0 { "tail".into() } else { "head".into() }).collect();
        let mut meta = DatasetMeta::default();
        meta.beta.insert("tail".into(), 2.0);
        meta.beta.insert("head".into(), 0.5);
        let d = Dataset::new(vec![0.0; n], channels, meta).unwrap();
        let noise = NoiseConfig::Relative { groups: Groups::Named("per_channel".into()) }.build(&d).unwrap();
        let pred: Vec<f64> = (0..n).map(|i| i as f64).collect();
        let mut rng = crate::rng::stream(3, 0, 0);
        let data = noise.simulate(&pred, &[0.1, 0.2], &mut rng).unwrap();
        for (parity, want) in [(0, 0.2), (1, 0.1)] {
            let r: Vec<f64> = (parity..n).step_by(2).map(|i| data[i] - pred[i]).collect();
            let sd = (r.iter().map(|x| x * x).sum::<f64>() / r.len() as f64).sqrt();
            let se = want / (2.0 * r.len() as f64).sqrt();
            assert!((sd - want).abs() < 4.0 * se, "group {parity}: sd {sd} vs {want}");
        }
        let again = noise.simulate(&pred, &[0.1, 0.2], &mut crate::rng::stream(3, 0, 0)).unwrap();
        assert_eq!(data, again);
        assert!(noise.simulate(&pred, &[0.0, 0.2], &mut rng).is_none());
        assert!(noise.simulate(&pred, &[0.1], &mut rng).is_none());
    }

    #[test]
    fn groups_and_missing_beta_are_checked() {
        let d = data();
        let cfg = NoiseConfig::Relative { groups: Groups::Named("all".into()) };
        let e = cfg.build(&d).unwrap_err().to_string();
        assert!(e.contains("meta.beta") && e.contains("`all`"), "{e}");
        let mut map = BTreeMap::new();
        map.insert("t".to_string(), vec!["tail".to_string()]);
        let e = NoiseConfig::Gaussian { groups: Groups::Explicit(map) }.build(&d).unwrap_err().to_string();
        assert!(e.contains("`head` is in no group"), "{e}");
        let known = NoiseConfig::GaussianKnown { sigma: Sigma::All(0.5), groups: Groups::default() }.build(&d).unwrap();
        assert!(known.param_names().is_empty());
    }
}
