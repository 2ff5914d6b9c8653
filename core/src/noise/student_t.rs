//! Independent Student-t errors with scale σ and degrees of freedom ν per group: heavy
//! tails, so that a few outliers do not drag the fit (ν → ∞ is the Gaussian).

use super::{GroupIndex, GroupParam, GroupValue, Groups, NoiseConfig, NoiseModel, NoiseParam, NoiseRole};
use crate::{BuildContext, Dataset, Error};
use serde::{Deserialize, Serialize};
use statrs::function::gamma::ln_gamma;

/// `type = "student_t"`: σ known (`sigma`), estimated (`sigma`/`sigma_GROUP`) or relative
/// (`relative = true`, σ = s·β); ν known (`nu = 4` or a per-group table) or estimated
/// (`nu`/`nu_GROUP`).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StudentT {
    #[serde(default)]
    pub groups: Groups,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sigma: Option<GroupValue>,
    #[serde(default)]
    pub relative: bool,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub nu: Option<GroupValue>,
}

#[typetag::serde(name = "student_t")]
impl NoiseConfig for StudentT {
    fn build(&self, data: &Dataset, _ctx: &BuildContext) -> Result<Box<dyn NoiseModel>, Error> {
        Ok(Box::new(StudentTNoise::new(self, data)?))
    }
    fn groups(&self) -> &Groups {
        &self.groups
    }
}

/// A positive per-group quantity (ν, a dispersion): known from `value`, each finite and
/// > 0 (else an error on `noise.BASE`), or estimated as `BASE`/`BASE_GROUP`, shown as `symbol`.
pub(super) fn positive_param(
    value: Option<&GroupValue>,
    base: &str,
    symbol: &str,
    groups: &GroupIndex,
) -> Result<GroupParam, Error> {
    let field = format!("noise.{base}");
    let Some(value) = value else {
        return Ok(GroupParam::estimated(base, NoiseRole::Other { symbol: symbol.into() }, groups));
    };
    let v = value.per_group(&groups.names, &field)?;
    match v.iter().find(|x| !is_positive(**x)) {
        Some(x) => Err(Error::config(field, format!("must be finite and > 0, got {x}"))),
        None => Ok(GroupParam::known(v)),
    }
}

/// Whether `x` is finite and > 0 (NaN is not).
pub(super) fn is_positive(x: f64) -> bool {
    x.is_finite() && x > 0.0
}

/// Student-t noise: d_k = g_k + σ_{c(k)} t_k, t_k ~ t(ν_{c(k)}). Parameters: the scale's
/// (`sigma`/`s` ...), then ν's.
#[derive(Debug, Clone)]
pub struct StudentTNoise {
    group_of: Vec<usize>,
    sigma: GroupParam,
    nu: GroupParam,
    params: Vec<NoiseParam>,
}

impl StudentTNoise {
    /// Bind `cfg` to the data set's channels (and β, for a relative scale).
    pub fn new(cfg: &StudentT, data: &Dataset) -> Result<Self, Error> {
        let g = GroupIndex::new(&cfg.groups, &data.channels)?;
        let sigma = GroupParam::scale(cfg.sigma.as_ref(), cfg.relative, &g, data)?;
        let nu = positive_param(cfg.nu.as_ref(), "nu", "ν", &g)?;
        let params = sigma.params().iter().chain(nu.params()).cloned().collect();
        Ok(StudentTNoise { group_of: g.group_of, sigma, nu, params })
    }

    /// (σ, ν) of every group; `None` for a noise vector of the wrong length or any σ or ν
    /// not finite and > 0.
    fn groups_at(&self, noise: &[f64]) -> Option<(Vec<f64>, Vec<f64>)> {
        if noise.len() != self.params.len() {
            return None;
        }
        let (ns, nn) = noise.split_at(self.sigma.len());
        let (sigma, nu) = (self.sigma.values(ns), self.nu.values(nn));
        sigma.iter().chain(&nu).all(|x| is_positive(*x)).then_some((sigma, nu))
    }
}

/// The per-group constant lnΓ((ν+1)/2) − lnΓ(ν/2) − ½ ln(νπ) − ln σ.
fn ln_norm(sigma: f64, nu: f64) -> f64 {
    ln_gamma(0.5 * (nu + 1.0)) - ln_gamma(0.5 * nu) - 0.5 * (nu * std::f64::consts::PI).ln() - sigma.ln()
}

impl NoiseModel for StudentTNoise {
    fn params(&self) -> &[NoiseParam] {
        &self.params
    }

    fn ln_likelihood(&self, data: &[f64], predictions: &[f64], noise: &[f64]) -> f64 {
        let Some((sigma, nu)) = self.groups_at(noise) else {
            return f64::NEG_INFINITY;
        };
        let norm: Vec<f64> = sigma.iter().zip(&nu).map(|(s, n)| ln_norm(*s, *n)).collect();
        let mut total = 0.0;
        for ((d, g), &k) in data.iter().zip(predictions).zip(&self.group_of) {
            let z = (d - g) / sigma[k];
            total += norm[k] - 0.5 * (nu[k] + 1.0) * (z * z / nu[k]).ln_1p();
        }
        total
    }

    /// Analytic. With r = d − g, a = νσ²: ∂ ln p/∂g = (ν+1) r/(a + r²) and
    /// ∂² ln p/∂g² = −(ν+1)(a − r²)/(a + r²)². To second order an error ε ~ N(0, s²) changes
    /// ln p by f′ε + ½f″ε², of sd sqrt(Σ (f′s)² + ½ Σ (f″s²)²) and mean ½ Σ f″s²; the bound is
    /// the sd plus |mean| (as gaussian.rs, whose f″ = −1/σ²).
    fn ln_likelihood_error(&self, data: &[f64], predictions: &[f64], sd: &[f64], noise: &[f64]) -> f64 {
        let Some((sigma, nu)) = self.groups_at(noise) else {
            return 0.0;
        };
        let (mut lin, mut quad, mut shift) = (0.0, 0.0, 0.0);
        for (((d, g), s), &k) in data.iter().zip(predictions).zip(sd).zip(&self.group_of) {
            let (r, a) = (d - g, nu[k] * sigma[k] * sigma[k]);
            let q = a + r * r;
            let f1 = (nu[k] + 1.0) * r / q;
            let f2 = -(nu[k] + 1.0) * (a - r * r) / (q * q);
            lin += (f1 * s).powi(2);
            quad += 0.5 * (f2 * s * s).powi(2);
            shift += 0.5 * f2 * s * s;
        }
        (lin + quad).sqrt() + shift.abs()
    }

    /// d_k = g_k + σ_{c(k)} t_k with t_k ~ t(ν_{c(k)}) drawn from `rng`, in output order.
    fn simulate(&self, predictions: &[f64], noise: &[f64], rng: &mut crate::Stream) -> Option<Vec<f64>> {
        use rand_distr::Distribution as _;
        let (sigma, nu) = self.groups_at(noise)?;
        let t: Vec<rand_distr::StudentT<f64>> =
            nu.iter().map(|n| rand_distr::StudentT::new(*n).ok()).collect::<Option<_>>()?;
        let data: Vec<f64> =
            predictions.iter().zip(&self.group_of).map(|(g, &k)| g + sigma[k] * t[k].sample(rng)).collect();
        data.iter().all(|d| d.is_finite()).then_some(data)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::DatasetMeta;
    use crate::noise::testing::{ctx, parse};
    use statrs::distribution::{Continuous, StudentsT};

    fn data() -> Dataset {
        let mut meta = DatasetMeta::default();
        meta.beta.insert("a".into(), 2.0);
        meta.beta.insert("b".into(), 0.5);
        let ch = ["a", "b", "a", "b", "a"].map(String::from).to_vec();
        Dataset::new(vec![1.0, -0.5, 3.0, 0.25, -2.0], ch, meta).unwrap()
    }

    /// Σ_k statrs' ln pdf of t(ν_{c(k)}) at location g_k, scale σ_{c(k)}.
    fn reference(d: &Dataset, pred: &[f64], sigma: [f64; 2], nu: [f64; 2]) -> f64 {
        let k = |c: &str| usize::from(c == "b");
        let t = |i: usize| StudentsT::new(pred[i], sigma[k(&d.channels[i])], nu[k(&d.channels[i])]).unwrap();
        (0..d.values.len()).map(|i| t(i).ln_pdf(d.values[i])).sum()
    }

    #[test]
    fn per_channel_estimated_matches_statrs() {
        let d = data();
        let cfg = StudentT { groups: Groups::Named("per_channel".into()), ..Default::default() };
        let n = cfg.build(&d, &ctx()).unwrap();
        assert_eq!(n.param_names(), vec!["sigma_a", "sigma_b", "nu_a", "nu_b"]);
        let nu_b =
            NoiseParam { name: "nu_b".into(), group: Some("b".into()), role: NoiseRole::Other { symbol: "ν".into() } };
        assert_eq!(n.params()[3], nu_b);
        assert_eq!(n.params()[0].role, NoiseRole::Sigma);
        let pred = [0.5, 0.0, 2.0, 1.0, 0.0];
        let got = n.ln_likelihood(&d.values, &pred, &[0.7, 0.3, 3.0, 1.5]);
        let want = reference(&d, &pred, [0.7, 0.3], [3.0, 1.5]);
        assert!((got - want).abs() < 1e-10, "{got} vs {want}");
    }

    #[test]
    fn relative_scale_and_known_nu_table() {
        let d = data();
        let cfg = parse("type = \"student_t\"\ngroups = \"per_channel\"\nrelative = true\nnu = { a = 2.5, b = 7 }\n");
        let n = cfg.unwrap().build(&d, &ctx()).unwrap();
        assert_eq!(n.param_names(), vec!["s_a", "s_b"]);
        assert!(n.params().iter().all(|p| p.is_relative()));
        let pred = [0.0; 5];
        let got = n.ln_likelihood(&d.values, &pred, &[0.5, 0.4]);
        let want = reference(&d, &pred, [0.5 * 2.0, 0.4 * 0.5], [2.5, 7.0]);
        assert!((got - want).abs() < 1e-10, "{got} vs {want}");
    }

    #[test]
    fn toml_spelling_and_bad_values() {
        let d = data();
        let n = parse("type = \"student_t\"\nnu = 4\n").unwrap().build(&d, &ctx()).unwrap();
        assert_eq!(n.param_names(), vec!["sigma"]);
        let n = parse("type = \"student_t\"\nsigma = 0.5\n").unwrap().build(&d, &ctx()).unwrap();
        assert_eq!(n.param_names(), vec!["nu"]);
        assert_eq!(n.params()[0].role, NoiseRole::Other { symbol: "ν".into() });
        for (bad, field) in [("nu = -1", "`noise.nu`"), ("nu = 0", "`noise.nu`"), ("nu = nan", "`noise.nu`")] {
            let e = parse(&format!("type = \"student_t\"\n{bad}\n")).unwrap().build(&d, &ctx()).unwrap_err();
            let e = e.to_string();
            assert!(e.contains(field) && e.contains("must be finite and > 0"), "{bad}: {e}");
        }
        let e = parse("type = \"student_t\"\ngroups = \"per_channel\"\nnu = { a = 3 }\n");
        assert!(e.unwrap().build(&d, &ctx()).unwrap_err().to_string().contains("`noise.nu.b`"));
        let e = parse("type = \"student_t\"\nsigma = -2\n").unwrap().build(&d, &ctx()).unwrap_err();
        assert!(e.to_string().contains("`noise.sigma`"), "{e}");
        assert!(parse("type = \"student_t\"\nnu = \"four\"\n").is_err());
        assert!(parse("type = \"student_t\"\ndof = 4\n").unwrap_err().to_string().contains("dof"));
    }

    #[test]
    fn out_of_range_parameters_are_impossible() {
        let d = data();
        let n = StudentT::default().build(&d, &ctx()).unwrap();
        assert_eq!(n.param_names(), vec!["sigma", "nu"]);
        let pred = [0.0; 5];
        assert!(n.ln_likelihood(&d.values, &pred, &[1.0, 3.0]).is_finite());
        for bad in [[1.0, 0.0], [1.0, -2.0], [1.0, f64::INFINITY], [1.0, f64::NAN], [0.0, 3.0], [-1.0, 3.0]] {
            assert_eq!(n.ln_likelihood(&d.values, &pred, &bad), f64::NEG_INFINITY, "{bad:?}");
            assert!(n.simulate(&pred, &bad, &mut crate::rng::stream(1, 0, 0)).is_none(), "{bad:?}");
        }
        assert!(n.simulate(&pred, &[1.0], &mut crate::rng::stream(1, 0, 0)).is_none());
    }

    #[test]
    fn simulated_moments_match_and_repeat() {
        // 40 000 draws around g = 3 with σ = 0.5, ν = 10: mean g, variance σ²ν/(ν−2) and
        // fourth central moment 3σ⁴ν²/((ν−2)(ν−4)). The sample mean is within 4 se of g,
        // se = sqrt(var/n); the sample variance within 4 se of var, se = sqrt((μ₄ − var²)/n).
        let n = 40_000;
        let d = Dataset::new(vec![0.0; n], vec!["y".into(); n], DatasetMeta::default()).unwrap();
        let noise = StudentT::default().build(&d, &ctx()).unwrap();
        let (g, s, nu) = (3.0, 0.5, 10.0);
        let pred = vec![g; n];
        let x = noise.simulate(&pred, &[s, nu], &mut crate::rng::stream(11, 0, 0)).unwrap();
        let var = s * s * nu / (nu - 2.0);
        let mu4 = 3.0 * s.powi(4) * nu * nu / ((nu - 2.0) * (nu - 4.0));
        let mean = x.iter().sum::<f64>() / n as f64;
        let v = x.iter().map(|y| (y - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
        assert!((mean - g).abs() < 4.0 * (var / n as f64).sqrt(), "mean {mean}");
        assert!((v - var).abs() < 4.0 * ((mu4 - var * var) / n as f64).sqrt(), "var {v} vs {var}");
        let again = noise.simulate(&pred, &[s, nu], &mut crate::rng::stream(11, 0, 0)).unwrap();
        assert_eq!(x, again);
    }

    /// The analytic bound from finite-difference derivatives: per output, slope ≈ f′s and
    /// curv ≈ ½f″s² from ln p at g ± s, so sqrt(Σ slope² + 2 curv²) + |Σ curv|.
    fn from_differences(n: &dyn NoiseModel, d: &[f64], pred: &[f64], sd: &[f64], noise: &[f64]) -> f64 {
        let base = n.ln_likelihood(d, pred, noise);
        let (mut sq, mut shift) = (0.0, 0.0);
        for i in 0..pred.len() {
            let mut p = pred.to_vec();
            p[i] += sd[i];
            let up = n.ln_likelihood(d, &p, noise) - base;
            p[i] = pred[i] - sd[i];
            let down = n.ln_likelihood(d, &p, noise) - base;
            let (slope, curv) = (0.5 * (up - down), 0.5 * (up + down));
            sq += slope * slope + 2.0 * curv * curv;
            shift += curv;
        }
        sq.sqrt() + shift.abs()
    }

    #[test]
    fn analytic_error_matches_finite_differences() {
        // Off the data (slopes dominate) and on it (r = 0: only the curvature terms).
        let d = data();
        let n =
            StudentT { groups: Groups::Named("per_channel".into()), ..Default::default() }.build(&d, &ctx()).unwrap();
        let (sd, noise) = ([1e-3, 2e-3, 1e-3, 0.0, 3e-3], [0.7, 0.3, 3.0, 1.5]);
        for pred in [vec![0.5, 0.0, 2.0, 1.0, 0.0], d.values.clone()] {
            let want = from_differences(n.as_ref(), &d.values, &pred, &sd, &noise);
            let got = n.ln_likelihood_error(&d.values, &pred, &sd, &noise);
            assert!((got - want).abs() < 1e-4 * want, "{got} vs {want}");
        }
        assert_eq!(n.ln_likelihood_error(&d.values, &d.values, &sd, &[0.7, 0.3, 0.0, 1.5]), 0.0);
    }
}
