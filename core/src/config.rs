//! The problem half of a TOML configuration (`[model]`, `[noise]`, `[data]` or `[target]`,
//! `[prior.*]`), `--set` overrides, and fingerprints for checkpoints.

use crate::likelihood::{DataLikelihood, Likelihood, TargetConfig};
use crate::prior::PriorTable;
use crate::{BuildContext, Dataset, Error, ModelConfig, NoiseConfig, Posterior};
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
    pub noise: Option<Box<dyn NoiseConfig>>,
    #[serde(default)]
    pub data: Option<DataConfig>,
    #[serde(default)]
    pub target: Option<Box<dyn TargetConfig>>,
    /// One table per parameter: `[prior.alpha] type = "uniform", low = 0, high = 2`.
    #[serde(default)]
    /// `[prior.KEY]`: a family for parameter KEY, or a joint prior over the `parameters` it names.
    pub prior: BTreeMap<String, PriorTable>,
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
                if let Some(p) = ctx.code_path() {
                    let reason = format!("`{p}`: an analytic [target] has one implementation (only `auto`)");
                    return Err(Error::CodePath { path: p.into(), reason });
                }
                Ok((t.build(ctx)?, None))
            }
            (None, Some(m)) => {
                let mut model = m.build(ctx)?;
                if let Some(p) = ctx.code_path() {
                    model.select_code_path(p).map_err(|e| match e {
                        crate::ModelError::Config { reason, .. } => Error::CodePath { path: p.into(), reason },
                        other => Error::Model(other),
                    })?;
                }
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
                let noise = noise.build(&ds, ctx).map_err(|e| match e {
                    Error::Config { field, reason } => {
                        Error::config(field, format!("{reason} (data file {})", file.display()))
                    }
                    other => other,
                })?;
                noise.check_data(&ds.values).map_err(|reason| Error::data(&file, reason))?;
                Ok((Box::new(DataLikelihood::new(model, noise, ds, &file)?), Some(file)))
            }
            (None, None) => {
                Err(Error::config("model", "missing: give a [model] (with [noise] and [data]) or a [target]"))
            }
        }
    }

    /// Build the posterior: likelihood plus one prior per parameter.
    pub fn build(&self, ctx: &BuildContext) -> Result<Problem, Error> {
        let (likelihood, data_file) = self.build_likelihood(ctx)?;
        let prior = crate::prior::build_prior(&self.prior, &likelihood.param_names(), ctx)?;
        Ok(Problem { posterior: Posterior::new(prior, likelihood)?, data_file })
    }
}

/// Input files (configurations, data, design and covariance matrices) above this size are
/// refused rather than read into memory.
pub const MAX_INPUT_BYTES: u64 = 1 << 30;

/// The bytes of an input file: a regular file (or a link to one) of at most
/// [`MAX_INPUT_BYTES`]. A device or FIFO (`/dev/zero`, a pipe) is refused before it is
/// opened, as it could be read without end or block.
pub fn read_input(path: &Path) -> std::io::Result<Vec<u8>> {
    use std::io::{Error as IoError, ErrorKind, Read as _};
    let too_large = || {
        IoError::new(
            ErrorKind::InvalidData,
            format!("larger than {} GiB: refused as an input file", MAX_INPUT_BYTES >> 30),
        )
    };
    let check = |meta: std::fs::Metadata| {
        if meta.is_dir() {
            Err(IoError::new(ErrorKind::InvalidInput, "is a directory, not a file"))
        } else if !meta.is_file() {
            Err(IoError::new(
                ErrorKind::InvalidInput,
                "not a regular file (a device, FIFO or socket): refused as an input file",
            ))
        } else if meta.len() > MAX_INPUT_BYTES {
            Err(too_large())
        } else {
            Ok(meta.len())
        }
    };
    check(std::fs::metadata(path)?)?;
    let file = std::fs::File::open(path)?;
    // Checked again on the opened file (it may have been replaced in between), and read
    // with the limit in case it grows.
    let len = check(file.metadata()?)?;
    let mut bytes = Vec::with_capacity(usize::try_from(len).unwrap_or(0));
    file.take(MAX_INPUT_BYTES + 1).read_to_end(&mut bytes)?;
    if bytes.len() as u64 > MAX_INPUT_BYTES {
        return Err(too_large());
    }
    Ok(bytes)
}

/// An input file as text (UTF-8), as [`read_input`] reads it.
pub fn read_input_string(path: &Path) -> std::io::Result<String> {
    String::from_utf8(read_input(path)?)
        .map_err(|_| std::io::Error::new(std::io::ErrorKind::InvalidData, "stream did not contain valid UTF-8"))
}

/// Read a TOML file into a table; the error names the file and, from the parser, the line.
pub fn read_table(path: &Path) -> Result<toml::Table, Error> {
    let text = read_input_string(path).map_err(|source| Error::Io { path: path.into(), source })?;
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

    /// A device is refused without being read (`/dev/zero` was read until memory ran
    /// out); a regular file is read whole.
    #[test]
    fn input_files_must_be_regular_files() {
        #[cfg(unix)]
        for dev in ["/dev/zero", "/dev/null"] {
            let e = read_input(Path::new(dev)).unwrap_err();
            assert!(e.to_string().contains("not a regular file"), "{dev}: {e}");
            let e = read_table(Path::new(dev)).unwrap_err().to_string();
            assert!(e.contains(dev) && e.contains("not a regular file"), "{e}");
        }
        let dir = tempfile::tempdir().unwrap();
        let e = read_input(dir.path()).unwrap_err();
        assert!(e.to_string().contains("directory"), "{e}");
        let p = dir.path().join("a.toml");
        std::fs::write(&p, "x = 1\n").unwrap();
        assert_eq!(read_input(&p).unwrap(), b"x = 1\n");
        assert_eq!(read_table(&p).unwrap()["x"].as_integer(), Some(1));
    }

    #[test]
    fn fingerprint_separates_parts() {
        assert_ne!(fingerprint(&[b"ab", b"c"]), fingerprint(&[b"a", b"bc"]));
        assert_eq!(fingerprint(&[b"x"]).len(), 64);
    }
}
