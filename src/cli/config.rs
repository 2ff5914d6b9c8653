//! Loading a run configuration: the TOML file, `--set` overrides, the problem tables
//! (`[model]`, `[noise]`, `[data]` or `[target]`, `[prior.*]`) and the command line's own
//! tables (`[sampler]`, `[evidence]`), with errors that name the file and the field.
//!
//! Besides the tables, a configuration may hold a top-level `base_dir = "DIR"`: the
//! directory relative paths in it (data file, design matrix, ...) are resolved against,
//! itself relative to the configuration file's directory. `pisces run` writes it into
//! the run directory's `config.toml`, so that the copy finds the original data.

use super::bad_input;
use pisces_core::config::{apply_overrides, read_table};
use pisces_core::{
    BuildContext, DataConfig, Error, ModelConfig, NoiseConfig, PriorTable, Problem, ProblemConfig, TargetConfig,
};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// `--set` options, for every subcommand that reads a configuration (`#[command(flatten)]`).
#[derive(clap::Args, Debug, Clone, Default)]
pub struct Overrides {
    /// Override a configuration field, e.g. `--set sampler.samples=500` or
    /// `--set prior.alpha.high=2.5` (repeatable; the value is read as TOML: a number,
    /// `true`, `"text"`, `[1, 2]`, else taken as a plain string).
    #[arg(long = "set", value_name = "SECTION.FIELD=VALUE")]
    pub set: Vec<String>,
}

/// The top-level key naming the directory relative paths resolve against.
pub const BASE_DIR_KEY: &str = "base_dir";
/// Tables of the problem (deserialized into [`ProblemConfig`]).
pub const PROBLEM_TABLES: &[&str] = &["model", "noise", "data", "target", "prior"];
/// Tables read by the command line itself.
pub const CLI_TABLES: &[&str] = &["sampler", "evidence"];

/// `[evidence]`: extra evidence estimates made after sampling.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvidenceConfig {
    /// Also estimate ln Z by bridge sampling from the posterior samples (`--bridge`).
    #[serde(default)]
    pub bridge: bool,
}

/// A configuration file after `--set` overrides.
#[derive(Debug, Clone)]
pub struct LoadedConfig {
    /// The file, as given.
    pub file: PathBuf,
    /// Every table after overrides, without `base_dir`.
    pub table: toml::Table,
    /// Where relative paths are resolved (absolute, normalised).
    pub base_dir: PathBuf,
}

/// Turn a core error met while reading `file` into a bad-input error naming the file.
pub fn core_error(file: &Path, err: Error) -> anyhow::Error {
    let f = file.display().to_string();
    match err {
        Error::Io { path, source } if path == file => {
            bad_input(format!("cannot read configuration file {f}: {source}"))
        }
        Error::Io { path, source } => bad_input(format!("{f}: cannot read {}: {source}", path.display())),
        Error::Config { field, reason } if field == f => bad_input(format!("{f}: {reason}")),
        other => bad_input(format!("{f}: {other}")),
    }
}

fn one_line(e: impl std::fmt::Display) -> String {
    e.to_string().lines().map(str::trim).filter(|l| !l.is_empty()).collect::<Vec<_>>().join(" ")
}

impl LoadedConfig {
    /// Read `file` and apply `sets`.
    pub fn load(file: &Path, sets: &[String]) -> anyhow::Result<Self> {
        let mut table = read_table(file).map_err(|e| core_error(file, e))?;
        apply_overrides(&mut table, sets).map_err(|e| match e {
            Error::Config { field, reason } => bad_input(format!("{}: --set `{field}`: {reason}", file.display())),
            other => core_error(file, other),
        })?;
        let file_dir = super::output::absolute(file).parent().map(Path::to_path_buf).unwrap_or_default();
        let base_dir = match table.remove(BASE_DIR_KEY) {
            None => file_dir,
            Some(toml::Value::String(s)) => super::output::absolute(&file_dir.join(s)),
            Some(_) => {
                return Err(bad_input(format!(
                    "{}: `{BASE_DIR_KEY}`: must be a string (a directory, relative to the configuration file)",
                    file.display()
                )));
            }
        };
        for key in table.keys() {
            if !PROBLEM_TABLES.contains(&key.as_str()) && !CLI_TABLES.contains(&key.as_str()) {
                let mut known: Vec<&str> = PROBLEM_TABLES.iter().chain(CLI_TABLES).copied().collect();
                known.push(BASE_DIR_KEY);
                return Err(bad_input(format!(
                    "{}: `{key}`: unknown table or key; a configuration has {}",
                    file.display(),
                    known.join(", ")
                )));
            }
        }
        Ok(LoadedConfig { file: file.to_path_buf(), table, base_dir })
    }

    /// The build context (relative paths against `base_dir`).
    pub fn context(&self) -> BuildContext {
        BuildContext::new(self.base_dir.clone())
    }

    /// Deserialize one table; the error names the file, the table and, where it can be
    /// found, the key.
    fn value<T: DeserializeOwned>(&self, field: &str, v: &toml::Value) -> anyhow::Result<T> {
        let message = match v.clone().try_into::<T>() {
            Ok(t) => return Ok(t),
            Err(e) => one_line(e),
        };
        let key = match v {
            toml::Value::Table(t) => locate_key::<T>(t, &message),
            _ => None,
        };
        let at = match key {
            Some(k) => format!("`{field}.{k}`"),
            None => format!("[{field}]"),
        };
        Err(bad_input(format!("{}: {at}: {message}", self.file.display())))
    }

    /// Deserialize the table `name`, if present.
    pub fn section<T: DeserializeOwned>(&self, name: &str) -> anyhow::Result<Option<T>> {
        match self.table.get(name) {
            None => Ok(None),
            Some(v @ toml::Value::Table(_)) => self.value(name, v).map(Some),
            Some(_) => Err(bad_input(format!("{}: `{name}`: must be a table ([{name}])", self.file.display()))),
        }
    }

    /// The problem half of the configuration, each table deserialized on its own so that
    /// messages name it.
    pub fn problem_config(&self) -> anyhow::Result<ProblemConfig> {
        let model: Option<Box<dyn ModelConfig>> = self.section("model")?;
        let noise: Option<Box<dyn NoiseConfig>> = self.section("noise")?;
        let data: Option<DataConfig> = self.section("data")?;
        let target: Option<Box<dyn TargetConfig>> = self.section("target")?;
        let mut prior = BTreeMap::new();
        match self.table.get("prior") {
            None => {}
            Some(toml::Value::Table(t)) => {
                for (name, v) in t {
                    if !v.is_table() {
                        return Err(bad_input(format!(
                            "{}: `prior.{name}`: must be a table, e.g. [prior.{name}] type = \"uniform\", low = 0, high = 1",
                            self.file.display()
                        )));
                    }
                    // Each kind deserialized as itself, so that messages locate the key.
                    let field = format!("prior.{name}");
                    let u = match v.get("type").and_then(|t| t.as_str()) {
                        Some(t) if PriorTable::is_joint_type(t) => PriorTable::Joint(self.value(&field, v)?),
                        _ => PriorTable::Univariate(self.value(&field, v)?),
                    };
                    prior.insert(name.clone(), u);
                }
            }
            Some(_) => {
                return Err(bad_input(format!(
                    "{}: `prior`: must hold one table per parameter, [prior.NAME]",
                    self.file.display()
                )));
            }
        }
        Ok(ProblemConfig { model, noise, data, target, prior })
    }

    /// Build the posterior; every failure is bad input naming the file.
    pub fn build_problem(&self) -> anyhow::Result<Problem> {
        self.build_problem_in(&self.context())
    }

    /// [`build_problem`](Self::build_problem) in a given context (which records the files
    /// read, or serves shipped ones).
    pub fn build_problem_in(&self, ctx: &BuildContext) -> anyhow::Result<Problem> {
        let pc = self.problem_config()?;
        let section = if pc.target.is_some() { "target" } else { "model" };
        let data_file = pc.data.as_ref().map(|d| ctx.resolve(&d.file));
        let problem = pc.build(ctx).map_err(|e| match e {
            Error::CodePath { path, reason } => bad_input(format!("--code-path {path}: {reason}")),
            Error::Model(pisces_core::ModelError::Config { field, reason }) => {
                bad_input(format!("{}: `{section}.{field}`: {reason}", self.file.display()))
            }
            Error::Io { path, source } if Some(&path) == data_file.as_ref() => bad_input(format!(
                "{}: `data.file`: cannot read data file {}: {source}",
                self.file.display(),
                path.display()
            )),
            other => core_error(&self.file, other),
        })?;
        check_names(&self.file, problem.posterior.names())?;
        Ok(problem)
    }

    /// The configuration as TOML text, with `base_dir` written relative to `dir` (the
    /// directory the text will be saved in) and `extra` tables replacing the file's.
    pub fn text_for(&self, dir: &Path, extra: &[(&str, toml::Value)]) -> String {
        let mut t = self.table.clone();
        for (k, v) in extra {
            t.insert((*k).to_string(), v.clone());
        }
        let dir = super::output::absolute(dir);
        let rel = super::output::relative_path(&dir, &self.base_dir).unwrap_or_else(|| self.base_dir.clone());
        let rel = rel.to_string_lossy().replace('\\', "/");
        t.insert(BASE_DIR_KEY.to_string(), toml::Value::String(rel));
        let body = toml::to_string(&t).expect("a TOML table serialises");
        format!(
            "# Effective configuration of a `pisces run` (after --set, --seed, --bridge).\n\
             # Redo the run with `pisces run` on this file; `base_dir` is the directory\n\
             # relative paths are resolved against, relative to this file.\n\n{body}"
        )
    }

    /// The text config.toml gets ([`text_for`](Self::text_for)'s) and the text a run's
    /// fingerprint is taken over: the same, less the `[sampler.surrogate]` settings
    /// config.toml did not carry before `sized` became the default correction (2026-12-24)
    /// at the values they then had, so that every run directory made before keeps its
    /// fingerprint and resumes. Only those exact values are left out, so the fingerprint
    /// still tells every setting apart.
    pub fn texts_for(&self, dir: &Path, extra: &[(&str, toml::Value)]) -> (String, String) {
        fn unwritten_before(key: &str, value: &toml::Value) -> bool {
            match key {
                "correction" => value.as_str() == Some("fixed"),
                "correction_batch" => value.as_integer() == Some(16),
                "correction_min" => value.as_integer() == Some(48),
                "correction_precision" => value.as_float() == Some(0.02),
                _ => false,
            }
        }
        let written = self.text_for(dir, extra);
        let mut extra = extra.to_vec();
        for (key, value) in extra.iter_mut() {
            if *key == "sampler"
                && let Some(surrogate) = value.get_mut("surrogate").and_then(toml::Value::as_table_mut)
            {
                surrogate.retain(|k, v| !unwritten_before(k, v));
            }
        }
        (written, self.text_for(dir, &extra))
    }
}

/// The key of `table` a deserialization error is about. First the parser's span (exact for
/// plain structs); failing that (tagged enums and typetag buffer their input and lose it),
/// the key whose removal changes the error.
fn locate_key<T: DeserializeOwned>(table: &toml::Table, message: &str) -> Option<String> {
    if message.starts_with("missing field") {
        return None; // about the table, which the message's field belongs to
    }
    if let Ok(text) = toml::to_string(table)
        && let Err(e) = toml::from_str::<T>(&text)
        && let Some(span) = e.span()
        && span.start < span.end
        && span.end <= text.len()
    {
        let start = text[..span.start].rfind('\n').map_or(0, |i| i + 1);
        let line = text[start..].lines().next().unwrap_or("");
        if !line.trim_start().starts_with('[')
            && let Some((k, _)) = line.split_once('=')
        {
            return Some(k.trim().trim_matches('"').to_string());
        }
    }
    if message.starts_with("unknown field") {
        return None; // the message names it
    }
    table.keys().filter(|k| k.as_str() != "type").find_map(|k| {
        let mut t = table.clone();
        t.remove(k);
        match toml::Value::Table(t).try_into::<T>() {
            Ok(_) => Some(k.clone()),
            Err(e) if one_line(&e) != message => Some(k.clone()),
            Err(_) => None,
        }
    })
}

/// Parameter names become CSV column names: they must be distinct from each other and
/// from the two extra columns.
fn check_names(file: &Path, names: &[String]) -> anyhow::Result<()> {
    for (i, n) in names.iter().enumerate() {
        if n == "ln_likelihood" || n == "ln_prior" {
            return Err(bad_input(format!(
                "{}: parameter `{n}`: the name is reserved for a column of samples.csv; rename it",
                file.display()
            )));
        }
        if names[..i].contains(n) {
            return Err(bad_input(format!("{}: parameter `{n}` is named twice", file.display())));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    }

    /// config.toml states every correction setting; the fingerprint leaves out exactly the
    /// values that config.toml did not carry before 2026-12-24 (a fixed correction at the
    /// then defaults), so older run directories resume, and nothing else.
    #[test]
    fn the_fingerprint_text_leaves_out_only_what_older_runs_did_not_write() {
        use pisces_samplers::surrogate::{CorrectionMode, SurrogateOptions};
        let scratch = tempfile::tempdir().unwrap();
        let dir = scratch.path().to_path_buf();
        let p = write(&dir, "a.toml", "[model]\ntype = \"x\"\n");
        let c = LoadedConfig::load(&p, &[]).unwrap();
        let texts = |options: SurrogateOptions| {
            let mut sampler = toml::Table::new();
            sampler.insert("surrogate".into(), toml::Value::try_from(&options).unwrap());
            let extra = [("sampler", toml::Value::Table(sampler))];
            c.texts_for(&dir, &extra)
        };
        let (written, fingerprinted) =
            texts(SurrogateOptions { correction: CorrectionMode::Fixed, ..Default::default() });
        for line in
            ["correction = \"fixed\"", "correction_batch = 16", "correction_min = 48", "correction_precision = 0.02"]
        {
            assert!(written.contains(line), "{written}");
            assert!(!fingerprinted.contains(line), "{fingerprinted}");
        }
        assert!(fingerprinted.contains("correction_samples = 500"), "{fingerprinted}");
        let (written, fingerprinted) = texts(SurrogateOptions::default());
        assert!(written.contains("correction = \"sized\"") && fingerprinted.contains("correction = \"sized\""));
        let (_, fingerprinted) = texts(SurrogateOptions { correction_batch: 32, ..Default::default() });
        assert!(fingerprinted.contains("correction_batch = 32"), "{fingerprinted}");
    }

    #[test]
    fn messages_name_file_and_field() {
        let scratch = tempfile::tempdir().unwrap();
        let dir = scratch.path().to_path_buf();
        let p = write(&dir, "a.toml", "[prior.x]\ntype = \"uniform\"\nlo = 1\nhigh = 2\n");
        let c = LoadedConfig::load(&p, &[]).unwrap();
        let e = format!("{:#}", c.problem_config().unwrap_err());
        assert!(e.contains("a.toml") && e.contains("prior.x") && e.contains("lo"), "{e}");

        let p = write(&dir, "b.toml", "[modle]\ntype = \"x\"\n");
        let e = format!("{:#}", LoadedConfig::load(&p, &[]).unwrap_err());
        assert!(e.contains("b.toml") && e.contains("modle"), "{e}");

        let p = write(&dir, "c.toml", "[sampler]\ntype = \"tmcmc\"\n");
        let c = LoadedConfig::load(&p, &["sampler.samples=5".into(), "base_dir=\"sub\"".into()]).unwrap();
        assert_eq!(c.table["sampler"]["samples"].as_integer(), Some(5));
        assert_eq!(c.base_dir, super::super::output::absolute(&dir.join("sub")));
        let text = c.text_for(&dir.join("runs/x"), &[]);
        assert!(text.contains("base_dir = \"../../sub\""), "{text}");
    }

    /// What an MPI worker does: build the problem from the files rank 0 read, in a
    /// directory that does not exist on this machine; the same posterior comes out.
    #[test]
    fn problems_build_from_shipped_files() {
        let dir = std::env::temp_dir().join(format!("pisces-ship-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        write(&dir, "design.csv", "a,b\n1,0\n1,1\n1,2\n");
        write(&dir, "data.json", r#"{"values": [0.1, 1.2, 1.9], "channels": ["y", "y", "y"]}"#);
        let p = write(
            &dir,
            "lin.toml",
            "[model]\ntype = \"linear_gaussian\"\ndesign_file = \"design.csv\"\n\
             [noise]\ntype = \"gaussian_known\"\nsigma = 0.5\n[data]\nfile = \"data.json\"\n\
             [prior.a]\ntype = \"uniform\"\nlow = -3\nhigh = 3\n[prior.b]\ntype = \"uniform\"\nlow = -3\nhigh = 3\n",
        );
        let c = LoadedConfig::load(&p, &[]).unwrap();
        let ctx = c.context();
        let here = c.build_problem_in(&ctx).unwrap();
        let files = ctx.files_read();
        assert_eq!(files.len(), 2, "{:?}", files.keys());
        std::fs::remove_dir_all(&dir).unwrap();

        let there = c.build_problem_in(&BuildContext::with_files(&c.base_dir, files)).unwrap();
        assert_eq!(here.posterior.names(), there.posterior.names());
        for t in [[0.3, 0.7], [-1.0, 2.0]] {
            assert_eq!(here.posterior.ln_likelihood(&t).to_bits(), there.posterior.ln_likelihood(&t).to_bits());
        }
        // Without them, the build fails naming the missing file.
        let e = format!("{:#}", c.build_problem_in(&BuildContext::new(&c.base_dir)).unwrap_err());
        assert!(e.contains("design.csv"), "{e}");
    }
}
