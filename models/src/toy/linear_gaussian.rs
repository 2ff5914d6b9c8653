//! `linear_gaussian`: outputs y = X θ for a fixed design matrix X.
//!
//! ```toml
//! [model]
//! type = "linear_gaussian"
//! design = [[1.0, 0.5], [0.3, -1.0], [1.0, 1.0]]   # or design_file = "X.csv"
//! names = ["a", "b"]          # optional; default theta1, theta2, …
//! channels = "y"              # optional; one name for all outputs, or one per output
//! nominal = [0.5, -0.2]       # optional; the "true" θ for synthetic data
//! ```
//!
//! With `[noise] type = "gaussian_known"` and normal priors the posterior is Gaussian and
//! the evidence closed-form: [`analytic_posterior`].

use super::{Analytic, Channels, check_finite, default_names, param_names, section};
use faer::linalg::solvers::{DenseSolveCore, Solve};
use faer::{Mat, Side};
use pisces_core::{
    BuildContext, Dataset, ForwardModel, ModelConfig, ModelError, OutputLayout, Univariate, noise::GaussianKnown,
};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The `[model]` table of `type = "linear_gaussian"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinearGaussianConfig {
    /// Design matrix rows, one per output (inline).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub design: Option<Vec<Vec<f64>>>,
    /// Design matrix as a CSV file of numbers (one row per output; `#` starts a comment;
    /// an optional first row of parameter names), relative to the configuration file.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub design_file: Option<PathBuf>,
    /// Parameter names (default: the CSV header, else theta1, theta2, …).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub names: Option<Vec<String>>,
    /// Output channel names: one for all outputs (default `y`) or one per output.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub channels: Option<Channels>,
    /// Nominal parameter values (for synthetic data).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub nominal: Option<Vec<f64>>,
}

/// A linear forward model y = X θ (also the polynomial classes).
#[derive(Debug, Clone, PartialEq)]
pub struct LinearModel {
    names: Vec<String>,
    channels: Vec<String>,
    /// Row-major n × p.
    design: Vec<f64>,
    n_params: usize,
    nominal: Option<Vec<f64>>,
}

impl LinearModel {
    /// A checked linear model: `design` has one row per output, all of length `names.len()`.
    /// `field` names the design in messages.
    pub fn new(
        field: &str,
        design: &[Vec<f64>],
        names: Vec<String>,
        channels: Vec<String>,
        nominal: Option<Vec<f64>>,
    ) -> Result<Self, ModelError> {
        let p = names.len();
        if design.is_empty() {
            return Err(ModelError::config(field, "no rows: the model needs at least one output"));
        }
        if p == 0 {
            return Err(ModelError::config(field, "no columns: the model needs at least one parameter"));
        }
        let mut flat = Vec::with_capacity(design.len() * p);
        for (i, row) in design.iter().enumerate() {
            if row.len() != p {
                return Err(ModelError::config(
                    field,
                    format!("row {} has {} entries, but row 1 (and the parameter count) has {p}", i + 1, row.len()),
                ));
            }
            check_finite(field, row, |j| format!("entry ({}, {})", i + 1, j + 1))?;
            flat.extend_from_slice(row);
        }
        if channels.len() != design.len() {
            return Err(ModelError::config(
                "channels",
                format!("{} channels for {} outputs", channels.len(), design.len()),
            ));
        }
        if let Some(nom) = &nominal {
            if nom.len() != p {
                return Err(ModelError::config("nominal", format!("{} values for {p} parameters", nom.len())));
            }
            check_finite("nominal", nom, |j| format!("value {}", j + 1))?;
        }
        Ok(LinearModel { names, channels, design: flat, n_params: p, nominal })
    }

    /// The design matrix, one row per output.
    pub fn design(&self) -> Vec<Vec<f64>> {
        self.design.chunks(self.n_params).map(<[f64]>::to_vec).collect()
    }
}

impl ForwardModel for LinearModel {
    fn param_names(&self) -> Vec<String> {
        self.names.clone()
    }
    fn layout(&self) -> OutputLayout {
        OutputLayout { channels: self.channels.clone() }
    }
    fn evaluate(&self, params: &[f64]) -> Result<Vec<f64>, ModelError> {
        if params.len() != self.n_params {
            return Err(ModelError::Dimension { expected: self.n_params, got: params.len() });
        }
        Ok(self.design.chunks(self.n_params).map(|row| row.iter().zip(params).map(|(a, b)| a * b).sum()).collect())
    }
    fn nominal(&self) -> Option<Vec<f64>> {
        self.nominal.clone()
    }
}

/// Read a design CSV: numeric rows, `#` comments, an optional header row of names.
fn read_design(ctx: &BuildContext, path: &Path) -> Result<(Vec<Vec<f64>>, Option<Vec<String>>), ModelError> {
    let field = "design_file";
    let text = ctx
        .read_to_string(path)
        .map_err(|e| ModelError::config(field, format!("cannot read {}: {e}", path.display())))?;
    let mut rdr = csv::ReaderBuilder::new()
        .has_headers(false)
        .comment(Some(b'#'))
        .trim(csv::Trim::All)
        .flexible(true)
        .from_reader(text.as_bytes());
    let mut rows = Vec::new();
    let mut header = None;
    for (i, rec) in rdr.records().enumerate() {
        let rec = rec.map_err(|e| ModelError::config(field, format!("{}: {e}", path.display())))?;
        if rec.iter().all(str::is_empty) {
            continue;
        }
        let parsed: Result<Vec<f64>, _> = rec.iter().map(str::parse::<f64>).collect();
        match parsed {
            Ok(row) => rows.push(row),
            Err(_) if i == 0 => header = Some(rec.iter().map(str::to_string).collect()),
            Err(e) => {
                return Err(ModelError::config(
                    field,
                    format!("{}: record {}: not a number ({e})", path.display(), i + 1),
                ));
            }
        }
    }
    Ok((rows, header))
}

impl LinearGaussianConfig {
    /// Validate and build the concrete model.
    pub fn build_linear(&self, ctx: &BuildContext) -> Result<LinearModel, ModelError> {
        let (design, header) = match (&self.design, &self.design_file) {
            (Some(_), Some(_)) => return Err(ModelError::config("design", "give `design` or `design_file`, not both")),
            (None, None) => return Err(ModelError::config("design", "missing: give `design` (rows) or `design_file`")),
            (Some(d), None) => (d.clone(), None),
            (None, Some(f)) => read_design(ctx, &ctx.resolve(f))?,
        };
        let field = if self.design.is_some() { "design" } else { "design_file" };
        if design.is_empty() {
            return Err(ModelError::config(field, "no rows: the model needs at least one output"));
        }
        let p = design.first().map_or(0, Vec::len);
        if p == 0 {
            return Err(ModelError::config(field, "no columns: the model needs at least one parameter"));
        }
        let default = match header {
            Some(h) if h.len() == p => h,
            _ => default_names("theta", p),
        };
        let names = param_names("names", self.names.as_ref(), p, default)?;
        let channels = Channels::expand(self.channels.as_ref(), "channels", design.len())?;
        LinearModel::new(field, &design, names, channels, self.nominal.clone())
    }
}

#[typetag::serde(name = "linear_gaussian")]
impl ModelConfig for LinearGaussianConfig {
    fn build(&self, ctx: &BuildContext) -> Result<Box<dyn ForwardModel>, ModelError> {
        Ok(Box::new(self.build_linear(ctx)?))
    }
}

/// A Gaussian posterior N(mean, cov) with its log-evidence.
#[derive(Debug, Clone, PartialEq)]
pub struct GaussianPosterior {
    pub mean: Vec<f64>,
    /// Row-major p × p.
    pub cov: Vec<Vec<f64>>,
    /// ln p(y) = ln N(y; X m, Σ + X S Xᵀ).
    pub log_evidence: f64,
}

/// The exact posterior and log-evidence of y = X θ + ε, ε ~ N(0, diag(σ²)),
/// θ ~ N(m, diag(s²)).
///
/// Computed in whitened coordinates θ = m + s∘z, B = diag(1/σ) X diag(s), r = (y − X m)/σ:
/// the posterior precision of z is P = I + BᵀB (eigenvalues ≥ 1, so the Cholesky factor
/// P = L Lᵀ is well conditioned), z̄ = P⁻¹ Bᵀ r, and
/// ln Z = −n/2 ln 2π − Σ ln σᵢ − Σ ln Lⱼⱼ − ½ (|r − B z̄|² + |z̄|²),
/// using |I + B Bᵀ| = |P| and rᵀ(I + B Bᵀ)⁻¹ r = min_z |r − B z|² + |z|² (a sum of
/// non-negative terms, free of cancellation).
pub fn analytic_posterior(
    design: &[Vec<f64>],
    sigma: &[f64],
    y: &[f64],
    prior_mean: &[f64],
    prior_sd: &[f64],
) -> Result<GaussianPosterior, ModelError> {
    let n = design.len();
    let p = prior_mean.len();
    if n == 0 {
        return Err(ModelError::config("design", "no rows"));
    }
    if p == 0 {
        return Err(ModelError::config("prior_mean", "no parameters"));
    }
    if let Some(i) = design.iter().position(|r| r.len() != p) {
        return Err(ModelError::config(
            "design",
            format!("row {} has {} entries, expected {p}", i + 1, design[i].len()),
        ));
    }
    if sigma.len() != n {
        return Err(ModelError::config("sigma", format!("{} values for {n} outputs", sigma.len())));
    }
    if y.len() != n {
        return Err(ModelError::config("y", format!("{} values for {n} outputs", y.len())));
    }
    if prior_sd.len() != p {
        return Err(ModelError::config("prior_sd", format!("{} values for {p} parameters", prior_sd.len())));
    }
    for (i, row) in design.iter().enumerate() {
        check_finite("design", row, |j| format!("entry ({}, {})", i + 1, j + 1))?;
    }
    check_finite("y", y, |i| format!("value {}", i + 1))?;
    check_finite("prior_mean", prior_mean, |i| format!("value {}", i + 1))?;
    if let Some(i) = sigma.iter().position(|s| !(s.is_finite() && *s > 0.0)) {
        return Err(ModelError::config("sigma", format!("value {} is {} (must be finite and > 0)", i + 1, sigma[i])));
    }
    if let Some(i) = prior_sd.iter().position(|s| !(s.is_finite() && *s > 0.0)) {
        return Err(ModelError::config(
            "prior_sd",
            format!("value {} is {} (must be finite and > 0)", i + 1, prior_sd[i]),
        ));
    }

    let b = Mat::<f64>::from_fn(n, p, |i, j| design[i][j] * prior_sd[j] / sigma[i]);
    let r: Vec<f64> =
        (0..n).map(|i| (y[i] - design[i].iter().zip(prior_mean).map(|(x, m)| x * m).sum::<f64>()) / sigma[i]).collect();
    let prec = Mat::<f64>::from_fn(p, p, |j, k| {
        let btb: f64 = (0..n).map(|i| b[(i, j)] * b[(i, k)]).sum();
        btb + if j == k { 1.0 } else { 0.0 }
    });
    let llt = prec
        .llt(Side::Lower)
        .map_err(|e| ModelError::Evaluation(format!("posterior precision is not positive definite: {e:?}")))?;
    let btr = Mat::<f64>::from_fn(p, 1, |j, _| (0..n).map(|i| b[(i, j)] * r[i]).sum());
    let zbar = llt.solve(&btr);
    let l = llt.L();
    let ln_det_half: f64 = (0..p).map(|j| l[(j, j)].ln()).sum();
    let resid2: f64 = (0..n)
        .map(|i| {
            let fit: f64 = (0..p).map(|j| b[(i, j)] * zbar[(j, 0)]).sum();
            (r[i] - fit).powi(2)
        })
        .sum();
    let z2: f64 = (0..p).map(|j| zbar[(j, 0)].powi(2)).sum();
    let ln_sigma: f64 = sigma.iter().map(|s| s.ln()).sum();
    let log_evidence =
        -0.5 * n as f64 * (2.0 * std::f64::consts::PI).ln() - ln_sigma - ln_det_half - 0.5 * (resid2 + z2);

    let pinv = llt.inverse();
    let mean = (0..p).map(|j| prior_mean[j] + prior_sd[j] * zbar[(j, 0)]).collect();
    let cov = (0..p)
        .map(|j| (0..p).map(|k| prior_sd[j] * prior_sd[k] * 0.5 * (pinv[(j, k)] + pinv[(k, j)])).collect())
        .collect();
    if !log_evidence.is_finite() {
        return Err(ModelError::Evaluation(format!("log-evidence is {log_evidence}")));
    }
    Ok(GaussianPosterior { mean, cov, log_evidence })
}

/// Known σ of every output, from a `gaussian_known` noise table and the output channels.
pub fn known_sigmas(noise: &GaussianKnown, channels: &[String]) -> Result<Vec<f64>, ModelError> {
    let (names, group_of) =
        noise.groups.assign(channels).map_err(|e| ModelError::config("noise.groups", e.to_string()))?;
    let per_group =
        noise.sigma.per_group(&names, "noise.sigma").map_err(|e| ModelError::config("noise", e.to_string()))?;
    Ok(group_of.into_iter().map(|g| per_group[g]).collect())
}

/// The exact reference for a `linear_gaussian` or `polynomial` problem table
/// (`[model]`, `[noise] type = "gaussian_known"`, `[data]`, normal `[prior.*]`).
pub fn analytic_from_config(table: &toml::Table, ctx: &BuildContext) -> Result<super::Analytic, ModelError> {
    let kind = table.get("model").and_then(|m| m.get("type")).and_then(|t| t.as_str()).unwrap_or_default();
    let model: LinearModel = match kind {
        "linear_gaussian" => section::<LinearGaussianConfig>(table, "model")?.build_linear(ctx)?,
        "polynomial" => section::<super::polynomial::PolynomialConfig>(table, "model")?.build_linear()?,
        other => return Err(ModelError::config("model.type", format!("`{other}` is not a linear-Gaussian model"))),
    };
    let mut noise =
        table.get("noise").and_then(|n| n.as_table()).cloned().ok_or_else(|| ModelError::config("noise", "missing"))?;
    if noise.remove("type").as_ref().and_then(|t| t.as_str()) != Some("gaussian_known") {
        return Err(ModelError::config("noise", "the analytic posterior needs `type = \"gaussian_known\"` noise"));
    }
    let noise: GaussianKnown = toml::Value::Table(noise)
        .try_into()
        .map_err(|e: toml::de::Error| ModelError::config("noise", e.message().to_string()))?;
    let file = table
        .get("data")
        .and_then(|d| d.get("file"))
        .and_then(|f| f.as_str())
        .ok_or_else(|| ModelError::config("data.file", "missing"))?;
    let path = ctx.resolve(Path::new(file));
    let data = Dataset::read(&path).map_err(|e| ModelError::config("data.file", e.to_string()))?;
    data.check_layout(&model.layout(), &path).map_err(|e| ModelError::config("data.file", e.to_string()))?;
    let sigma = known_sigmas(&noise, &data.channels)?;
    let priors = super::priors(table)?;
    let names = model.param_names();
    let (mut m, mut s) = (Vec::new(), Vec::new());
    for n in &names {
        match priors.get(n) {
            Some(Univariate::Normal { mean, sd }) => {
                m.push(*mean);
                s.push(*sd);
            }
            Some(other) => {
                return Err(ModelError::config(
                    format!("prior.{n}"),
                    format!("the analytic posterior needs a normal prior, got {other:?}"),
                ));
            }
            None => return Err(ModelError::config(format!("prior.{n}"), "missing")),
        }
    }
    let post = analytic_posterior(&model.design(), &sigma, &data.values, &m, &s)?;
    Ok(Analytic { names, mean: post.mean, cov: post.cov, log_evidence: post.log_evidence, modes: None })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ln_norm(x: f64, m: f64, s: f64) -> f64 {
        super::super::ln_normal(x, m, s)
    }

    /// Brute force: ∫ L π on a grid (trapezoid in each dimension) over ±10 prior sd.
    fn grid(
        design: &[Vec<f64>],
        sigma: &[f64],
        y: &[f64],
        m: &[f64],
        s: &[f64],
        k: usize,
    ) -> (f64, Vec<f64>, Vec<Vec<f64>>) {
        let p = m.len();
        let axes: Vec<Vec<f64>> =
            (0..p).map(|j| (0..=k).map(|i| m[j] - 10.0 * s[j] + 20.0 * s[j] * i as f64 / k as f64).collect()).collect();
        let h: Vec<f64> = (0..p).map(|j| 20.0 * s[j] / k as f64).collect();
        let (mut z, mut s1, mut s2) = (0.0, vec![0.0; p], vec![vec![0.0; p]; p]);
        let mut idx = vec![0usize; p];
        loop {
            let th: Vec<f64> = (0..p).map(|j| axes[j][idx[j]]).collect();
            let mut lw: f64 = (0..p).map(|j| ln_norm(th[j], m[j], s[j]) + h[j].ln()).sum();
            for j in 0..p {
                if idx[j] == 0 || idx[j] == k {
                    lw += 0.5f64.ln();
                }
            }
            for i in 0..y.len() {
                let mu: f64 = design[i].iter().zip(&th).map(|(a, b)| a * b).sum();
                lw += ln_norm(y[i], mu, sigma[i]);
            }
            let w = lw.exp();
            z += w;
            for a in 0..p {
                s1[a] += w * th[a];
                for b in 0..p {
                    s2[a][b] += w * th[a] * th[b];
                }
            }
            let mut j = 0;
            loop {
                idx[j] += 1;
                if idx[j] <= k {
                    break;
                }
                idx[j] = 0;
                j += 1;
                if j == p {
                    let mean: Vec<f64> = s1.iter().map(|v| v / z).collect();
                    let cov = (0..p).map(|a| (0..p).map(|b| s2[a][b] / z - mean[a] * mean[b]).collect()).collect();
                    return (z.ln(), mean, cov);
                }
            }
        }
    }

    #[test]
    fn one_dimensional_matches_grid() {
        let design = vec![vec![1.0], vec![2.0], vec![-0.5]];
        let (sigma, y) = (vec![0.5, 1.0, 0.3], vec![0.7, 1.9, -0.2]);
        let (m, s) = (vec![0.3], vec![2.0]);
        let a = analytic_posterior(&design, &sigma, &y, &m, &s).unwrap();
        let (lz, mean, cov) = grid(&design, &sigma, &y, &m, &s, 20_000);
        assert!((a.log_evidence - lz).abs() < 1e-8, "{} vs {lz}", a.log_evidence);
        assert!((a.mean[0] - mean[0]).abs() < 1e-8);
        assert!((a.cov[0][0] - cov[0][0]).abs() < 1e-8);
    }

    #[test]
    fn two_dimensional_matches_grid() {
        let design = vec![vec![1.0, 0.5], vec![0.3, -1.0], vec![1.0, 1.0], vec![-0.7, 0.2]];
        let sigma = vec![0.5, 0.5, 0.8, 0.4];
        let y = vec![1.1, -0.4, 1.7, -0.9];
        let (m, s) = (vec![0.5, -0.2], vec![1.5, 0.8]);
        let a = analytic_posterior(&design, &sigma, &y, &m, &s).unwrap();
        let (lz, mean, cov) = grid(&design, &sigma, &y, &m, &s, 1500);
        assert!((a.log_evidence - lz).abs() < 1e-6, "{} vs {lz}", a.log_evidence);
        for j in 0..2 {
            assert!((a.mean[j] - mean[j]).abs() < 1e-6, "mean {j}: {} vs {}", a.mean[j], mean[j]);
            for k in 0..2 {
                assert!((a.cov[j][k] - cov[j][k]).abs() < 1e-6, "cov {j}{k}: {} vs {}", a.cov[j][k], cov[j][k]);
            }
        }
    }

    /// ln Z against the direct n × n marginal N(y; X m, Σ + X S Xᵀ), at a scale where a naive
    /// determinant would over/underflow (σ = 1e-3, 40 outputs, 6 parameters).
    #[test]
    fn evidence_matches_marginal_likelihood_at_extreme_scales() {
        let (n, p) = (40, 6);
        let design: Vec<Vec<f64>> = (0..n)
            .map(|i| {
                (0..p).map(|j| ((i * 7 + j * 3) as f64 * 0.37).sin() + if i % p == j { 1.0 } else { 0.0 }).collect()
            })
            .collect();
        let sigma = vec![1e-3; n];
        let truth: Vec<f64> = (0..p).map(|j| 0.3 * j as f64 - 0.5).collect();
        let y: Vec<f64> = (0..n)
            .map(|i| design[i].iter().zip(&truth).map(|(a, b)| a * b).sum::<f64>() + 1e-3 * ((i as f64) * 1.7).cos())
            .collect();
        let (m, s) = (vec![0.0; p], vec![3.0; p]);
        let a = analytic_posterior(&design, &sigma, &y, &m, &s).unwrap();
        let c = Mat::<f64>::from_fn(n, n, |i, k| {
            let xsx: f64 = (0..p).map(|j| design[i][j] * s[j] * s[j] * design[k][j]).sum();
            xsx + if i == k { sigma[i] * sigma[i] } else { 0.0 }
        });
        let llt = c.llt(Side::Lower).unwrap();
        let rr = Mat::<f64>::from_fn(n, 1, |i, _| y[i]);
        let sol = llt.solve(&rr);
        let quad: f64 = (0..n).map(|i| y[i] * sol[(i, 0)]).sum();
        let ld: f64 = (0..n).map(|i| llt.L()[(i, i)].ln()).sum();
        let direct = -0.5 * n as f64 * (2.0 * std::f64::consts::PI).ln() - ld - 0.5 * quad;
        assert!((a.log_evidence - direct).abs() < 1e-6 * direct.abs().max(1.0), "{} vs {direct}", a.log_evidence);
        for j in 0..p {
            assert!((a.mean[j] - truth[j]).abs() < 1e-2, "mean {j}: {}", a.mean[j]);
        }
    }

    #[test]
    fn config_errors_name_the_field() {
        let ctx = BuildContext::default();
        let cfg = |design: Vec<Vec<f64>>| LinearGaussianConfig {
            design: Some(design),
            design_file: None,
            names: None,
            channels: None,
            nominal: None,
        };
        let e = cfg(vec![vec![1.0, 2.0], vec![1.0]]).build_linear(&ctx).unwrap_err().to_string();
        assert!(e.contains("`design`") && e.contains("row 2"), "{e}");
        let e = cfg(vec![]).build_linear(&ctx).unwrap_err().to_string();
        assert!(e.contains("`design`") && e.contains("no rows"), "{e}");
        let e = cfg(vec![vec![1.0, f64::NAN]]).build_linear(&ctx).unwrap_err().to_string();
        assert!(e.contains("entry (1, 2)") && e.contains("NaN"), "{e}");
        let mut c = cfg(vec![vec![1.0, 2.0]]);
        c.names = Some(vec!["a".into()]);
        let e = c.build_linear(&ctx).unwrap_err().to_string();
        assert!(e.contains("`names`") && e.contains("1 names"), "{e}");
        c.names = Some(vec!["a".into(), "a".into()]);
        assert!(c.build_linear(&ctx).unwrap_err().to_string().contains("named twice"));
        let mut c = cfg(vec![vec![1.0, 2.0]]);
        c.channels = Some(Channels::Each(vec!["u".into(), "v".into()]));
        assert!(c.build_linear(&ctx).unwrap_err().to_string().contains("`channels`"));
        let mut c = cfg(vec![vec![1.0, 2.0]]);
        c.design_file = Some("x.csv".into());
        assert!(c.build_linear(&ctx).unwrap_err().to_string().contains("not both"));
        let e = analytic_posterior(&[vec![1.0]], &[0.0], &[1.0], &[0.0], &[1.0]).unwrap_err().to_string();
        assert!(e.contains("`sigma`"), "{e}");
    }

    #[test]
    fn design_file_with_header_and_typetag_config() {
        let dir = std::env::temp_dir().join(format!("pisces-toy-lg-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("X.csv"), "# a design\nalpha, beta\n1.0, 0.5\n0.25, -1\n").unwrap();
        let t: toml::Table =
            "type = \"linear_gaussian\"\ndesign_file = \"X.csv\"\nchannels = [\"u\", \"v\"]\n".parse().unwrap();
        let cfg: Box<dyn ModelConfig> = toml::Value::Table(t).try_into().unwrap();
        let m = cfg.build(&BuildContext::new(dir.clone())).unwrap();
        assert_eq!(m.param_names(), vec!["alpha", "beta"]);
        assert_eq!(m.layout().channels, vec!["u", "v"]);
        assert_eq!(m.evaluate(&[2.0, 4.0]).unwrap(), vec![4.0, -3.5]);
        assert!(matches!(m.evaluate(&[1.0]), Err(ModelError::Dimension { expected: 2, got: 1 })));
        std::fs::write(dir.join("bad.csv"), "1, 2\n3, x\n").unwrap();
        let c = LinearGaussianConfig {
            design: None,
            design_file: Some("bad.csv".into()),
            names: None,
            channels: None,
            nominal: None,
        };
        let e = c.build_linear(&BuildContext::new(dir.clone())).unwrap_err().to_string();
        assert!(e.contains("design_file") && e.contains("record 2"), "{e}");
        let t: toml::Table = "type = \"linear_gaussian\"\ndesign = [[1.0]]\ndesgin_file = \"x\"\n".parse().unwrap();
        let r: Result<Box<dyn ModelConfig>, _> = toml::Value::Table(t).try_into();
        assert!(r.unwrap_err().to_string().contains("desgin_file"), "unknown fields must be rejected");
    }
}
