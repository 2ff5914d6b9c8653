//! Toy validation models with exact posteriors and evidences.
//!
//! - [`linear_gaussian`]: y = X θ; with known Gaussian noise and normal priors the posterior
//!   and evidence are closed-form ([`linear_gaussian::analytic_posterior`]).
//! - [`polynomial`]: nested classes of polynomials in x (a linear-Gaussian model with a
//!   Vandermonde design), for model comparison by evidence.
//! - [`mixture`]: a Gaussian-mixture target (`[target] type = "gaussian_mixture"`) with exact
//!   evidence, moments and mode weights under a uniform box prior.
//! - [`banana`]: a twisted Gaussian target (`[target] type = "banana"`) with exact moments.
//!
//! [`analytic`] reads a whole problem configuration (the same TOML a run uses) and returns
//! the exact reference for it, so a validation case can be posed in a config file alone.

pub mod banana;
pub mod linear_gaussian;
pub mod mixture;
pub mod polynomial;

use pisces_core::{BuildContext, ModelError, Univariate};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// The exact answer for an analytic problem: posterior mean, covariance, log-evidence
/// and, for multimodal targets, the posterior mass of each mode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Analytic {
    /// Parameter names, in vector order.
    pub names: Vec<String>,
    /// Posterior mean.
    pub mean: Vec<f64>,
    /// Posterior covariance (row-major, `dim × dim`).
    pub cov: Vec<Vec<f64>>,
    /// ln Z = ln ∫ L(θ) π(θ) dθ, with the normalised prior of the configuration.
    pub log_evidence: f64,
    /// Posterior mass per mode, for multimodal targets.
    pub modes: Option<ModeWeights>,
}

/// Posterior mass of the bins `(-∞, cuts[0]), [cuts[0], cuts[1]), …, [cuts[last], ∞)` of
/// coordinate `axis`: with well-separated modes, one bin per mode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModeWeights {
    /// Coordinate (parameter index) along which the bins are cut.
    pub axis: usize,
    /// Bin edges, increasing.
    pub cuts: Vec<f64>,
    /// Exact posterior mass of each bin (`cuts.len() + 1` values, summing to 1).
    pub weights: Vec<f64>,
}

impl ModeWeights {
    /// The bin of a value of coordinate `axis`.
    pub fn bin(&self, x: f64) -> usize {
        self.cuts.iter().take_while(|&&c| x >= c).count()
    }
}

/// The exact reference for a problem configuration (a run configuration's table; a
/// `[sampler]` table, if present, is ignored). Relative paths resolve against `ctx`.
///
/// Supported: `[model] type = "linear_gaussian"` or `"polynomial"` with
/// `[noise] type = "gaussian_known"` and normal priors; `[target] type = "gaussian_mixture"`
/// or `"banana"` with uniform priors.
pub fn analytic(table: &toml::Table, ctx: &BuildContext) -> Result<Analytic, ModelError> {
    let kind =
        |section: &str| -> Option<String> { table.get(section)?.as_table()?.get("type")?.as_str().map(str::to_string) };
    match (kind("model"), kind("target")) {
        (Some(m), None) if m == "linear_gaussian" || m == "polynomial" => {
            linear_gaussian::analytic_from_config(table, ctx)
        }
        (None, Some(t)) if t == "gaussian_mixture" => mixture::analytic_from_config(table),
        (None, Some(t)) if t == "banana" => banana::analytic_from_config(table),
        (m, t) => Err(ModelError::config(
            "model",
            format!(
                "no analytic reference for model {:?} / target {:?}; known: model linear_gaussian, polynomial; \
                 target gaussian_mixture, banana",
                m.unwrap_or_default(),
                t.unwrap_or_default()
            ),
        )),
    }
}

/// `prefix1, prefix2, …, prefixN`.
pub(crate) fn default_names(prefix: &str, n: usize) -> Vec<String> {
    (1..=n).map(|i| format!("{prefix}{i}")).collect()
}

/// Parameter names: the configured ones (checked: count, non-empty, distinct) or defaults.
pub(crate) fn param_names(
    field: &str,
    given: Option<&Vec<String>>,
    n: usize,
    default: Vec<String>,
) -> Result<Vec<String>, ModelError> {
    let Some(names) = given else { return Ok(default) };
    if names.len() != n {
        return Err(ModelError::config(
            field,
            format!("{} names given, but the model has {n} parameters", names.len()),
        ));
    }
    for (i, name) in names.iter().enumerate() {
        if name.trim().is_empty() {
            return Err(ModelError::config(field, format!("name {} is empty", i + 1)));
        }
        if names[..i].contains(name) {
            return Err(ModelError::config(field, format!("`{name}` is named twice")));
        }
    }
    Ok(names.clone())
}

/// Error unless every value is finite; `what` names the position in messages.
pub(crate) fn check_finite(field: &str, values: &[f64], what: impl Fn(usize) -> String) -> Result<(), ModelError> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(i) => Err(ModelError::config(field, format!("{} is {} (must be finite)", what(i), values[i]))),
        None => Ok(()),
    }
}

/// Channel names of the outputs: one name for every output, or one name per output.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Channels {
    All(String),
    Each(Vec<String>),
}

impl Channels {
    /// One channel per output, checked against the number of outputs.
    pub(crate) fn expand(given: Option<&Channels>, field: &str, n: usize) -> Result<Vec<String>, ModelError> {
        let out = match given {
            None => vec!["y".to_string(); n],
            Some(Channels::All(c)) => vec![c.clone(); n],
            Some(Channels::Each(cs)) => {
                if cs.len() != n {
                    return Err(ModelError::config(field, format!("{} channel names for {n} outputs", cs.len())));
                }
                cs.clone()
            }
        };
        if let Some(i) = out.iter().position(|c| c.trim().is_empty()) {
            return Err(ModelError::config(field, format!("channel name of output {} is empty", i + 1)));
        }
        Ok(out)
    }
}

/// Deserialize a section of a configuration table (without its `type` key) into `T`.
pub(crate) fn section<T: serde::de::DeserializeOwned>(table: &toml::Table, name: &str) -> Result<T, ModelError> {
    let mut t = table
        .get(name)
        .and_then(toml::Value::as_table)
        .cloned()
        .ok_or_else(|| ModelError::config(name, "missing table"))?;
    t.remove("type");
    toml::Value::Table(t).try_into().map_err(|e: toml::de::Error| ModelError::config(name, e.message().to_string()))
}

/// The `[prior.*]` tables of a configuration.
pub(crate) fn priors(table: &toml::Table) -> Result<BTreeMap<String, Univariate>, ModelError> {
    match table.get("prior") {
        None => Ok(BTreeMap::new()),
        Some(v) => {
            v.clone().try_into().map_err(|e: toml::de::Error| ModelError::config("prior", e.message().to_string()))
        }
    }
}

/// The uniform box `[low, high]` of each named parameter (the analytic targets assume one).
pub(crate) fn uniform_box(table: &toml::Table, names: &[String]) -> Result<(Vec<f64>, Vec<f64>), ModelError> {
    let pri = priors(table)?;
    let mut lo = Vec::with_capacity(names.len());
    let mut hi = Vec::with_capacity(names.len());
    for n in names {
        match pri.get(n) {
            Some(u @ Univariate::Uniform { low, high }) => {
                u.validate(n).map_err(|e| ModelError::config(format!("prior.{n}"), e.to_string()))?;
                lo.push(*low);
                hi.push(*high);
            }
            Some(other) => {
                return Err(ModelError::config(
                    format!("prior.{n}"),
                    format!("the analytic reference of this target needs a uniform prior, got {other:?}"),
                ));
            }
            None => return Err(ModelError::config(format!("prior.{n}"), "missing")),
        }
    }
    Ok((lo, hi))
}

/// Standard normal upper tail Q(z) = 1 − Φ(z), accurate in both tails.
pub(crate) fn upper_tail(z: f64) -> f64 {
    0.5 * statrs::function::erf::erfc(z / std::f64::consts::SQRT_2)
}

/// Φ(b) − Φ(a) for a ≤ b, without cancellation when both are in the same tail.
pub(crate) fn normal_mass(a: f64, b: f64) -> f64 {
    if a >= 0.0 {
        upper_tail(a) - upper_tail(b)
    } else if b <= 0.0 {
        upper_tail(-b) - upper_tail(-a)
    } else {
        1.0 - upper_tail(-a) - upper_tail(b)
    }
}

/// Standard normal density (0 at ±∞).
pub(crate) fn std_pdf(z: f64) -> f64 {
    if z.is_finite() { (-0.5 * z * z).exp() / (2.0 * std::f64::consts::PI).sqrt() } else { 0.0 }
}

/// Mass, mean and variance of N(mu, sd²) restricted to [lo, hi] (mass is the unnormalised
/// probability of the interval). When the mass underflows, the moments are those of the
/// nearest end point.
pub(crate) fn truncated_normal(mu: f64, sd: f64, lo: f64, hi: f64) -> (f64, f64, f64) {
    let (a, b) = ((lo - mu) / sd, (hi - mu) / sd);
    let mass = normal_mass(a, b);
    if !(mass > 1e-300) {
        let end = if b <= 0.0 { hi } else { lo };
        return (0.0, end, 0.0);
    }
    let (pa, pb) = (std_pdf(a), std_pdf(b));
    let ta = if a.is_finite() { a * pa } else { 0.0 };
    let tb = if b.is_finite() { b * pb } else { 0.0 };
    let d = (pa - pb) / mass;
    let mean = (mu + sd * d).clamp(lo, hi);
    let var = (sd * sd * (1.0 + (ta - tb) / mass - d * d)).clamp(0.0, (hi - lo).powi(2));
    (mass, mean, var)
}

/// ln N(x; mu, sd²).
pub(crate) fn ln_normal(x: f64, mu: f64, sd: f64) -> f64 {
    let z = (x - mu) / sd;
    -0.5 * z * z - sd.ln() - 0.5 * (2.0 * std::f64::consts::PI).ln()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn truncated_normal_matches_quadrature() {
        for &(mu, sd, lo, hi) in
            &[(0.0, 1.0, -1.0, 2.0), (3.0, 0.5, 2.0, 10.0), (0.0, 2.0, 5.0, 9.0), (0.0, 1.0, -40.0, 40.0)]
        {
            let (m, mean, var) = truncated_normal(mu, sd, lo, hi);
            let n = 200_000;
            let h = (hi - lo) / n as f64;
            let (mut s0, mut s1, mut s2) = (0.0, 0.0, 0.0);
            for i in 0..=n {
                let x = lo + i as f64 * h;
                let w = if i == 0 || i == n { 0.5 } else { 1.0 } * h * ln_normal(x, mu, sd).exp();
                s0 += w;
                s1 += w * x;
                s2 += w * x * x;
            }
            let (qm, qv) = (s1 / s0, s2 / s0 - (s1 / s0).powi(2));
            assert!((m - s0).abs() < 1e-8 * s0.max(1e-12), "{mu} {sd}: mass {m} vs {s0}");
            assert!((mean - qm).abs() < 1e-6, "mean {mean} vs {qm}");
            assert!((var - qv).abs() < 1e-6 * qv.max(1.0), "var {var} vs {qv}");
        }
        // Q(8) = 6.22096057427178e-16 (exact to the digits shown): no cancellation in the far tail.
        assert!((normal_mass(8.0, f64::INFINITY) / 6.22096057427178e-16 - 1.0).abs() < 1e-9);
    }

    /// Every shipped toy example has an exact reference; the polynomial data favour the
    /// true degree 2 by evidence, by a clear margin over the nested degree 3.
    #[test]
    fn shipped_examples_have_exact_references() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/toy");
        let ctx = BuildContext::new(dir.clone());
        let mut lz = Vec::new();
        for name in [
            "linear_gaussian_2d",
            "linear_gaussian_6d",
            "linear_gaussian_4d",
            "mixture",
            "banana",
            "polynomial_1",
            "polynomial_2",
            "polynomial_3",
        ] {
            let text = std::fs::read_to_string(dir.join(format!("{name}.toml"))).unwrap();
            let table: toml::Table = text.parse().unwrap();
            let a = analytic(&table, &ctx).unwrap_or_else(|e| panic!("{name}: {e}"));
            println!(
                "{name}: ln Z = {:.6}, mean = {:.5?}, sd = {:.5?}",
                a.log_evidence,
                a.mean,
                (0..a.mean.len()).map(|i| a.cov[i][i].sqrt()).collect::<Vec<_>>()
            );
            if let Some(m) = &a.modes {
                println!("  modes along {}: cuts {:?}, weights {:.6?}", m.axis, m.cuts, m.weights);
            }
            lz.push(a.log_evidence);
        }
        let (p1, p2, p3) = (lz[5], lz[6], lz[7]);
        assert!(p2 > p3 + 1.0 && p3 > p1, "polynomial evidences {p1} {p2} {p3}");
    }

    #[test]
    fn unknown_problem_has_no_reference() {
        let t: toml::Table = "[model]\ntype = \"swimmer\"\n".parse().unwrap();
        let e = analytic(&t, &BuildContext::default()).unwrap_err().to_string();
        assert!(e.contains("no analytic reference"), "{e}");
    }
}
