//! Independent Gaussian errors with σ per group: known (`gaussian_known`), estimated
//! (`gaussian`) or relative to the group's β (`relative`).

use super::{GroupIndex, GroupParam, GroupValue, Groups, NoiseConfig, NoiseModel, NoiseParam};
use crate::{BuildContext, Dataset, Error};
use serde::{Deserialize, Serialize};

/// `type = "gaussian_known"`: Gaussian with known σ per group: `sigma = 0.1` (all groups)
/// or `sigma = { vx = 0.1, vy = 0.2 }`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GaussianKnown {
    pub sigma: GroupValue,
    #[serde(default)]
    pub groups: Groups,
}

/// `type = "gaussian"`: Gaussian with σ estimated per group: parameters `sigma` (one
/// group) or `sigma_GROUP`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Gaussian {
    #[serde(default)]
    pub groups: Groups,
}

/// `type = "relative"`: Gaussian with σ_c = s_c·β_c, β_c from the data set's metadata,
/// s_c estimated: parameters `s` (one group) or `s_GROUP`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Relative {
    #[serde(default)]
    pub groups: Groups,
}

#[typetag::serde(name = "gaussian_known")]
impl NoiseConfig for GaussianKnown {
    fn build(&self, data: &Dataset, _ctx: &BuildContext) -> Result<Box<dyn NoiseModel>, Error> {
        Ok(Box::new(GaussianNoise::known(&self.sigma, &self.groups, data)?))
    }
    fn groups(&self) -> &Groups {
        &self.groups
    }
}

#[typetag::serde(name = "gaussian")]
impl NoiseConfig for Gaussian {
    fn build(&self, data: &Dataset, _ctx: &BuildContext) -> Result<Box<dyn NoiseModel>, Error> {
        Ok(Box::new(GaussianNoise::new(&self.groups, false, data)?))
    }
    fn groups(&self) -> &Groups {
        &self.groups
    }
}

#[typetag::serde(name = "relative")]
impl NoiseConfig for Relative {
    fn build(&self, data: &Dataset, _ctx: &BuildContext) -> Result<Box<dyn NoiseModel>, Error> {
        Ok(Box::new(GaussianNoise::new(&self.groups, true, data)?))
    }
    fn groups(&self) -> &Groups {
        &self.groups
    }
}

/// Independent Gaussian noise with one σ per group of outputs.
#[derive(Debug, Clone)]
pub struct GaussianNoise {
    group_of: Vec<usize>,
    n_groups: usize,
    sigma: GroupParam,
}

impl GaussianNoise {
    /// Known σ per group.
    pub fn known(sigma: &GroupValue, groups: &Groups, data: &Dataset) -> Result<Self, Error> {
        let g = GroupIndex::new(groups, &data.channels)?;
        let sigma = GroupParam::scale(Some(sigma), false, &g, data)?;
        Ok(GaussianNoise { n_groups: g.names.len(), group_of: g.group_of, sigma })
    }

    /// σ estimated per group (`relative`: σ = s·β).
    pub fn new(groups: &Groups, relative: bool, data: &Dataset) -> Result<Self, Error> {
        let g = GroupIndex::new(groups, &data.channels)?;
        let sigma = GroupParam::scale(None, relative, &g, data)?;
        Ok(GaussianNoise { n_groups: g.names.len(), group_of: g.group_of, sigma })
    }

    /// σ of every group at the noise parameters `noise`.
    fn sigmas(&self, noise: &[f64]) -> Vec<f64> {
        let mut s = vec![0.0; self.n_groups];
        self.sigma.values_into(noise, &mut s);
        s
    }
}

impl NoiseModel for GaussianNoise {
    fn params(&self) -> &[NoiseParam] {
        self.sigma.params()
    }

    /// d_k = g_k + σ_{c(k)} ε_k with ε_k standard normal draws from `rng`, in output order.
    fn simulate(&self, predictions: &[f64], noise: &[f64], rng: &mut crate::Stream) -> Option<Vec<f64>> {
        use rand_distr::Distribution as _;
        if noise.len() != self.sigma.len() {
            return None;
        }
        let sigma = self.sigmas(noise);
        if sigma.iter().any(|s| !(*s > 0.0 && s.is_finite())) {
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

    fn ln_likelihood(&self, data: &[f64], predictions: &[f64], noise: &[f64]) -> f64 {
        let mut sigma = [0.0f64; 16];
        let mut heap;
        let sigma: &mut [f64] = if self.n_groups <= 16 {
            &mut sigma[..self.n_groups]
        } else {
            heap = vec![0.0; self.n_groups];
            &mut heap
        };
        self.sigma.values_into(noise, sigma);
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
    use crate::noise::NoiseRole;
    use crate::noise::testing::ctx;
    use std::collections::BTreeMap;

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
        let cfg = Relative { groups: Groups::Named("per_channel".into()) };
        let n = cfg.build(&d, &ctx()).unwrap();
        assert_eq!(n.param_names(), vec!["s_tail", "s_head"]);
        assert_eq!(
            n.params()[1],
            NoiseParam { name: "s_head".into(), group: Some("head".into()), role: NoiseRole::RelativeSigma }
        );
        let one = Gaussian { groups: Groups::default() }.build(&d, &ctx()).unwrap();
        assert_eq!(one.params(), &[NoiseParam { name: "sigma".into(), group: None, role: NoiseRole::Sigma }]);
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
        let noise = Relative { groups: Groups::Named("per_channel".into()) }.build(&d, &ctx()).unwrap();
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
        let cfg = Relative { groups: Groups::Named("all".into()) };
        let e = cfg.build(&d, &ctx()).unwrap_err().to_string();
        assert!(e.contains("meta.beta") && e.contains("`all`"), "{e}");
        let mut map = BTreeMap::new();
        map.insert("t".to_string(), vec!["tail".to_string()]);
        let e = Gaussian { groups: Groups::Explicit(map) }.build(&d, &ctx()).unwrap_err().to_string();
        assert!(e.contains("`head` is in no group"), "{e}");
        let known = GaussianKnown { sigma: GroupValue::All(0.5), groups: Groups::default() }.build(&d, &ctx()).unwrap();
        assert!(known.param_names().is_empty());
    }
}
