//! Priors over several parameters at once, mixed with the one-dimensional families: each
//! `[prior.KEY]` table is a [`PriorTable`], a family for the parameter KEY or a
//! [`JointPrior`] over the parameters it names.

use super::{Prior, ProductPrior, Univariate};
use crate::{BuildContext, Error};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::PathBuf;

/// One `[prior.KEY]` table: a one-dimensional family of the parameter KEY, or a joint prior
/// (its `type` is `multivariate_normal` or `from_run`) over the `parameters` it lists, KEY
/// then being only the block's name.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(untagged)]
pub enum PriorTable {
    Univariate(Univariate),
    Joint(JointPrior),
}

/// `type`s of the joint priors.
const JOINT_TYPES: [&str; 2] = ["multivariate_normal", "from_run"];

impl<'de> Deserialize<'de> for PriorTable {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        use serde::de::Error as _;
        let table = toml::Table::deserialize(d)?;
        let joint = table.get("type").and_then(|t| t.as_str()).is_some_and(|t| JOINT_TYPES.contains(&t));
        let value = toml::Value::Table(table);
        if joint {
            value.try_into().map(PriorTable::Joint).map_err(|e: toml::de::Error| D::Error::custom(e.message()))
        } else {
            value.try_into().map(PriorTable::Univariate).map_err(|e: toml::de::Error| D::Error::custom(e.message()))
        }
    }
}

/// A prior over several named parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum JointPrior {
    /// Multivariate normal over `parameters`: `mean` and `covariance` (symmetric positive
    /// definite), in the order of `parameters`.
    MultivariateNormal { parameters: Vec<String>, mean: Vec<f64>, covariance: Vec<Vec<f64>> },
    /// A fit of an earlier run's posterior samples (its run directory `run`, relative to the
    /// configuration), over `parameters` (default: all of that run's).
    FromRun {
        run: PathBuf,
        #[serde(default)]
        parameters: Option<Vec<String>>,
    },
}

/// The prior of a problem from its `[prior.*]` tables, over `names` (in that order). Only
/// one-dimensional families: the [`ProductPrior`] of them, draw for draw as before.
pub fn build_prior(
    tables: &BTreeMap<String, PriorTable>,
    names: &[String],
    ctx: &BuildContext,
) -> Result<Box<dyn Prior>, Error> {
    let _ = ctx;
    let mut uni = BTreeMap::new();
    for (k, t) in tables {
        match t {
            PriorTable::Univariate(u) => {
                uni.insert(k.clone(), u.clone());
            }
            PriorTable::Joint(_) => return Err(Error::config(format!("prior.{k}"), "joint priors are not built yet")),
        }
    }
    Ok(Box::new(ProductPrior::from_tables(&uni, names)?))
}
