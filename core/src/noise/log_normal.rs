//! Multiplicative errors: ln d = ln g + σ ε, ε standard normal, for positive data whose
//! scatter grows with their size (concentrations, rates).

use super::student_t::is_positive as positive;
use super::{GroupIndex, GroupParam, GroupValue, Groups, NoiseConfig, NoiseModel, NoiseParam};
use crate::{BuildContext, Dataset, Error};
use serde::{Deserialize, Serialize};

/// `type = "log_normal"`: σ of ln d known (`sigma = 0.1` or a per-group table) or
/// estimated (`sigma`/`sigma_GROUP`).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LogNormal {
    #[serde(default)]
    pub groups: Groups,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sigma: Option<GroupValue>,
}

#[typetag::serde(name = "log_normal")]
impl NoiseConfig for LogNormal {
    fn build(&self, data: &Dataset, _ctx: &BuildContext) -> Result<Box<dyn NoiseModel>, Error> {
        Ok(Box::new(LogNormalNoise::new(self, data)?))
    }
    fn groups(&self) -> &Groups {
        &self.groups
    }
}

/// Log-normal noise: ln p = Σ −ln d − ln σ − ½ ln 2π − (ln d − ln g)²/(2σ²); the −ln d
/// (the Jacobian of d ↦ ln d) keeps evidences comparable with other noise models of d.
#[derive(Debug, Clone)]
pub struct LogNormalNoise {
    group_of: Vec<usize>,
    sigma: GroupParam,
}

impl LogNormalNoise {
    /// Bind `cfg` to the data set's channels.
    pub fn new(cfg: &LogNormal, data: &Dataset) -> Result<Self, Error> {
        let g = GroupIndex::new(&cfg.groups, &data.channels)?;
        let sigma = GroupParam::scale(cfg.sigma.as_ref(), false, &g, data)?;
        Ok(LogNormalNoise { group_of: g.group_of, sigma })
    }

    /// σ of every group; `None` for a noise vector of the wrong length or σ not finite and > 0.
    fn sigmas(&self, noise: &[f64]) -> Option<Vec<f64>> {
        let s = (noise.len() == self.sigma.len()).then(|| self.sigma.values(noise))?;
        s.iter().all(|x| positive(*x)).then_some(s)
    }
}

impl NoiseModel for LogNormalNoise {
    fn params(&self) -> &[NoiseParam] {
        self.sigma.params()
    }

    fn ln_likelihood(&self, data: &[f64], predictions: &[f64], noise: &[f64]) -> f64 {
        let Some(sigma) = self.sigmas(noise) else {
            return f64::NEG_INFINITY;
        };
        let half_ln_2pi = 0.5 * (2.0 * std::f64::consts::PI).ln();
        let mut total = 0.0;
        for ((&d, &g), &k) in data.iter().zip(predictions).zip(&self.group_of) {
            if !(positive(d) && positive(g)) {
                return f64::NEG_INFINITY;
            }
            let z = (d.ln() - g.ln()) / sigma[k];
            total -= d.ln() + sigma[k].ln() + half_ln_2pi + 0.5 * z * z;
        }
        total
    }

    // ln_likelihood_error: the default finite differences, which see ln p = −∞ where an
    // error could push g to 0 or below (a Taylor expansion in g would not).

    /// d_k = g_k exp(σ_{c(k)} ε_k), ε_k standard normal from `rng`, in output order; `None`
    /// where some g_k is not finite and > 0.
    fn simulate(&self, predictions: &[f64], noise: &[f64], rng: &mut crate::Stream) -> Option<Vec<f64>> {
        use rand_distr::Distribution as _;
        let sigma = self.sigmas(noise)?;
        if !predictions.iter().all(|g| positive(*g)) {
            return None;
        }
        let mut draw = |g: f64, s: f64| {
            let z: f64 = rand_distr::StandardNormal.sample(rng);
            g * (s * z).exp()
        };
        let data: Vec<f64> = predictions.iter().zip(&self.group_of).map(|(g, &k)| draw(*g, sigma[k])).collect();
        data.iter().all(|d| positive(*d)).then_some(data)
    }

    fn check_data(&self, data: &[f64]) -> Result<(), String> {
        match data.iter().position(|d| !positive(*d)) {
            Some(i) => Err(format!("value {} is {}: log-normal data must be positive", i + 1, data[i])),
            None => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::DatasetMeta;
    use crate::noise::NoiseRole;
    use crate::noise::testing::{ctx, parse};
    use statrs::distribution::{Continuous, LogNormal as LogNormalRef};

    fn data() -> Dataset {
        let ch = ["a", "b", "a", "b"].map(String::from).to_vec();
        Dataset::new(vec![1.2, 0.05, 30.0, 2.0], ch, DatasetMeta::default()).unwrap()
    }

    #[test]
    fn per_channel_estimated_matches_statrs() {
        let d = data();
        let n = LogNormal { groups: Groups::Named("per_channel".into()), sigma: None }.build(&d, &ctx()).unwrap();
        assert_eq!(n.param_names(), vec!["sigma_a", "sigma_b"]);
        assert_eq!(
            n.params()[0],
            NoiseParam { name: "sigma_a".into(), group: Some("a".into()), role: NoiseRole::Sigma }
        );
        let (pred, sigma) = ([1.0, 0.1, 20.0, 2.5], [0.3, 0.8]);
        let k = |i: usize| if d.channels[i] == "a" { 0 } else { 1 };
        let reference = |i: usize| LogNormalRef::new(f64::ln(pred[i]), sigma[k(i)]).unwrap().ln_pdf(d.values[i]);
        let want: f64 = (0..4).map(reference).sum();
        let got = n.ln_likelihood(&d.values, &pred, &sigma);
        assert!((got - want).abs() < 1e-10, "{got} vs {want}");
    }

    #[test]
    fn toml_spelling_and_bad_values() {
        let d = data();
        let n = parse("type = \"log_normal\"\n").unwrap().build(&d, &ctx()).unwrap();
        assert_eq!(n.param_names(), vec!["sigma"]);
        let n = parse("type = \"log_normal\"\nsigma = 0.2\n").unwrap().build(&d, &ctx()).unwrap();
        assert!(n.param_names().is_empty());
        let e = parse("type = \"log_normal\"\nsigma = 0\n").unwrap().build(&d, &ctx()).unwrap_err();
        assert!(e.to_string().contains("`noise.sigma`"), "{e}");
        let e = parse("type = \"log_normal\"\ngroups = \"per_channel\"\nsigma = { a = 0.1, c = 1 }\n");
        assert!(e.unwrap().build(&d, &ctx()).unwrap_err().to_string().contains("`noise.sigma.c`"));
        assert!(parse("type = \"log_normal\"\nrelative = true\n").unwrap_err().to_string().contains("relative"));
    }

    #[test]
    fn impossible_values() {
        let d = data();
        let n = LogNormal::default().build(&d, &ctx()).unwrap();
        let pred = [1.0, 0.1, 20.0, 2.5];
        assert!(n.ln_likelihood(&d.values, &pred, &[0.5]).is_finite());
        for bad in [0.0, -1.0, f64::NAN] {
            assert_eq!(n.ln_likelihood(&d.values, &pred, &[bad]), f64::NEG_INFINITY, "σ = {bad}");
            assert_eq!(n.ln_likelihood(&d.values, &[1.0, bad, 1.0, 1.0], &[0.5]), f64::NEG_INFINITY, "g = {bad}");
            assert_eq!(n.ln_likelihood(&[1.0, bad, 1.0, 1.0], &pred, &[0.5]), f64::NEG_INFINITY, "d = {bad}");
        }
        let e = n.check_data(&[1.0, 0.5, 0.0]).unwrap_err();
        assert_eq!(e, "value 3 is 0: log-normal data must be positive");
        assert_eq!(n.check_data(&[2.0, -0.5]).unwrap_err(), "value 2 is -0.5: log-normal data must be positive");
        assert_eq!(n.check_data(&d.values), Ok(()));
    }

    #[test]
    fn simulated_moments_match_and_repeat() {
        // 40 000 draws of g·exp(σz), g = 2, σ = 0.3: raw moments E[d^k] = g^k exp(k²σ²/2)
        // give the mean, variance and fourth central moment μ₄; the sample mean is within
        // 4 se = 4 sqrt(var/n) of the mean, the sample variance within 4 sqrt((μ₄ − var²)/n).
        let n = 40_000;
        let d = Dataset::new(vec![1.0; n], vec!["y".into(); n], DatasetMeta::default()).unwrap();
        let noise = LogNormal::default().build(&d, &ctx()).unwrap();
        let (g, s) = (2.0f64, 0.3f64);
        let pred = vec![g; n];
        let x = noise.simulate(&pred, &[s], &mut crate::rng::stream(4, 0, 0)).unwrap();
        let raw = |k: i32| g.powi(k) * (f64::from(k * k) * s * s / 2.0).exp();
        let (m1, m2, m3, m4) = (raw(1), raw(2), raw(3), raw(4));
        let var = m2 - m1 * m1;
        let mu4 = m4 - 4.0 * m3 * m1 + 6.0 * m2 * m1 * m1 - 3.0 * m1.powi(4);
        let mean = x.iter().sum::<f64>() / n as f64;
        let v = x.iter().map(|y| (y - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
        assert!((mean - m1).abs() < 4.0 * (var / n as f64).sqrt(), "mean {mean} vs {m1}");
        assert!((v - var).abs() < 4.0 * ((mu4 - var * var) / n as f64).sqrt(), "var {v} vs {var}");
        assert_eq!(noise.check_data(&x), Ok(()));
        assert_eq!(Some(x), noise.simulate(&pred, &[s], &mut crate::rng::stream(4, 0, 0)));
        let mut rng = crate::rng::stream(4, 0, 0);
        assert!(noise.simulate(&[1.0, 0.0], &[s], &mut rng).is_none());
        assert!(noise.simulate(&[1.0, 2.0], &[0.0], &mut rng).is_none());
        assert!(noise.simulate(&[1.0, 2.0], &[], &mut rng).is_none());
    }
}
