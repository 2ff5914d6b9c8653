//! Count data: Poisson (variance = mean) and negative binomial (overdispersed, variance
//! μ + μ²/r), the prediction being the mean count of each output.

use super::student_t::{is_positive, positive_param};
use super::{GroupIndex, GroupParam, GroupValue, Groups, NoiseConfig, NoiseModel, NoiseParam};
use crate::{BuildContext, Dataset, Error};
use serde::{Deserialize, Serialize};
use statrs::function::gamma::ln_gamma;
use std::sync::LazyLock;

/// The largest count checked and simulated: 2^53, above which f64 skips integers.
const MAX_COUNT: f64 = 9_007_199_254_740_992.0;

/// `type = "poisson"`: counts d ~ Poisson(λ = prediction); no parameters, no fields.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Poisson {}

/// `type = "negative_binomial"`: counts with mean μ = prediction and variance μ + μ²/r;
/// r known (`dispersion`, a number or per-group table) or estimated (`dispersion`/`dispersion_GROUP`).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NegativeBinomial {
    #[serde(default)]
    pub groups: Groups,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dispersion: Option<GroupValue>,
}

/// The grouping of Poisson noise: all outputs alike, there being nothing to group.
static ALL: LazyLock<Groups> = LazyLock::new(Groups::default);

#[typetag::serde(name = "poisson")]
impl NoiseConfig for Poisson {
    fn build(&self, _data: &Dataset, _ctx: &BuildContext) -> Result<Box<dyn NoiseModel>, Error> {
        Ok(Box::new(PoissonNoise))
    }
    fn groups(&self) -> &Groups {
        &ALL
    }
}

#[typetag::serde(name = "negative_binomial")]
impl NoiseConfig for NegativeBinomial {
    fn build(&self, data: &Dataset, _ctx: &BuildContext) -> Result<Box<dyn NoiseModel>, Error> {
        Ok(Box::new(NegativeBinomialNoise::new(self, data)?))
    }
    fn groups(&self) -> &Groups {
        &self.groups
    }
}

/// `Err` naming the first value (1-based) that is not a count: negative, fractional, not
/// finite or above 2^53; `what` names the model ("Poisson counts").
fn check_counts(data: &[f64], what: &str) -> Result<(), String> {
    match data.iter().position(|d| !is_count(*d)) {
        Some(i) => Err(format!("value {} is {}: {what} must be non-negative integers (at most 2^53)", i + 1, data[i])),
        None => Ok(()),
    }
}

fn is_count(d: f64) -> bool {
    (0.0..=MAX_COUNT).contains(&d) && d.fract() == 0.0
}

/// ln p of a count d at mean μ, shared by both models: `ln_pmf()` for μ > 0; for μ = 0,
/// 0 when d = 0 and −∞ when d > 0; −∞ for μ < 0 or not finite, or d not a count.
fn count_term(d: f64, mu: f64, ln_pmf: impl FnOnce() -> f64) -> f64 {
    if !(mu.is_finite() && mu >= 0.0 && is_count(d)) || (mu == 0.0 && d > 0.0) {
        f64::NEG_INFINITY
    } else if mu == 0.0 {
        0.0
    } else {
        ln_pmf()
    }
}

/// A Poisson(λ) draw; λ = 0 gives 0, λ outside what rand_distr supports or a draw above
/// 2^53 gives `None`.
fn poisson_draw(lambda: f64, rng: &mut crate::Stream) -> Option<f64> {
    use rand_distr::Distribution as _;
    if lambda == 0.0 {
        return Some(0.0);
    }
    let x: f64 = rand_distr::Poisson::new(lambda).ok()?.sample(rng);
    (x <= MAX_COUNT).then_some(x)
}

/// Poisson noise: ln p = Σ d ln λ − λ − lnΓ(d+1), λ = prediction.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct PoissonNoise;

impl NoiseModel for PoissonNoise {
    fn params(&self) -> &[NoiseParam] {
        &[]
    }

    fn ln_likelihood(&self, data: &[f64], predictions: &[f64], _noise: &[f64]) -> f64 {
        let term = |(&d, &l): (&f64, &f64)| count_term(d, l, || d * l.ln() - l - ln_gamma(d + 1.0));
        data.iter().zip(predictions).map(term).sum()
    }

    // ln_likelihood_error: the default finite differences, which see ln p = −∞ where an
    // error could push λ below 0 (a Taylor expansion in λ would not).

    /// d_k ~ Poisson(g_k) from `rng`, in output order.
    fn simulate(&self, predictions: &[f64], noise: &[f64], rng: &mut crate::Stream) -> Option<Vec<f64>> {
        if !noise.is_empty() || predictions.iter().any(|l| !(l.is_finite() && *l >= 0.0)) {
            return None;
        }
        predictions.iter().map(|l| poisson_draw(*l, rng)).collect()
    }

    fn check_data(&self, data: &[f64]) -> Result<(), String> {
        check_counts(data, "Poisson counts")
    }
}

/// Negative-binomial noise with dispersion r per group: ln p = Σ lnΓ(d+r) − lnΓ(r) −
/// lnΓ(d+1) + r ln(r/(r+μ)) + d ln(μ/(r+μ)), μ = prediction.
#[derive(Debug, Clone)]
pub struct NegativeBinomialNoise {
    group_of: Vec<usize>,
    dispersion: GroupParam,
}

impl NegativeBinomialNoise {
    /// Bind `cfg` to the data set's channels.
    pub fn new(cfg: &NegativeBinomial, data: &Dataset) -> Result<Self, Error> {
        let g = GroupIndex::new(&cfg.groups, &data.channels)?;
        let dispersion = positive_param(cfg.dispersion.as_ref(), "dispersion", "r", &g)?;
        Ok(NegativeBinomialNoise { group_of: g.group_of, dispersion })
    }

    /// r of every group; `None` for a noise vector of the wrong length or r not finite and > 0.
    fn dispersions(&self, noise: &[f64]) -> Option<Vec<f64>> {
        let r = (noise.len() == self.dispersion.len()).then(|| self.dispersion.values(noise))?;
        r.iter().all(|x| is_positive(*x)).then_some(r)
    }
}

/// ln p of one count d at mean μ > 0, dispersion r.
fn nb_ln_pmf(d: f64, mu: f64, r: f64) -> f64 {
    let ln_rmu = (r + mu).ln();
    ln_gamma(d + r) - ln_gamma(r) - ln_gamma(d + 1.0) - r * (mu / r).ln_1p() + d * (mu.ln() - ln_rmu)
}

impl NoiseModel for NegativeBinomialNoise {
    fn params(&self) -> &[NoiseParam] {
        self.dispersion.params()
    }

    fn ln_likelihood(&self, data: &[f64], predictions: &[f64], noise: &[f64]) -> f64 {
        let Some(r) = self.dispersions(noise) else {
            return f64::NEG_INFINITY;
        };
        let term = |((&d, &mu), &k): ((&f64, &f64), &usize)| count_term(d, mu, || nb_ln_pmf(d, mu, r[k]));
        data.iter().zip(predictions).zip(&self.group_of).map(term).sum()
    }

    // ln_likelihood_error: the default finite differences (as for Poisson).

    /// d_k ~ Poisson(λ_k), λ_k ~ Gamma(shape r, scale μ_k/r) from `rng`, in output order.
    fn simulate(&self, predictions: &[f64], noise: &[f64], rng: &mut crate::Stream) -> Option<Vec<f64>> {
        use rand_distr::Distribution as _;
        let r = self.dispersions(noise)?;
        let mut draw = |mu: f64, r: f64| -> Option<f64> {
            if !(mu.is_finite() && mu >= 0.0) {
                return None;
            }
            let lambda = if mu == 0.0 { 0.0 } else { rand_distr::Gamma::new(r, mu / r).ok()?.sample(rng) };
            poisson_draw(lambda, rng)
        };
        predictions.iter().zip(&self.group_of).map(|(mu, &k)| draw(*mu, r[k])).collect()
    }

    fn check_data(&self, data: &[f64]) -> Result<(), String> {
        check_counts(data, "negative binomial counts")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::DatasetMeta;
    use crate::noise::NoiseRole;
    use crate::noise::testing::{ctx, parse};
    use statrs::distribution::{Discrete, NegativeBinomial as NbRef, Poisson as PoissonRef};

    fn data() -> Dataset {
        let ch = ["a", "b", "a", "b", "a"].map(String::from).to_vec();
        Dataset::new(vec![0.0, 3.0, 7.0, 1.0, 12.0], ch, DatasetMeta::default()).unwrap()
    }

    /// statrs' NB(r, p) has pmf Γ(k+r)/(k! Γ(r)) p^r (1−p)^k, mean r(1−p)/p: p = r/(r+μ).
    fn nb_ref(mu: f64, r: f64) -> NbRef {
        NbRef::new(r, r / (r + mu)).unwrap()
    }

    #[test]
    fn poisson_matches_statrs() {
        let d = data();
        let n = parse("type = \"poisson\"\n").unwrap().build(&d, &ctx()).unwrap();
        assert!(n.param_names().is_empty());
        let pred = [0.4, 2.5, 6.0, 0.1, 15.0];
        let want: f64 = (0..5).map(|i| PoissonRef::new(pred[i]).unwrap().ln_pmf(d.values[i] as u64)).sum();
        let got = n.ln_likelihood(&d.values, &pred, &[]);
        assert!((got - want).abs() < 1e-10, "{got} vs {want}");
    }

    #[test]
    fn negative_binomial_per_channel_matches_statrs() {
        let d = data();
        let cfg = NegativeBinomial { groups: Groups::Named("per_channel".into()), dispersion: None };
        let n = cfg.build(&d, &ctx()).unwrap();
        assert_eq!(n.param_names(), vec!["dispersion_a", "dispersion_b"]);
        let role = NoiseRole::Other { symbol: "r".into() };
        assert_eq!(n.params()[1], NoiseParam { name: "dispersion_b".into(), group: Some("b".into()), role });
        let (pred, r) = ([0.4, 2.5, 6.0, 0.1, 15.0], [2.0, 0.7]);
        let k = |i: usize| if d.channels[i] == "a" { 0 } else { 1 };
        let want: f64 = (0..5).map(|i| nb_ref(pred[i], r[k(i)]).ln_pmf(d.values[i] as u64)).sum();
        let got = n.ln_likelihood(&d.values, &pred, &r);
        assert!((got - want).abs() < 1e-10, "{got} vs {want}");
    }

    #[test]
    fn toml_spellings_and_bad_values() {
        let d = data();
        let n = parse("type = \"negative_binomial\"\n").unwrap().build(&d, &ctx()).unwrap();
        assert_eq!(n.param_names(), vec!["dispersion"]);
        let known = parse("type = \"negative_binomial\"\ngroups = \"per_channel\"\ndispersion = { a = 2, b = 0.5 }\n");
        assert!(known.unwrap().build(&d, &ctx()).unwrap().param_names().is_empty());
        for bad in ["dispersion = 0", "dispersion = -1.5", "dispersion = inf"] {
            let e = parse(&format!("type = \"negative_binomial\"\n{bad}\n")).unwrap().build(&d, &ctx()).unwrap_err();
            let e = e.to_string();
            assert!(e.contains("`noise.dispersion`") && e.contains("must be finite and > 0"), "{bad}: {e}");
        }
        let e = parse("type = \"negative_binomial\"\ngroups = \"per_channel\"\ndispersion = { a = 2 }\n");
        assert!(e.unwrap().build(&d, &ctx()).unwrap_err().to_string().contains("`noise.dispersion.b`"));
        let p = parse("type = \"poisson\"\n").unwrap();
        assert_eq!(p.groups(), &Groups::default());
        assert!(parse("type = \"poisson\"\ngroups = \"per_channel\"\n").unwrap_err().to_string().contains("groups"));
        assert!(parse("type = \"negative_binomial\"\nr = 2\n").is_err());
    }

    #[test]
    fn zero_and_negative_means() {
        let (p, nb) = (PoissonNoise, NegativeBinomial::default().build(&data(), &ctx()).unwrap());
        let lnp = |d: &[f64], g: &[f64]| (p.ln_likelihood(d, g, &[]), nb.ln_likelihood(d, g, &[2.0]));
        let (a, b) = lnp(&[0.0, 2.0], &[0.0, 2.0]);
        assert!((a - PoissonRef::new(2.0).unwrap().ln_pmf(2)).abs() < 1e-12, "λ = 0, d = 0 adds 0: {a}");
        assert!((b - nb_ref(2.0, 2.0).ln_pmf(2)).abs() < 1e-12, "μ = 0, d = 0 adds 0: {b}");
        let ninf = (f64::NEG_INFINITY, f64::NEG_INFINITY);
        assert_eq!(lnp(&[1.0], &[0.0]), ninf, "λ = 0 < d");
        assert_eq!(lnp(&[1.0], &[-0.5]), ninf, "λ < 0");
        assert_eq!(lnp(&[1.0], &[f64::NAN]), ninf);
        assert_eq!(lnp(&[1.5], &[1.0]), ninf, "not a count");
        assert_eq!(nb.ln_likelihood(&[1.0], &[1.0], &[0.0]), f64::NEG_INFINITY, "r = 0");
        assert_eq!(nb.ln_likelihood(&[1.0], &[1.0], &[-1.0]), f64::NEG_INFINITY, "r < 0");
    }

    #[test]
    fn check_data_refuses_non_counts() {
        let nb = NegativeBinomial::default().build(&data(), &ctx()).unwrap();
        assert_eq!(PoissonNoise.check_data(&[0.0, 4.0, 1e15]), Ok(()));
        let e = PoissonNoise.check_data(&[0.0, 2.0, -1.0]).unwrap_err();
        assert!(e.starts_with("value 3 is -1: Poisson counts must be non-negative integers"), "{e}");
        let e = nb.check_data(&[1.0, 2.5]).unwrap_err();
        assert!(e.starts_with("value 2 is 2.5: negative binomial counts must be non-negative integers"), "{e}");
        assert!(nb.check_data(&[f64::NAN]).unwrap_err().starts_with("value 1 is NaN"));
        assert!(PoissonNoise.check_data(&[2.0 * MAX_COUNT]).is_err());
    }

    /// Mean, variance and fourth central moment of a count distribution, summed from its pmf.
    fn moments(pmf: impl Fn(u64) -> f64) -> (f64, f64, f64) {
        let p: Vec<f64> = (0..2000).map(pmf).collect();
        let m = |f: &dyn Fn(f64) -> f64| p.iter().enumerate().map(|(k, pk)| pk * f(k as f64)).sum::<f64>();
        let mean = m(&|k| k);
        (mean, m(&|k| (k - mean).powi(2)), m(&|k| (k - mean).powi(4)))
    }

    /// The sample mean and variance of `x` are within 4 standard errors of the exact ones:
    /// se(mean) = sqrt(var/n), se(variance) = sqrt((μ₄ − var²)/n).
    fn assert_moments(x: &[f64], (mean, var, mu4): (f64, f64, f64)) {
        let n = x.len() as f64;
        let m = x.iter().sum::<f64>() / n;
        let v = x.iter().map(|y| (y - m).powi(2)).sum::<f64>() / (n - 1.0);
        assert!((m - mean).abs() < 4.0 * (var / n).sqrt(), "mean {m} vs {mean}");
        assert!((v - var).abs() < 4.0 * ((mu4 - var * var) / n).sqrt(), "variance {v} vs {var}");
    }

    #[test]
    fn poisson_simulation() {
        let pred = vec![4.5; 20_000];
        let x = PoissonNoise.simulate(&pred, &[], &mut crate::rng::stream(5, 0, 0)).unwrap();
        assert_moments(&x, moments(|k| PoissonRef::new(4.5).unwrap().pmf(k)));
        assert_eq!(PoissonNoise.check_data(&x), Ok(()));
        assert_eq!(Some(x), PoissonNoise.simulate(&pred, &[], &mut crate::rng::stream(5, 0, 0)));
        let mut rng = crate::rng::stream(5, 0, 0);
        assert_eq!(PoissonNoise.simulate(&[0.0, 0.0], &[], &mut rng), Some(vec![0.0, 0.0]));
        for bad in [-1.0, f64::NAN, f64::INFINITY, 1e20] {
            assert!(PoissonNoise.simulate(&[1.0, bad], &[], &mut rng).is_none(), "{bad}");
        }
        assert!(PoissonNoise.simulate(&[1.0], &[1.0], &mut rng).is_none());
    }

    #[test]
    fn negative_binomial_simulation_per_group() {
        // Outputs alternate between groups a (μ = 6, r = 1.5) and b (μ = 2, r = 8).
        let n = 40_000;
        let ch: Vec<String> = (0..n).map(|i| if i % 2 == 0 { "a".into() } else { "b".into() }).collect();
        let d = Dataset::new(vec![0.0; n], ch, DatasetMeta::default()).unwrap();
        let cfg = NegativeBinomial { groups: Groups::Named("per_channel".into()), dispersion: None };
        let nb = cfg.build(&d, &ctx()).unwrap();
        let pred: Vec<f64> = (0..n).map(|i| if i % 2 == 0 { 6.0 } else { 2.0 }).collect();
        let x = nb.simulate(&pred, &[1.5, 8.0], &mut crate::rng::stream(9, 0, 0)).unwrap();
        for (parity, mu, r) in [(0, 6.0, 1.5), (1, 2.0, 8.0)] {
            let xs: Vec<f64> = x.iter().skip(parity).step_by(2).copied().collect();
            assert_moments(&xs, moments(|k| nb_ref(mu, r).pmf(k)));
        }
        assert_eq!(nb.check_data(&x), Ok(()));
        assert_eq!(Some(x), nb.simulate(&pred, &[1.5, 8.0], &mut crate::rng::stream(9, 0, 0)));
        let mut rng = crate::rng::stream(9, 0, 0);
        assert_eq!(nb.simulate(&[0.0, 0.0], &[1.5, 8.0], &mut rng), Some(vec![0.0, 0.0]));
        assert!(nb.simulate(&[1.0, 1.0], &[0.0, 8.0], &mut rng).is_none());
        assert!(nb.simulate(&[1.0, -1.0], &[1.5, 8.0], &mut rng).is_none());
        assert!(nb.simulate(&[1.0, 1.0], &[1.5], &mut rng).is_none());
    }
}
