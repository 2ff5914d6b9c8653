//! The sampler seam: plain-data state plus a step. The driver owns everything around it.

use crate::record::StepReport;
pub use crate::record::{RunDiagnostics, StepRecord};
use crate::target::Target;
use pisces_core::{EvalCounts, Posterior};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

/// Why a sampler could not run.
#[derive(Debug, thiserror::Error)]
pub enum SamplerError {
    /// Options out of range (field named).
    #[error("sampler option `{field}`: {reason}")]
    Options { field: String, reason: String },
    /// The run cannot go on (e.g. every sample has zero likelihood).
    #[error("{0}")]
    Failed(String),
    /// Checkpoint missing, corrupt, or from another configuration.
    #[error("checkpoint {path}: {reason}")]
    Checkpoint { path: String, reason: String },
    /// The model could not be reached (a server down): the run stopped before keeping the
    /// step, so that `--resume` redoes it once the model is back.
    #[error("the run stopped: {0}")]
    Unavailable(String),
    /// Reading or writing the run directory failed.
    #[error("{path}: {source}")]
    Io { path: String, source: std::io::Error },
}

impl SamplerError {
    /// Shorthand for an options error.
    pub fn options(field: impl Into<String>, reason: impl Into<String>) -> Self {
        SamplerError::Options { field: field.into(), reason: reason.into() }
    }
}

/// A set of samples with their log-likelihoods and log-priors, kept apart.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct SampleSet {
    pub samples: Vec<Vec<f64>>,
    pub ln_likelihood: Vec<f64>,
    pub ln_prior: Vec<f64>,
}

/// A log-evidence estimate with its standard error.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LogEvidence {
    pub value: f64,
    pub std_error: f64,
}

/// What a finished run hands to its caller.
#[derive(Debug, Clone)]
pub struct RunResult {
    /// Sampler name (`tmcmc`, `metropolis`).
    pub sampler: String,
    /// Parameter names, in sample order.
    pub names: Vec<String>,
    /// Equally weighted posterior samples.
    pub posterior: SampleSet,
    /// The sampler's own log-evidence estimate, if it makes one (TMCMC).
    pub log_evidence: Option<LogEvidence>,
    /// One diagnostics record per step (TMCMC stage, Metropolis block).
    pub steps: Vec<StepRecord>,
    /// Whole-run diagnostics (e.g. split R-hat and ESS per parameter).
    pub diagnostics: RunDiagnostics,
    /// Likelihood evaluations and failures over the whole run (exact model runs for the
    /// surrogate sampler).
    pub counts: EvalCounts,
}

/// Reading the f64 fields of diagnostics records: JSON has no NaN or infinity, so
/// `serde_json` writes them as `null`; `null` reads back as NaN. Binary formats (the
/// checkpoint's postcard) read every f64 as it was written.
pub mod null_as_nan {
    use serde::{Deserialize, Deserializer};

    /// One number (`#[serde(deserialize_with = "null_as_nan::number")]`).
    pub fn number<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        if d.is_human_readable() { Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN)) } else { f64::deserialize(d) }
    }

    /// A list of numbers.
    pub fn numbers<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
        if d.is_human_readable() {
            Ok(Vec::<Option<f64>>::deserialize(d)?.into_iter().map(|v| v.unwrap_or(f64::NAN)).collect())
        } else {
            Vec::<f64>::deserialize(d)
        }
    }
}

/// Progress inside one step (e.g. a TMCMC stage's chains), for a progress bar or log lines.
pub trait Progress: Sync {
    /// A step begins: `label` (e.g. "stage 3, q = 0.012"), `total` work units.
    fn begin(&self, label: &str, total: u64);
    /// `n` more units done.
    fn advance(&self, n: u64);
    /// The step ended; `summary` is one line about it.
    fn end(&self, summary: &str);
}

/// A `Progress` that shows nothing.
pub struct Silent;

impl Progress for Silent {
    fn begin(&self, _: &str, _: u64) {}
    fn advance(&self, _: u64) {}
    fn end(&self, _: &str) {}
}

/// A sampler: `init` makes the first state, `step` advances it, `is_finished` stops the
/// driver, `finish` turns the last state into a result. State must serialise exactly
/// (it is the checkpoint), and a step must be a pure function of (options, state), so that
/// a resumed run reproduces an uninterrupted one bit for bit. `T` is what it samples: a
/// [`Target`] (TMCMC samples any, the surrogate's stages an emulated one); the driver runs
/// samplers of the [`Posterior`], whose evaluations it counts and journals.
pub trait Sampler<T: Target + ?Sized = Posterior>: Sync {
    type State: Clone + Serialize + DeserializeOwned + Send + Sync;
    /// The per-step record (written to the step log and `summary.json`).
    type Diagnostics: StepReport;

    /// Short name, stored in checkpoints and results.
    fn name(&self) -> &'static str;
    /// The first state (e.g. prior samples and their likelihoods).
    fn init(&self, post: &T, progress: &dyn Progress) -> Result<Self::State, SamplerError>;
    /// One step (a TMCMC stage, a block of Metropolis iterations).
    fn step(
        &self,
        post: &T,
        state: Self::State,
        progress: &dyn Progress,
    ) -> Result<(Self::State, Self::Diagnostics), SamplerError>;
    /// Whether the run is complete.
    fn is_finished(&self, state: &Self::State) -> bool;
    /// The samples of the step just made (its stage file): TMCMC the stage's population; a
    /// sampler that [accumulates](Self::accumulates) its result the draws this step added.
    fn step_samples(&self, state: &Self::State) -> SampleSet;
    /// Whether the result is made of every step's [`step_samples`](Self::step_samples)
    /// (Metropolis: the draws kept in each block) rather than the last state. The driver then
    /// keeps them outside the state (in the step log beside the checkpoint, so that the
    /// checkpoint does not grow with the run) and hands them to [`finish`](Self::finish).
    fn accumulates(&self) -> bool {
        false
    }
    /// The result of a finished run: the last state, every step's diagnostics, and every
    /// step's samples if the sampler [accumulates](Self::accumulates) them (else empty).
    fn finish(
        &self,
        post: &T,
        state: &Self::State,
        diagnostics: &[Self::Diagnostics],
        draws: &[SampleSet],
    ) -> Result<RunResult, SamplerError>;
}
