//! Noise models: the log-likelihood of data given a forward model's predictions.
//!
//! The `[noise]` table names a [`NoiseConfig`] by its `type` (an open set, registered with
//! typetag like models: a user's own binary adds one, docs/plugins.md); it binds to a data
//! set's channels and metadata and gives a [`NoiseModel`]. Outputs are grouped
//! ([`Groups`]); a noise parameter set per group is a [`GroupParam`]. docs/likelihoods.md
//! gives every built-in model's formula.

mod ar1;
mod counts;
mod covariance;
mod gaussian;
mod log_normal;
mod student_t;

#[cfg(test)]
mod testing;

pub use ar1::{Ar1, Ar1Noise};
pub use counts::{NegativeBinomial, NegativeBinomialNoise, Poisson, PoissonNoise};
pub use covariance::{CovarianceFiles, CovarianceNoise, Factor, GaussianCovariance};
pub use gaussian::{Gaussian, GaussianKnown, GaussianNoise, Relative};
pub use log_normal::{LogNormal, LogNormalNoise};
pub use student_t::{StudentT, StudentTNoise};

use crate::{BuildContext, Dataset, Error};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// The log-likelihood of observed data given model predictions and noise parameters.
pub trait NoiseModel: Send + Sync + std::fmt::Debug {
    /// The noise parameters it estimates (possibly none), in vector order, with their roles.
    fn params(&self) -> &[NoiseParam];
    /// Names of the noise parameters, in vector order.
    fn param_names(&self) -> Vec<String> {
        self.params().iter().map(|p| p.name.clone()).collect()
    }
    /// ln p(data | predictions, noise parameters); −∞ outside the noise parameters' range
    /// (σ ≤ 0, |φ| ≥ 1, ...) and where the data are impossible under the predictions.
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
    /// Data drawn from this noise model around `predictions` at the noise parameters
    /// `noise`, from `rng`, in output order (`pisces synth`, simulation-based calibration).
    /// `None` where the parameters are outside their range or a drawn value is not finite.
    fn simulate(&self, predictions: &[f64], noise: &[f64], rng: &mut crate::Stream) -> Option<Vec<f64>>;
    /// Check that observed values can come from this noise model at all (counts are
    /// non-negative integers, log-normal data positive): `Err(reason)` names the first
    /// value that cannot. Default: any finite value can.
    fn check_data(&self, data: &[f64]) -> Result<(), String> {
        let _ = data;
        Ok(())
    }
}

/// A shared noise model is a noise model (SBC builds one and uses it for every replicate).
impl<T: NoiseModel + ?Sized> NoiseModel for std::sync::Arc<T> {
    fn params(&self) -> &[NoiseParam] {
        (**self).params()
    }
    fn param_names(&self) -> Vec<String> {
        (**self).param_names()
    }
    fn ln_likelihood(&self, data: &[f64], predictions: &[f64], noise: &[f64]) -> f64 {
        (**self).ln_likelihood(data, predictions, noise)
    }
    fn ln_likelihood_error(&self, data: &[f64], predictions: &[f64], sd: &[f64], noise: &[f64]) -> f64 {
        (**self).ln_likelihood_error(data, predictions, sd, noise)
    }
    fn simulate(&self, predictions: &[f64], noise: &[f64], rng: &mut crate::Stream) -> Option<Vec<f64>> {
        (**self).simulate(predictions, noise, rng)
    }
    fn check_data(&self, data: &[f64]) -> Result<(), String> {
        (**self).check_data(data)
    }
}

/// The `[noise]` table of a configuration, by its `type`: a noise model before it meets
/// the data. Register your own with `#[typetag::serde(name = "...")]` (docs/plugins.md).
#[typetag::serde(tag = "type")]
pub trait NoiseConfig: std::fmt::Debug + Send + Sync {
    /// Bind to the data set's channels and metadata (its values are not looked at: check
    /// them with [`NoiseModel::check_data`]); files named in the table are read through
    /// `ctx`, so that they are fingerprinted with the run. Errors name the `noise.FIELD`.
    fn build(&self, data: &Dataset, ctx: &BuildContext) -> Result<Box<dyn NoiseModel>, Error>;
    /// The grouping of outputs.
    fn groups(&self) -> &Groups;
}

/// What a noise parameter is, for labels and nominal values.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum NoiseRole {
    /// An absolute scale σ of its group's errors.
    Sigma,
    /// A relative scale s: σ = s·β of the group (the data set's `meta.beta`).
    RelativeSigma,
    /// Another parameter (degrees of freedom, correlation, dispersion), shown by `symbol`.
    Other { symbol: String },
}

/// An estimated noise parameter: what it sets, of which outputs. This, not the parameter's
/// name, tells a noise parameter from a model parameter.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NoiseParam {
    pub name: String,
    /// Its group of outputs; `None` when one parameter covers all outputs (`groups = "all"`).
    pub group: Option<String>,
    pub role: NoiseRole,
}

impl NoiseParam {
    /// Whether it is a relative scale s (σ = s·β).
    pub fn is_relative(&self) -> bool {
        self.role == NoiseRole::RelativeSigma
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

/// A known value of a noise quantity (σ, ν, φ, a dispersion): one for every group, or one
/// per group (`sigma = 0.1` or `sigma = { vx = 0.1, vy = 0.2 }`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum GroupValue {
    All(f64),
    PerGroup(BTreeMap<String, f64>),
}

impl GroupValue {
    /// The value of every group, in `groups` order; `field` (e.g. `noise.sigma`) names a
    /// missing group in the message.
    pub fn per_group(&self, groups: &[String], field: &str) -> Result<Vec<f64>, Error> {
        match self {
            GroupValue::All(v) => Ok(vec![*v; groups.len()]),
            GroupValue::PerGroup(map) => {
                if let Some(extra) = map.keys().find(|k| !groups.contains(k)) {
                    return Err(Error::config(
                        format!("{field}.{extra}"),
                        format!("no such noise group (the groups are: {})", groups.join(", ")),
                    ));
                }
                groups
                    .iter()
                    .map(|g| map.get(g).copied().ok_or_else(|| Error::config(format!("{field}.{g}"), "missing")))
                    .collect()
            }
        }
    }
}

/// The groups of a noise model bound to a data set: their names, the group of every
/// output, and the outputs of every group in data order.
#[derive(Debug, Clone)]
pub struct GroupIndex {
    pub names: Vec<String>,
    pub group_of: Vec<usize>,
    pub members: Vec<Vec<usize>>,
}

impl GroupIndex {
    /// Assign the data set's channels to `groups`.
    pub fn new(groups: &Groups, channels: &[String]) -> Result<Self, Error> {
        let (names, group_of) = groups.assign(channels)?;
        let mut members = vec![Vec::new(); names.len()];
        for (i, &g) in group_of.iter().enumerate() {
            members[g].push(i);
        }
        Ok(GroupIndex { names, group_of, members })
    }

    /// Whether one parameter covers every output (`groups = "all"`): parameters are then
    /// named `BASE`, else `BASE_GROUP`.
    pub fn is_single(&self) -> bool {
        self.names.len() == 1 && self.names[0] == "all"
    }
}

/// A noise quantity with one value per group (σ, ν, φ, a dispersion): known from the
/// configuration, or estimated as one parameter per group (`BASE` or `BASE_GROUP`),
/// optionally times the group's β (relative scales).
#[derive(Debug, Clone)]
pub struct GroupParam {
    known: Option<Vec<f64>>,
    params: Vec<NoiseParam>,
    /// Estimated value of group g = parameter g · factor[g].
    factor: Vec<f64>,
}

impl GroupParam {
    /// Known per-group values.
    pub fn known(values: Vec<f64>) -> Self {
        GroupParam { known: Some(values), params: Vec::new(), factor: Vec::new() }
    }

    /// One estimated parameter per group of `groups`, named `base` or `base_GROUP`.
    pub fn estimated(base: &str, role: NoiseRole, groups: &GroupIndex) -> Self {
        let params = if groups.is_single() {
            vec![NoiseParam { name: base.to_string(), group: None, role }]
        } else {
            groups
                .names
                .iter()
                .map(|g| NoiseParam { name: format!("{base}_{g}"), group: Some(g.clone()), role: role.clone() })
                .collect()
        };
        GroupParam { known: None, params, factor: vec![1.0; groups.names.len()] }
    }

    /// A scale σ: known (`sigma` given, each finite and > 0), estimated as `sigma`, or with
    /// `relative` estimated as `s` with σ = s·β, β from the data set's `meta.beta`.
    pub fn scale(
        sigma: Option<&GroupValue>,
        relative: bool,
        groups: &GroupIndex,
        data: &Dataset,
    ) -> Result<Self, Error> {
        match (sigma, relative) {
            (Some(_), true) => Err(Error::config(
                "noise.sigma",
                "give either a known `sigma` or `relative = true` (σ = s·β with s estimated), not both",
            )),
            (Some(s), false) => {
                let v = s.per_group(&groups.names, "noise.sigma")?;
                if let Some(x) = v.iter().find(|x| !(x.is_finite() && **x > 0.0)) {
                    return Err(Error::config("noise.sigma", format!("must be finite and > 0, got {x}")));
                }
                Ok(GroupParam::known(v))
            }
            (None, false) => Ok(GroupParam::estimated("sigma", NoiseRole::Sigma, groups)),
            (None, true) => {
                let beta = relative_beta(groups, data)?;
                let mut p = GroupParam::estimated("s", NoiseRole::RelativeSigma, groups);
                p.factor = beta;
                Ok(p)
            }
        }
    }

    /// The estimated parameters (none when known).
    pub fn params(&self) -> &[NoiseParam] {
        &self.params
    }

    /// How many entries of the noise vector it takes.
    pub fn len(&self) -> usize {
        self.params.len()
    }

    /// Whether it takes no entries (known values).
    pub fn is_empty(&self) -> bool {
        self.params.is_empty()
    }

    /// The value of every group into `out`, from its own entries `noise` of the noise
    /// vector (`len()` of them).
    pub fn values_into(&self, noise: &[f64], out: &mut [f64]) {
        match &self.known {
            Some(v) => out.copy_from_slice(v),
            None => {
                for ((o, p), b) in out.iter_mut().zip(noise).zip(&self.factor) {
                    *o = p * b;
                }
            }
        }
    }

    /// The value of every group, from its own entries of the noise vector.
    pub fn values(&self, noise: &[f64]) -> Vec<f64> {
        let mut out = vec![0.0; self.factor.len().max(self.known.as_ref().map_or(0, Vec::len))];
        self.values_into(noise, &mut out);
        out
    }
}

/// β of every group from the data set's `meta.beta` (relative scales).
pub fn relative_beta(groups: &GroupIndex, data: &Dataset) -> Result<Vec<f64>, Error> {
    groups
        .names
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
        .collect()
}
