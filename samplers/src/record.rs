//! What steps and runs report, whichever sampler made them: a small common summary that
//! the driver, progress lines, stage plots, SBC and compare read, beside the sampler's own
//! record, which is written to `summary.json` as the sampler serialises it and read back
//! typed ([`StepRecord::detail`]) by code that knows the sampler.
//!
//! A sampler's record types implement [`StepReport`] and [`RunReport`], and are
//! registered under the sampler's name with [`register_records!`](crate::register_records),
//! so that a `summary.json` read back (by `pisces plot`, `pisces compare`) gets its common
//! summaries from the same code that made them. A sampler written in a user's own binary
//! registers there; a record of an unregistered sampler reads back with an empty summary.

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

/// What every step reports (a TMCMC stage, a Metropolis block, a surrogate step).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct StepSummary {
    /// The step's number as its sampler counts it (TMCMC stages from 1, blocks from 0).
    pub index: usize,
    /// The tempering exponent after the step (samplers that temper).
    pub exponent: Option<f64>,
    /// The acceptance rate of the step's moves (none for a step that moves nothing).
    pub acceptance: Option<f64>,
    /// ln S, the step's log-increment of the evidence (samplers that estimate it).
    pub ln_s: Option<f64>,
    /// Model evaluations during the step.
    pub evaluations: u64,
}

/// What every run reports beside its samples and evidence.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct RunSummary {
    /// Why the result is degenerate or unreliable (empty when there is no reason known).
    pub warnings: Vec<String>,
    /// The number of independent chains (samplers that run chains to convergence).
    pub chains: Option<usize>,
    /// The largest split R-hat over the parameters (the same samplers).
    pub max_rhat: Option<f64>,
    /// Exact model runs beside what plain TMCMC would have needed (samplers that stand in
    /// an emulator for the model).
    pub cost: Option<Cost>,
}

/// Exact-run cost beside what plain TMCMC would have needed (for the summary and the CLI).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Cost {
    /// Exact model runs (training and correction; failures included).
    pub exact_runs: u64,
    /// Plain TMCMC with the same N, tempering stages and chain lengths.
    pub plain_tmcmc_runs: u64,
    /// Emulator predictions.
    pub emulator_calls: u64,
}

/// A sampler's per-step record.
pub trait StepReport: Clone + Serialize + DeserializeOwned + Send + Sync {
    /// The part every sampler reports.
    fn summary(&self) -> StepSummary;
}

/// A sampler's whole-run record.
pub trait RunReport: Serialize + DeserializeOwned {
    /// The part every sampler reports.
    fn summary(&self) -> RunSummary;
}

/// One step's record: the common summary and the sampler's own record. Serialised as the
/// sampler's record alone (`summary.json` `steps`).
#[derive(Debug, Clone, PartialEq)]
pub struct StepRecord {
    pub summary: StepSummary,
    detail: serde_json::Value,
}

/// A run's diagnostics: the common summary and the sampler's own record. Serialised as the
/// sampler's record alone (`summary.json` `diagnostics`).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RunDiagnostics {
    pub summary: RunSummary,
    detail: serde_json::Value,
}

/// The record could not be written as JSON or read back as the type asked for.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct RecordError(String);

fn to_value<T: Serialize>(r: &T) -> serde_json::Value {
    // Records are plain structs of numbers, strings and lists: they always serialise (a
    // non-finite f64 becomes `null`, read back as NaN by `null_as_nan`).
    serde_json::to_value(r).unwrap_or_else(|e| serde_json::Value::String(format!("unserialisable record: {e}")))
}

impl StepRecord {
    /// The record of a step from its sampler's own.
    pub fn new<R: StepReport>(record: &R) -> Self {
        StepRecord { summary: record.summary(), detail: to_value(record) }
    }
    /// A record read back (from `summary.json`) of a step of sampler `sampler`: its summary
    /// by the sampler's registered reader, empty if the sampler is not registered here.
    pub fn read(sampler: &str, detail: serde_json::Value) -> Result<Self, RecordError> {
        let summary = match registered(sampler) {
            Some(k) => (k.step)(&detail).map_err(|e| RecordError(format!("a `{sampler}` step record: {e}")))?,
            None => StepSummary::default(),
        };
        Ok(StepRecord { summary, detail })
    }
    /// The sampler's own record, as its type.
    pub fn detail<R: DeserializeOwned>(&self) -> Result<R, RecordError> {
        R::deserialize(&self.detail).map_err(|e| RecordError(e.to_string()))
    }
}

impl RunDiagnostics {
    /// A run's diagnostics from its sampler's own record.
    pub fn new<R: RunReport>(record: &R) -> Self {
        RunDiagnostics { summary: record.summary(), detail: to_value(record) }
    }
    /// Diagnostics read back (see [`StepRecord::read`]).
    pub fn read(sampler: &str, detail: serde_json::Value) -> Result<Self, RecordError> {
        let summary = match registered(sampler) {
            Some(k) => (k.run)(&detail).map_err(|e| RecordError(format!("`{sampler}` run diagnostics: {e}")))?,
            None => RunSummary::default(),
        };
        Ok(RunDiagnostics { summary, detail })
    }
    /// The sampler's own record, as its type.
    pub fn detail<R: DeserializeOwned>(&self) -> Result<R, RecordError> {
        R::deserialize(&self.detail).map_err(|e| RecordError(e.to_string()))
    }
    /// Why the result is degenerate or unreliable.
    pub fn warnings(&self) -> &[String] {
        &self.summary.warnings
    }
}

impl Serialize for StepRecord {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        self.detail.serialize(s)
    }
}

impl Serialize for RunDiagnostics {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        self.detail.serialize(s)
    }
}

/// How to read a sampler's records back: registered once per sampler name with
/// [`register_records!`](crate::register_records).
pub struct RecordKind {
    /// The sampler's name (`RunResult::sampler`, `summary.json` `sampler`).
    pub sampler: &'static str,
    step: fn(&serde_json::Value) -> Result<StepSummary, serde_json::Error>,
    run: fn(&serde_json::Value) -> Result<RunSummary, serde_json::Error>,
}

impl RecordKind {
    /// The readers of step records `S` and run records `R` of sampler `sampler`.
    pub const fn of<S: StepReport, R: RunReport>(sampler: &'static str) -> Self {
        RecordKind { sampler, step: step_summary::<S>, run: run_summary::<R> }
    }
}

fn step_summary<S: StepReport>(v: &serde_json::Value) -> Result<StepSummary, serde_json::Error> {
    S::deserialize(v).map(|r| r.summary())
}

fn run_summary<R: RunReport>(v: &serde_json::Value) -> Result<RunSummary, serde_json::Error> {
    R::deserialize(v).map(|r| r.summary())
}

inventory::collect!(RecordKind);

/// The registered readers of sampler `name`'s records.
pub fn registered(name: &str) -> Option<&'static RecordKind> {
    inventory::iter::<RecordKind>.into_iter().find(|k| k.sampler == name)
}

/// Register how a sampler's records read back from `summary.json`:
/// `register_records!("my_sampler", MyStep, MyRun);` at the top level of the crate that
/// defines them (a user's binary included).
#[macro_export]
macro_rules! register_records {
    ($name:expr, $step:ty, $run:ty) => {
        $crate::inventory::submit! { $crate::record::RecordKind::of::<$step, $run>($name) }
    };
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metropolis::{MetropolisBlock, MetropolisDiagnostics};
    use crate::surrogate::SurrogateStage;
    use crate::tmcmc::TmcmcStage;

    /// Records written to JSON read back under their sampler's name with the same summary
    /// and the same record, NaN (JSON `null`) included; an unregistered sampler's keep
    /// their record and get an empty summary; a record of another sampler is refused.
    #[test]
    fn records_read_back_by_sampler_name() {
        let stage = TmcmcStage {
            stage: 3,
            q: 0.25,
            ln_s: -1.5,
            acceptance_walk: f64::NAN,
            evaluations: 7,
            ..Default::default()
        };
        let r = StepRecord::new(&stage);
        assert_eq!(
            r.summary,
            StepSummary { index: 3, exponent: Some(0.25), acceptance: Some(0.0), ln_s: Some(-1.5), evaluations: 7 }
        );
        let json = serde_json::to_string(&r).unwrap();
        assert!(json.contains("null") && !json.contains("exponent"), "{json}");
        let back = StepRecord::read("tmcmc", serde_json::from_str(&json).unwrap()).unwrap();
        assert_eq!(back, r);
        let typed: TmcmcStage = back.detail().unwrap();
        assert!(typed.acceptance_walk.is_nan() && typed.q == 0.25 && typed.stage == 3);
        let bits: TmcmcStage = postcard::from_bytes(&postcard::to_stdvec(&stage).unwrap()).unwrap();
        assert_eq!(bits.acceptance_walk.to_bits(), f64::NAN.to_bits());

        let unknown = StepRecord::read("someone_elses", serde_json::from_str(&json).unwrap()).unwrap();
        assert_eq!(unknown.summary, StepSummary::default());
        assert_eq!(serde_json::to_string(&unknown).unwrap(), json);
        let e = StepRecord::read("metropolis", serde_json::from_str(&json).unwrap()).unwrap_err();
        assert!(e.to_string().contains("`metropolis` step record"), "{e}");

        let block =
            MetropolisBlock { block: 2, acceptance: vec![0.3, f64::NAN, 0.5], evaluations: 9, ..Default::default() };
        let b = StepRecord::new(&block);
        assert_eq!((b.summary.index, b.summary.acceptance, b.summary.exponent), (2, Some(0.4), None));
        let none = StepRecord::new(&MetropolisBlock { acceptance: vec![f64::NAN], ..Default::default() });
        assert_eq!(none.summary.acceptance, None);

        let correction = SurrogateStage {
            stage: 5,
            kind: "correction".into(),
            q: 1.0,
            ln_s: -0.01,
            exact_runs: 500,
            correction_accepted: Some(true),
            ..Default::default()
        };
        let c = StepRecord::new(&correction).summary;
        assert_eq!((c.exponent, c.acceptance, c.ln_s, c.evaluations), (Some(1.0), None, None, 500));

        let m = RunDiagnostics::new(&MetropolisDiagnostics {
            chains: 4,
            draws_per_chain: 10,
            acceptance: vec![0.2; 4],
            parameters: vec![],
            max_rhat: f64::NAN,
            min_ess: f64::NAN,
        });
        let text = serde_json::to_string(&m).unwrap();
        let back = RunDiagnostics::read("metropolis", serde_json::from_str(&text).unwrap()).unwrap();
        assert_eq!(back.summary.chains, Some(4));
        assert!(back.summary.max_rhat.unwrap().is_nan() && back.warnings().is_empty());
    }
}
