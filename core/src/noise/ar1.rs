//! Stationary AR(1) Gaussian errors per group (`ar1`): each group's residuals r = d − g, in
//! data order, follow r_1 ~ N(0, σ²), r_t | r_{t−1} ~ N(φ r_{t−1}, σ²(1 − φ²)).

use super::{GroupIndex, GroupParam, GroupValue, Groups, NoiseConfig, NoiseModel, NoiseParam, NoiseRole};
use crate::{BuildContext, Dataset, Error};
use serde::{Deserialize, Serialize};

const LN_2PI: f64 = 1.837_877_066_409_345_5;

/// `type = "ar1"`: σ known (`sigma`), relative (`relative = true`: σ = s·β) or estimated;
/// φ known (`phi = 0.5` or per group) or estimated (`phi` / `phi_GROUP`).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Ar1 {
    #[serde(default)]
    pub groups: Groups,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sigma: Option<GroupValue>,
    #[serde(default)]
    pub relative: bool,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub phi: Option<GroupValue>,
}

#[typetag::serde(name = "ar1")]
impl NoiseConfig for Ar1 {
    fn build(&self, data: &Dataset, _ctx: &BuildContext) -> Result<Box<dyn NoiseModel>, Error> {
        Ok(Box::new(Ar1Noise::new(self, data)?))
    }
    fn groups(&self) -> &Groups {
        &self.groups
    }
}

/// AR(1) noise bound to a data set: the groups, σ and φ per group.
#[derive(Debug, Clone)]
pub struct Ar1Noise {
    groups: GroupIndex,
    sigma: GroupParam,
    phi: GroupParam,
    params: Vec<NoiseParam>,
}

impl Ar1Noise {
    /// Bind `cfg` to the data set's channels (and its `meta.beta` for relative σ).
    pub fn new(cfg: &Ar1, data: &Dataset) -> Result<Self, Error> {
        let groups = GroupIndex::new(&cfg.groups, &data.channels)?;
        let sigma = GroupParam::scale(cfg.sigma.as_ref(), cfg.relative, &groups, data)?;
        let phi = match &cfg.phi {
            Some(p) => GroupParam::known(known_phi(p, &groups)?),
            None => GroupParam::estimated("phi", NoiseRole::Other { symbol: "φ".into() }, &groups),
        };
        let params = sigma.params().iter().chain(phi.params()).cloned().collect();
        Ok(Ar1Noise { groups, sigma, phi, params })
    }

    /// σ and φ of every group, `None` if `noise` has the wrong length or a value is out of
    /// range (σ ≤ 0, |φ| ≥ 1, not finite).
    fn values(&self, noise: &[f64]) -> Option<(Vec<f64>, Vec<f64>)> {
        if noise.len() != self.params.len() {
            return None;
        }
        let (a, b) = noise.split_at(self.sigma.len());
        let (sigma, phi) = (self.sigma.values(a), self.phi.values(b));
        let ok = sigma.iter().all(|s| *s > 0.0 && s.is_finite()) && phi.iter().all(|p| p.abs() < 1.0);
        ok.then_some((sigma, phi))
    }
}

/// Known φ per group, each in (−1, 1).
fn known_phi(phi: &GroupValue, groups: &GroupIndex) -> Result<Vec<f64>, Error> {
    let v = phi.per_group(&groups.names, "noise.phi")?;
    match v.iter().find(|p| p.is_nan() || p.abs() >= 1.0) {
        Some(p) => Err(Error::config("noise.phi", format!("must be in (−1, 1), got {p}"))),
        None => Ok(v),
    }
}

/// ln p of one group's residuals (outputs `members` in data order) in O(n).
fn group_ln_p(data: &[f64], pred: &[f64], members: &[usize], sigma: f64, phi: f64) -> f64 {
    let Some((&first, rest)) = members.split_first() else { return 0.0 };
    let r0 = data[first] - pred[first];
    let (mut prev, mut q) = (r0, 0.0);
    for &i in rest {
        let r = data[i] - pred[i];
        let e = r - phi * prev;
        q += e * e;
        prev = r;
    }
    let (v, w, n) = (sigma * sigma, 1.0 - phi * phi, members.len() as f64);
    -0.5 * (r0 * r0 / v + q / (v * w) + n * (LN_2PI + v.ln()) + (n - 1.0) * w.ln())
}

/// The error-bound sums (Σ s²(Pr)², ½ Σ P_ij² s_i² s_j², ½ Σ s² P_ii) of one group, from
/// its tridiagonal precision P (derivation at `ln_likelihood_error` below).
fn group_error_terms(r: &[f64], s: &[f64], sigma: f64, phi: f64) -> [f64; 3] {
    let n = r.len();
    let c = 1.0 / (sigma * sigma * (1.0 - phi * phi));
    let off = -c * phi;
    let diag = |k: usize| match (n, k == 0 || k + 1 == n) {
        (1, _) => 1.0 / (sigma * sigma),
        (_, true) => c,
        _ => c * (1.0 + phi * phi),
    };
    let mut t = [0.0; 3];
    for k in 0..n {
        let (d, s2) = (diag(k), s[k] * s[k]);
        let left = if k > 0 { r[k - 1] } else { 0.0 };
        let right = if k + 1 < n { r[k + 1] } else { 0.0 };
        let pr = d * r[k] + off * (left + right);
        let pair = if k > 0 { 2.0 * off * off * s2 * s[k - 1] * s[k - 1] } else { 0.0 };
        t[0] += s2 * pr * pr;
        t[1] += 0.5 * (d * d * s2 * s2 + pair);
        t[2] += 0.5 * s2 * d;
    }
    t
}

impl NoiseModel for Ar1Noise {
    fn params(&self) -> &[NoiseParam] {
        &self.params
    }

    fn ln_likelihood(&self, data: &[f64], predictions: &[f64], noise: &[f64]) -> f64 {
        let Some((sigma, phi)) = self.values(noise) else { return f64::NEG_INFINITY };
        let groups = self.groups.members.iter().zip(sigma.iter().zip(&phi));
        groups.map(|(m, (&s, &p))| group_ln_p(data, predictions, m, s, p)).sum()
    }

    /// With g = ĝ + ε, ε ~ N(0, diag s²), r = d − ĝ and P = Σ⁻¹ (tridiagonal per group:
    /// c·[1, 1+φ², …, 1+φ², 1] on the diagonal, −cφ beside it, c = 1/(σ²(1−φ²))):
    /// ΔlnL = εᵀPr − ½ εᵀPε, mean −½ Σ s_i² P_ii, variance Σ s_i²(Pr)_i² + ½ Σ_ij P_ij² s_i² s_j²
    /// (the two terms are uncorrelated: odd moments of ε vanish); the bound is sd + |mean|.
    fn ln_likelihood_error(&self, data: &[f64], predictions: &[f64], sd: &[f64], noise: &[f64]) -> f64 {
        let Some((sigma, phi)) = self.values(noise) else { return 0.0 };
        let mut t = [0.0; 3];
        for (m, (&s, &p)) in self.groups.members.iter().zip(sigma.iter().zip(&phi)) {
            let r: Vec<f64> = m.iter().map(|&i| data[i] - predictions[i]).collect();
            let sds: Vec<f64> = m.iter().map(|&i| sd[i]).collect();
            let g = group_error_terms(&r, &sds, s, p);
            t.iter_mut().zip(g).for_each(|(a, b)| *a += b);
        }
        (t[0] + t[1]).sqrt() + t[2]
    }

    /// The recursion in output order: each output draws one standard normal z from `rng`;
    /// a group's first r = σz, the next φ·r_prev + σ√(1−φ²)·z.
    fn simulate(&self, predictions: &[f64], noise: &[f64], rng: &mut crate::Stream) -> Option<Vec<f64>> {
        use rand_distr::Distribution as _;
        let (sigma, phi) = self.values(noise)?;
        let mut prev: Vec<Option<f64>> = vec![None; sigma.len()];
        let mut draw = |g: f64, k: usize| {
            let z: f64 = rand_distr::StandardNormal.sample(rng);
            let r = match prev[k] {
                None => sigma[k] * z,
                Some(p) => phi[k] * p + sigma[k] * (1.0 - phi[k] * phi[k]).sqrt() * z,
            };
            prev[k] = Some(r);
            g + r
        };
        let data: Vec<f64> = predictions.iter().zip(&self.groups.group_of).map(|(g, &k)| draw(*g, k)).collect();
        data.iter().all(|d| d.is_finite()).then_some(data)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::DatasetMeta;
    use crate::noise::GaussianNoise;
    use crate::noise::testing::{ctx, interleaved};
    use rand_distr::{Distribution, StandardNormal};

    fn ar1(groups: &str, phi: Option<f64>) -> Ar1 {
        Ar1 { groups: Groups::Named(groups.into()), phi: phi.map(GroupValue::All), ..Default::default() }
    }

    /// Naive Gauss–Jordan inverse and ln det of a row-major SPD matrix (no pivoting needed).
    fn dense_inverse(a: &[f64], n: usize) -> (Vec<f64>, f64) {
        let (mut m, mut inv, mut ln_det) = (a.to_vec(), vec![0.0; n * n], 0.0);
        (0..n).for_each(|i| inv[i * n + i] = 1.0);
        for p in 0..n {
            let piv = m[p * n + p];
            ln_det += piv.ln();
            for j in 0..n {
                m[p * n + j] /= piv;
                inv[p * n + j] /= piv;
            }
            for i in (0..n).filter(|&i| i != p) {
                let f = m[i * n + p];
                for j in 0..n {
                    m[i * n + j] -= f * m[p * n + j];
                    inv[i * n + j] -= f * inv[p * n + j];
                }
            }
        }
        (inv, ln_det)
    }

    /// The AR(1) covariance σ² φ^|i−j| of n outputs, row-major.
    fn ar1_cov(n: usize, sigma: f64, phi: f64) -> Vec<f64> {
        (0..n * n).map(|k| sigma * sigma * phi.powi((k / n).abs_diff(k % n) as i32)).collect()
    }

    /// ln N(r; 0, Σ) and the error bound, both from the dense Σ⁻¹.
    fn dense_group(r: &[f64], s: &[f64], sigma: f64, phi: f64) -> (f64, [f64; 3]) {
        let n = r.len();
        let (p, ln_det) = dense_inverse(&ar1_cov(n, sigma, phi), n);
        let pr: Vec<f64> = (0..n).map(|i| (0..n).map(|j| p[i * n + j] * r[j]).sum()).collect();
        let quad: f64 = (0..n).map(|i| r[i] * pr[i]).sum();
        let lin = (0..n).map(|i| s[i] * s[i] * pr[i] * pr[i]).sum();
        let pp = (0..n * n).map(|k| 0.5 * (p[k] * s[k / n] * s[k % n]).powi(2)).sum();
        let shift = (0..n).map(|i| 0.5 * s[i] * s[i] * p[i * n + i]).sum();
        (-0.5 * (quad + ln_det + n as f64 * LN_2PI), [lin, pp, shift])
    }

    /// The dense ln p and error bound of the interleaved data set's groups b (every third
    /// output from 0) and a, at (σ_b, σ_a, φ_b, φ_a).
    fn dense(d: &Dataset, pred: &[f64], sd: &[f64], v: [f64; 4]) -> (f64, f64) {
        let (mut lp, mut t) = (0.0, [0.0; 3]);
        for (k, (sigma, phi)) in [(v[0], v[2]), (v[1], v[3])].into_iter().enumerate() {
            let idx: Vec<usize> = (0..d.len()).filter(|i| (i % 3 == 0) == (k == 0)).collect();
            let r: Vec<f64> = idx.iter().map(|&i| d.values[i] - pred[i]).collect();
            let s: Vec<f64> = idx.iter().map(|&i| sd[i]).collect();
            let (l, g) = dense_group(&r, &s, sigma, phi);
            lp += l;
            t.iter_mut().zip(g).for_each(|(a, b)| *a += b);
        }
        (lp, (t[0] + t[1]).sqrt() + t[2])
    }

    #[test]
    fn ln_p_and_error_bound_match_dense_computation_per_channel() {
        let (d, pred) = interleaved(20, 1);
        let n = ar1("per_channel", None).build(&d, &ctx()).unwrap();
        assert_eq!(n.param_names(), ["sigma_b", "sigma_a", "phi_b", "phi_a"]);
        let phi_a =
            NoiseParam {
                name: "phi_a".into(), group: Some("a".into()), role: NoiseRole::Other { symbol: "φ".into() }
            };
        assert_eq!(n.params()[3], phi_a);
        assert_eq!(n.params()[0].role, NoiseRole::Sigma);
        let sd: Vec<f64> = (0..d.len()).map(|i| 0.05 + 0.01 * (i % 7) as f64).collect();
        let v = [0.7, 1.3, -0.4, 0.8];
        let (want, want_bound) = dense(&d, &pred, &sd, v);
        let got = n.ln_likelihood(&d.values, &pred, &v);
        assert!((got - want).abs() < 1e-9 * want.abs(), "{got} vs {want}");
        let bound = n.ln_likelihood_error(&d.values, &pred, &sd, &v);
        assert!((bound - want_bound).abs() < 1e-9 * want_bound, "{bound} vs {want_bound}");
        let swapped = n.ln_likelihood(&d.values, &pred, &[1.3, 0.7, 0.8, -0.4]);
        assert!((swapped - want).abs() > 1e-3, "group order must matter");
    }

    #[test]
    fn relative_and_known_parameters_name_what_is_estimated() {
        let (d, _) = interleaved(4, 2);
        let cfg = Ar1 { relative: true, ..ar1("per_channel", Some(0.3)) };
        let n = cfg.build(&d, &ctx()).unwrap();
        assert_eq!(n.param_names(), ["s_b", "s_a"]);
        assert_eq!(n.params()[0].role, NoiseRole::RelativeSigma);
        let known = Ar1 { sigma: Some(GroupValue::All(0.5)), ..ar1("all", None) }.build(&d, &ctx()).unwrap();
        assert_eq!(known.param_names(), ["phi"]);
        assert_eq!(known.params()[0].group, None);
    }

    #[test]
    fn out_of_range_parameters() {
        let (d, pred) = interleaved(4, 3);
        let n = ar1("all", None).build(&d, &ctx()).unwrap();
        for bad in [[1.0, 1.0], [1.0, -1.0], [0.0, 0.5], [-1.0, 0.5], [1.0, f64::NAN]] {
            assert_eq!(n.ln_likelihood(&d.values, &pred, &bad), f64::NEG_INFINITY, "{bad:?}");
        }
        assert!(n.ln_likelihood(&d.values, &pred, &[1.0, 0.99]).is_finite());
        let e = ar1("all", Some(1.5)).build(&d, &ctx()).unwrap_err().to_string();
        assert!(e.contains("noise.phi") && e.contains("must be in (−1, 1), got 1.5"), "{e}");
        let both = Ar1 { sigma: Some(GroupValue::All(1.0)), relative: true, ..ar1("all", None) };
        assert!(both.build(&d, &ctx()).unwrap_err().to_string().contains("noise.sigma"));
    }

    #[test]
    fn simulated_series_has_the_variance_and_lag_one_correlation() {
        // One series of n = 40 000, σ = 2, φ = 0.6. Standard errors (large-n AR(1) results):
        // sample variance 2σ⁴(1+φ²)/((1−φ²)n) (Bartlett), lag-1 autocorrelation (1−φ²)/n.
        let len = 40_000;
        let d = Dataset::new(vec![0.0; len], vec!["x".into(); len], DatasetMeta::default()).unwrap();
        let n = ar1("all", None).build(&d, &ctx()).unwrap();
        let pred: Vec<f64> = (0..len).map(|i| (i % 10) as f64).collect();
        let (sigma, phi, nf) = (2.0f64, 0.6f64, len as f64);
        let sim = n.simulate(&pred, &[sigma, phi], &mut crate::rng::stream(7, 0, 0)).unwrap();
        let r: Vec<f64> = sim.iter().zip(&pred).map(|(a, b)| a - b).collect();
        let var = r.iter().map(|x| x * x).sum::<f64>() / nf;
        let rho = r.windows(2).map(|w| w[0] * w[1]).sum::<f64>() / (nf * var);
        let se_var = (2.0 * sigma.powi(4) * (1.0 + phi * phi) / ((1.0 - phi * phi) * nf)).sqrt();
        let se_rho = ((1.0 - phi * phi) / nf).sqrt();
        assert!((var - sigma * sigma).abs() < 4.0 * se_var, "variance {var}");
        assert!((rho - phi).abs() < 4.0 * se_rho, "lag-1 correlation {rho}");
        let again = n.simulate(&pred, &[sigma, phi], &mut crate::rng::stream(7, 0, 0)).unwrap();
        assert_eq!(sim, again);
        assert!(n.simulate(&pred, &[sigma, 1.0], &mut crate::rng::stream(7, 0, 0)).is_none());
        assert!(n.simulate(&pred, &[sigma], &mut crate::rng::stream(7, 0, 0)).is_none());
    }

    #[test]
    fn error_bound_is_the_gaussian_one_at_phi_zero() {
        let (d, pred) = interleaved(30, 4);
        let sd: Vec<f64> = (0..d.len()).map(|i| 0.1 + 0.02 * (i % 5) as f64).collect();
        let a = ar1("per_channel", Some(0.0)).build(&d, &ctx()).unwrap();
        let g = GaussianNoise::new(&Groups::Named("per_channel".into()), false, &d).unwrap();
        let (x, y) = (
            a.ln_likelihood_error(&d.values, &pred, &sd, &[0.8, 1.2]),
            g.ln_likelihood_error(&d.values, &pred, &sd, &[0.8, 1.2]),
        );
        assert!((x - y).abs() < 1e-12 * y, "{x} vs {y}");
        let (x, y) = (a.ln_likelihood(&d.values, &pred, &[0.8, 1.2]), g.ln_likelihood(&d.values, &pred, &[0.8, 1.2]));
        assert!((x - y).abs() < 1e-12 * y.abs(), "{x} vs {y}");
    }

    #[test]
    fn error_bound_covers_most_observed_changes() {
        // ΔlnL ≈ N(μ, sd²) with μ < 0, and the bound is sd + |μ|: it covers ΔlnL when
        // −1 ≤ Z ≤ 1 + 2|μ|/sd, i.e. 68 % to 84 % of draws (here |μ|/sd ≈ 0.5: about 81 %).
        // With 200 draws (binomial se ≈ 3 %) the share must lie in [70 %, 95 %], and the
        // bound must be within 20 % of the observed sd + |mean| (their se: about 6 %).
        let len = 200;
        let d0 = Dataset::new(vec![0.0; len], vec!["x".into(); len], DatasetMeta::default()).unwrap();
        let n = ar1("all", None).build(&d0, &ctx()).unwrap();
        let (pred, noise) = (vec![0.0; len], [1.0, 0.6]);
        let mut rng = crate::rng::stream(11, 0, 0);
        let data = n.simulate(&pred, &noise, &mut rng).unwrap();
        let sd = vec![0.05; len];
        let bound = n.ln_likelihood_error(&data, &pred, &sd, &noise);
        let base = n.ln_likelihood(&data, &pred, &noise);
        let delta: Vec<f64> = (0..200)
            .map(|_| {
                let p: Vec<f64> =
                    sd.iter().map(|s| s * Distribution::<f64>::sample(&StandardNormal, &mut rng)).collect();
                n.ln_likelihood(&data, &p, &noise) - base
            })
            .collect();
        let share = delta.iter().filter(|x| x.abs() <= bound).count() as f64 / 200.0;
        assert!((0.70..=0.95).contains(&share), "covered {share}");
        let mean = delta.iter().sum::<f64>() / 200.0;
        let sdv = (delta.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / 199.0).sqrt();
        assert!((bound / (sdv + mean.abs()) - 1.0).abs() < 0.2, "bound {bound}, observed sd {sdv}, mean {mean}");
    }

    #[test]
    fn toml_spellings() {
        let (d, _) = interleaved(2, 5);
        let text = "type = \"ar1\"\ngroups = \"per_channel\"\nrelative = true\nphi = { a = 0.5, b = -0.2 }\n";
        let cfg: Box<dyn NoiseConfig> = toml::from_str(text).unwrap();
        assert_eq!(cfg.groups(), &Groups::Named("per_channel".into()));
        assert_eq!(cfg.build(&d, &ctx()).unwrap().param_names(), ["s_b", "s_a"]);
        let cfg: Box<dyn NoiseConfig> = toml::from_str("type = \"ar1\"\nsigma = 0.1\n").unwrap();
        assert_eq!(cfg.build(&d, &ctx()).unwrap().param_names(), ["phi"]);
        let cfg: Box<dyn NoiseConfig> =
            toml::from_str("type = \"ar1\"\nphi = { a = 0.5 }\ngroups = \"per_channel\"\n").unwrap();
        assert!(cfg.build(&d, &ctx()).unwrap_err().to_string().contains("noise.phi.b"));
        assert!(toml::from_str::<Box<dyn NoiseConfig>>("type = \"ar1\"\nrho = 0.5\n").is_err());
    }
}
