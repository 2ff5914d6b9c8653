//! The problem half of a TOML configuration (`[model]`, `[noise]`, `[data]` or `[target]`,
//! `[prior.*]`), `--set` overrides, and fingerprints for checkpoints.

use crate::likelihood::{DataLikelihood, Likelihood, TargetConfig};
use crate::{BuildContext, Dataset, Error, ModelConfig, NoiseConfig, Posterior, ProductPrior, Univariate};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// `[data]`: where the observations are.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DataConfig {
    /// Path of a JSON or CSV data set, relative to the configuration file.
    pub file: PathBuf,
}

/// The inference problem: a likelihood (model + noise + data, or an analytic target) and priors.
#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProblemConfig {
    #[serde(default)]
    pub model: Option<Box<dyn ModelConfig>>,
    #[serde(default)]
    pub noise: Option<NoiseConfig>,
    #[serde(default)]
    pub data: Option<DataConfig>,
    #[serde(default)]
    pub target: Option<Box<dyn TargetConfig>>,
    /// One table per parameter: `[prior.alpha] type = "uniform", low = 0, high = 2`.
    #[serde(default)]
    pub prior: BTreeMap<String, Univariate>,
}

/// A built problem: the posterior, plus the data file it read (if any).
#[derive(Debug)]
pub struct Problem {
    pub posterior: Posterior,
    pub data_file: Option<PathBuf>,
}

impl ProblemConfig {
    /// Build the likelihood alone (no priors).
    pub fn build_likelihood(&self, ctx: &BuildContext) -> Result<(Box<dyn Likelihood>, Option<PathBuf>), Error> {
        match (&self.target, &self.model) {
            (Some(_), Some(_)) => {
                Err(Error::config("target", "give either [target] or [model] (+ [noise], [data]), not both"))
            }
            (Some(t), None) => {
                if self.noise.is_some() || self.data.is_some() {
                    return Err(Error::config("target", "an analytic [target] takes no [noise] or [data]"));
                }
                Ok((t.build(ctx)?, None))
            }
            (None, Some(m)) => {
                let model = m.build(ctx)?;
                let noise = self
                    .noise
                    .as_ref()
                    .ok_or_else(|| Error::config("noise", "missing: a [model] needs a [noise] table"))?;
                let data = self
                    .data
                    .as_ref()
                    .ok_or_else(|| Error::config("data", "missing: a [model] needs a [data] table with `file`"))?;
                let file = ctx.resolve(&data.file);
                let text = ctx.read_to_string(&file).map_err(|source| Error::Io { path: file.clone(), source })?;
                let ds = Dataset::parse(&text, &file)?;
                let noise = noise.build(&ds).map_err(|e| match e {
                    Error::Config { field, reason } => {
                        Error::config(field, format!("{reason} (data file {})", file.display()))
                    }
                    other => other,
                })?;
                Ok((Box::new(DataLikelihood::new(model, Box::new(noise), ds, &file)?), Some(file)))
            }
            (None, None) => {
                Err(Error::config("model", "missing: give a [model] (with [noise] and [data]) or a [target]"))
            }
        }
    }

    /// Build the posterior: likelihood plus one prior per parameter.
    pub fn build(&self, ctx: &BuildContext) -> Result<Problem, Error> {
        let (likelihood, data_file) = self.build_likelihood(ctx)?;
        let prior = ProductPrior::from_tables(&self.prior, &likelihood.param_names())?;
        Ok(Problem { posterior: Posterior::new(Box::new(prior), likelihood)?, data_file })
    }
}

/// Read a TOML file into a table; the error names the file and, from the parser, the line.
pub fn read_table(path: &Path) -> Result<toml::Table, Error> {
    let text = std::fs::read_to_string(path).map_err(|source| Error::Io { path: path.into(), source })?;
    text.parse::<toml::Table>().map_err(|e| Error::config(path.display().to_string(), format!("not valid TOML: {e}")))
}

/// Apply `section.field=value` overrides: the value is read as a TOML value
/// (`1.5`, `true`, `"text"`, `[1, 2]`), and as a plain string if it is not one.
pub fn apply_overrides(table: &mut toml::Table, sets: &[String]) -> Result<(), Error> {
    for set in sets {
        let (key, raw) = set
            .split_once('=')
            .ok_or_else(|| Error::config(set.clone(), "an override is written section.field=value"))?;
        let path: Vec<&str> = key.trim().split('.').map(str::trim).collect();
        if path.iter().any(|p| p.is_empty()) {
            return Err(Error::config(key.to_string(), "empty name in the field path"));
        }
        let digits = raw.trim().strip_prefix(['+', '-']).unwrap_or(raw.trim());
        if !digits.is_empty() && digits.bytes().all(|c| c.is_ascii_digit()) && raw.trim().parse::<i64>().is_err() {
            return Err(Error::config(
                key.trim().to_string(),
                format!("{} is out of range: integers are 64-bit signed, at most {}", raw.trim(), i64::MAX),
            ));
        }
        let value = format!("v = {}", raw.trim())
            .parse::<toml::Table>()
            .ok()
            .and_then(|mut t| t.remove("v"))
            .unwrap_or_else(|| toml::Value::String(raw.trim().to_string()));
        let mut cur = &mut *table;
        for (i, part) in path[..path.len() - 1].iter().enumerate() {
            let entry = cur.entry(part.to_string()).or_insert_with(|| toml::Value::Table(toml::Table::new()));
            cur = entry.as_table_mut().ok_or_else(|| {
                Error::config(path[..=i].join("."), format!("`{key}` goes through a value that is not a table"))
            })?;
        }
        cur.insert(path[path.len() - 1].to_string(), value);
    }
    Ok(())
}

/// Hex SHA-256 of the given byte strings (each length-prefixed), e.g. config text and data.
pub fn fingerprint(parts: &[&[u8]]) -> String {
    let mut h = Sha256::new();
    for p in parts {
        h.update((p.len() as u64).to_le_bytes());
        h.update(p);
    }
    h.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn overrides_set_nested_fields_and_types() {
        let mut t: toml::Table = "[sampler]\nsamples = 10\n".parse().unwrap();
        apply_overrides(
            &mut t,
            &[
                "sampler.samples=200".into(),
                "model.name=swim".into(),
                "prior.a.low = -1.5".into(),
                "x.list=[1,2]".into(),
            ],
        )
        .unwrap();
        assert_eq!(t["sampler"]["samples"].as_integer(), Some(200));
        assert_eq!(t["model"]["name"].as_str(), Some("swim"));
        assert_eq!(t["prior"]["a"]["low"].as_float(), Some(-1.5));
        assert_eq!(t["x"]["list"].as_array().map(|a| a.len()), Some(2));
        assert!(apply_overrides(&mut t, &["sampler.samples.x=1".into()]).is_err());
        assert!(apply_overrides(&mut t, &["nonsense".into()]).is_err());
    }

    #[test]
    fn fingerprint_separates_parts() {
        assert_ne!(fingerprint(&[b"ab", b"c"]), fingerprint(&[b"a", b"bc"]));
        assert_eq!(fingerprint(&[b"x"]).len(), 64);
    }
}
