//! The forward model seam: parameters in, named output channels out.

use std::collections::BTreeMap;
use std::fmt::Debug;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

/// Why a model could not be built or evaluated.
#[derive(Debug, Clone, thiserror::Error, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum ModelError {
    /// The configuration is inconsistent (field named, reason given).
    #[error("invalid model configuration: field `{field}`: {reason}")]
    Config { field: String, reason: String },
    /// A parameter vector of the wrong length reached the model.
    #[error("model expects {expected} parameters, got {got}")]
    Dimension { expected: usize, got: usize },
    /// The simulation failed for these parameters (diverged, left its valid range, ...).
    #[error("model evaluation failed: {0}")]
    Evaluation(String),
    /// The model cannot be reached at all (its server is down): not a property of the
    /// parameters, so the run stops at the end of the batch, keeping its checkpoint, instead
    /// of counting every later evaluation as failed.
    #[error("model unavailable: {0}")]
    Unavailable(String),
}

impl ModelError {
    /// Shorthand for a configuration error on `field`.
    pub fn config(field: impl Into<String>, reason: impl Into<String>) -> Self {
        ModelError::Config { field: field.into(), reason: reason.into() }
    }
}

/// The channel name of every output, in output order (e.g. `vx, vy, vx, vy, ...`).
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct OutputLayout {
    pub channels: Vec<String>,
}

impl OutputLayout {
    /// Number of outputs.
    pub fn len(&self) -> usize {
        self.channels.len()
    }
    /// True when the model has no outputs.
    pub fn is_empty(&self) -> bool {
        self.channels.is_empty()
    }
    /// Distinct channel names in order of first appearance.
    pub fn distinct(&self) -> Vec<String> {
        let mut out: Vec<String> = Vec::new();
        for c in &self.channels {
            if !out.contains(c) {
                out.push(c.clone());
            }
        }
        out
    }
}

/// A simulator: named parameters in, one value per output channel out.
///
/// Implementations are immutable after construction and may be evaluated from many
/// threads at once. A failed run returns `Err` (never panics, never returns NaN on purpose);
/// the posterior turns both errors and non-finite outputs into log-likelihood −∞.
pub trait ForwardModel: Send + Sync + Debug {
    /// Names of the inferred parameters, in the order `evaluate` takes them.
    fn param_names(&self) -> Vec<String>;
    /// Channel of every output.
    fn layout(&self) -> OutputLayout;
    /// Run the model.
    fn evaluate(&self, params: &[f64]) -> Result<Vec<f64>, ModelError>;
    /// The nominal ("true") parameter values from the configuration, if the model has them
    /// (used to make synthetic data).
    fn nominal(&self) -> Option<Vec<f64>> {
        None
    }
    /// How many evaluations to keep in flight at once, where that differs from the thread
    /// count (a remote model waits on the network, not a core); `None`: one per thread.
    fn concurrency(&self) -> Option<usize> {
        None
    }
    /// Run the model at every point of a batch, results in order. Default: `evaluate` one
    /// point after another. Override it where points share work (a kernel set up once, a
    /// vectorised or GPU evaluation), and say so with [`batched`](Self::batched).
    fn evaluate_batch(&self, params: &[Vec<f64>]) -> Vec<Result<Vec<f64>, ModelError>> {
        params.iter().map(|p| self.evaluate(p)).collect()
    }
    /// Whether [`evaluate_batch`](Self::evaluate_batch) should get whole batches (it is
    /// faster than `evaluate` on threads); then it spreads a batch over the cores itself,
    /// and its results must still each be a function of their point alone.
    fn batched(&self) -> bool {
        false
    }
    /// Which of several implementations with the same results runs on this machine (the
    /// swimmer's SIMD path: "scalar", "avx2", "avx512"), for the run's timing record;
    /// `None` for a model with one.
    fn code_path(&self) -> Option<&'static str> {
        None
    }
    /// Run on the implementation `name` of those [`code_path`](Self::code_path) names
    /// (`auto`: the fastest this machine has), for tests and benchmarks; an unknown name or
    /// one this machine lacks is a config error (field `code_path`). A model with one
    /// implementation accepts only `auto`.
    fn select_code_path(&mut self, name: &str) -> Result<(), ModelError> {
        match name {
            "auto" => Ok(()),
            _ => Err(ModelError::Config {
                field: "code_path".into(),
                reason: format!("`{name}`: this model has one implementation (only `auto`)"),
            }),
        }
    }
}

/// Where relative paths in a configuration are resolved, and where the files it names
/// come from: the disk, or a set of files shipped from another process (an MPI rank
/// building the same problem as rank 0 without a shared file system). Every file read
/// through the context is recorded, so that the caller can ship them. It also names the
/// [code path](ForwardModel::select_code_path) the model is to run on, if not `auto`.
#[derive(Debug, Clone, Default)]
pub struct BuildContext {
    pub base_dir: PathBuf,
    /// Files served instead of the disk, by resolved path.
    shipped: Arc<BTreeMap<PathBuf, Vec<u8>>>,
    /// Every file read so far, by resolved path.
    read: Arc<Mutex<BTreeMap<PathBuf, Vec<u8>>>>,
    /// The model's code path (`None`: `auto`).
    code_path: Option<String>,
}

impl BuildContext {
    /// Paths relative to `base_dir`, files from the disk.
    pub fn new(base_dir: impl Into<PathBuf>) -> Self {
        BuildContext { base_dir: base_dir.into(), ..Default::default() }
    }
    /// Context resolving paths relative to the directory of `config_file`.
    pub fn for_file(config_file: &Path) -> Self {
        Self::new(config_file.parent().map(Path::to_path_buf).unwrap_or_default())
    }
    /// Paths relative to `base_dir`, files from `files` (by resolved path) where they are
    /// there, else from the disk.
    pub fn with_files(base_dir: impl Into<PathBuf>, files: BTreeMap<PathBuf, Vec<u8>>) -> Self {
        BuildContext { base_dir: base_dir.into(), shipped: Arc::new(files), ..Default::default() }
    }
    /// The same context, building the model on code path `name` (`None` or `auto`: the
    /// fastest this machine has).
    pub fn with_code_path(mut self, name: Option<String>) -> Self {
        self.code_path = name.filter(|n| n != "auto");
        self
    }
    /// The code path the model is to run on (`None`: `auto`).
    pub fn code_path(&self) -> Option<&str> {
        self.code_path.as_deref()
    }
    /// Resolve a path written in the configuration.
    pub fn resolve(&self, p: &Path) -> PathBuf {
        if p.is_absolute() { p.to_path_buf() } else { self.base_dir.join(p) }
    }
    /// The bytes of a file (a resolved path), recorded for [`files_read`](Self::files_read).
    pub fn read(&self, path: &Path) -> std::io::Result<Vec<u8>> {
        let bytes = match self.shipped.get(path) {
            Some(b) => b.clone(),
            None => crate::config::read_input(path)?,
        };
        if let Ok(mut r) = self.read.lock() {
            r.insert(path.to_path_buf(), bytes.clone());
        }
        Ok(bytes)
    }
    /// A text file (UTF-8), as [`read`](Self::read).
    pub fn read_to_string(&self, path: &Path) -> std::io::Result<String> {
        String::from_utf8(self.read(path)?)
            .map_err(|_| std::io::Error::new(std::io::ErrorKind::InvalidData, "stream did not contain valid UTF-8"))
    }
    /// Every file read through this context (and its clones) so far, by resolved path.
    pub fn files_read(&self) -> BTreeMap<PathBuf, Vec<u8>> {
        self.read.lock().map(|r| r.clone()).unwrap_or_default()
    }
}

/// The `[model]` table of a configuration: `type = "..."` picks the implementation
/// (registered with `#[typetag::serde(name = "...")]`), `build` validates and constructs it.
#[typetag::serde(tag = "type")]
pub trait ModelConfig: Debug + Send + Sync {
    fn build(&self, ctx: &BuildContext) -> Result<Box<dyn ForwardModel>, ModelError>;
    /// Code from outside Pisces that this model runs (a plug-in library, a program), for the
    /// notice printed at the start of a run and the resume fingerprint; `None` by default.
    fn external_code(&self, _ctx: &BuildContext) -> Option<ExternalCode> {
        None
    }
}

/// Code from outside Pisces that a configuration makes Pisces run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ExternalCode {
    /// One line for the user, e.g. `running program model: python3 osc.py (in /dir)`.
    pub description: String,
    /// The files that hold the code, whose bytes the resume fingerprint covers.
    pub files: Vec<CodeFile>,
}

/// One file of [`ExternalCode`]: what it is, its name as the configuration writes it (for
/// records that do not depend on the working directory), and its resolved path.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CodeFile {
    /// `library`, `program` or `argument`.
    pub role: String,
    pub name: String,
    pub path: PathBuf,
}
