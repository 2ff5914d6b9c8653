//! `timing.json`: the wall-clock record of a run directory (not reproducible; summary.json
//! is). One typed record, written and read through [`Timing`]: every invocation of a run
//! killed and resumed ([`Invocation`]), this invocation's steps, bridge-sampling time,
//! failures, and under MPI rank 0's traffic. Records written before invocations were
//! recorded (no `invocations` key: they hold the last invocation only) read as well. An SBC
//! directory's `timing.json` is the smaller [`SbcTiming`].

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// One `pisces run` invocation on a run directory: a run killed and resumed has several.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Invocation {
    pub started_unix_seconds: f64,
    pub seconds: f64,
    /// Threads of this process (rank 0 under MPI).
    pub threads: usize,
    /// MPI ranks (1 without MPI) and the threads of each other rank.
    #[serde(default = "one")]
    pub ranks: usize,
    #[serde(default)]
    pub worker_threads: Vec<usize>,
    /// Sampler steps this invocation ran (0: a finished run re-summarised with bridge
    /// sampling, which runs the model; without it a re-summarise is not recorded).
    pub steps_run: usize,
    /// The model's code path on this invocation's machine (the swimmer's SIMD path: every
    /// path gives the same bits, so it says how fast, not what); absent for a model with one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub code_path: Option<String>,
}

fn one() -> usize {
    1
}

/// One step's wall-clock time (`step` counted from 1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepTime {
    pub step: usize,
    pub seconds: f64,
}

/// What rank 0 spent on the MPI workers, as plain numbers: its cost per remote evaluation
/// is `busy_seconds / remote_evaluations`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrafficReport {
    pub messages_sent: u64,
    pub messages_received: u64,
    pub bytes_sent: u64,
    pub bytes_received: u64,
    pub remote_evaluations: u64,
    pub local_evaluations: u64,
    pub busy_seconds: f64,
    /// `busy_seconds` per remote evaluation, in microseconds.
    pub busy_us_per_remote_evaluation: f64,
}

/// `DIR/timing.json`. The fields in the order of the file; those an older record may lack
/// read as their defaults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Timing {
    #[serde(default)]
    pub note: String,
    /// Wall-clock seconds of all invocations together (the cost of the run); in a record
    /// without `invocations`, of the last invocation.
    pub total_seconds: f64,
    /// Every invocation, the last one this record's; `None` in a record from before they
    /// were recorded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub invocations: Option<Vec<Invocation>>,
    /// Threads of this process (rank 0 under MPI).
    #[serde(default)]
    pub threads: usize,
    /// Rank 0's messages to and from the workers (with more than one rank).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mpi: Option<TrafficReport>,
    #[serde(default)]
    pub started_unix_seconds: f64,
    /// Whether this invocation was `--resume`d.
    #[serde(default)]
    pub resume_option: bool,
    /// This invocation's steps.
    #[serde(default)]
    pub steps: Vec<StepTime>,
    #[serde(default)]
    pub bridge_seconds: Option<f64>,
    /// This invocation's first failed evaluation and its failures by reason.
    #[serde(default)]
    pub first_failure: Option<String>,
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub failures_by_reason: BTreeMap<String, u64>,
}

/// Why `timing.json` could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum TimingError {
    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{}: not a timing record: {source}", path.display())]
    Json { path: PathBuf, source: serde_json::Error },
}

impl Timing {
    /// The `note` every record carries.
    pub const NOTE: &'static str = "wall-clock times of every invocation (total_seconds: all together; steps: the last one); not reproducible (summary.json is)";

    /// The record after `current`, carrying the earlier invocations of a resumed run.
    pub fn new(previous: &[Invocation], current: Invocation, resume: bool, steps: Vec<StepTime>) -> Timing {
        let mut invocations = previous.to_vec();
        invocations.push(current.clone());
        Timing {
            note: Self::NOTE.to_string(),
            total_seconds: invocations.iter().map(|i| i.seconds).sum(),
            invocations: Some(invocations),
            threads: current.threads,
            mpi: None,
            started_unix_seconds: current.started_unix_seconds,
            resume_option: resume,
            steps,
            bridge_seconds: None,
            first_failure: None,
            failures_by_reason: BTreeMap::new(),
        }
    }

    /// Record this invocation's failed evaluations.
    pub fn set_failures(&mut self, f: &pisces_core::Failures) {
        self.first_failure = f.first.clone();
        self.failures_by_reason = f.by_reason.clone();
    }

    /// Every invocation the record counts: a record from before invocations were recorded
    /// counts as one (its `total_seconds`, threads, start and steps).
    pub fn all_invocations(&self) -> Vec<Invocation> {
        match &self.invocations {
            Some(list) => list.clone(),
            None => vec![Invocation {
                started_unix_seconds: self.started_unix_seconds,
                seconds: self.total_seconds,
                threads: self.threads,
                ranks: 1,
                worker_threads: vec![],
                steps_run: self.steps.len(),
                code_path: None,
            }],
        }
    }

    /// The record from its JSON text.
    pub fn from_json(text: &str) -> serde_json::Result<Timing> {
        serde_json::from_str(text)
    }

    /// The JSON text of the record, as written: pretty, with a final newline.
    pub fn to_json(&self) -> String {
        super::json_text(self)
    }

    /// `dir`'s record; `Ok(None)` when there is none.
    pub fn read(dir: &Path) -> Result<Option<Timing>, TimingError> {
        read_record(dir)
    }

    /// Write the record to `dir` atomically.
    pub fn write(&self, dir: &Path) -> Result<(), TimingError> {
        write_record(dir, self)
    }
}

/// One `pisces sbc` invocation on an SBC directory (a resumed SBC has several).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SbcInvocation {
    /// When it started (`null` where an older record did not say).
    pub started_unix_seconds: Option<f64>,
    pub seconds: f64,
    pub threads: usize,
    /// Replicates it finished.
    pub replicates_run: usize,
}

/// An SBC directory's `timing.json`: every invocation's wall-clock time, rewritten after
/// each replicate so that a killed invocation's time is not lost.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SbcTiming {
    pub note: String,
    /// All invocations together: the wall-clock cost of the SBC.
    pub total_seconds: f64,
    pub invocations: Vec<SbcInvocation>,
}

impl SbcTiming {
    /// The `note` every record carries.
    pub const NOTE: &'static str =
        "wall-clock times of every invocation (total_seconds: all together); not reproducible";

    /// The record after `current`, carrying the earlier invocations.
    pub fn new(previous: &[SbcInvocation], current: SbcInvocation) -> SbcTiming {
        let mut invocations = previous.to_vec();
        invocations.push(current);
        SbcTiming { note: Self::NOTE.into(), total_seconds: invocations.iter().map(|i| i.seconds).sum(), invocations }
    }

    /// `dir`'s record; `Ok(None)` when there is none.
    pub fn read(dir: &Path) -> Result<Option<SbcTiming>, TimingError> {
        read_record(dir)
    }

    /// Write the record to `dir` atomically.
    pub fn write(&self, dir: &Path) -> Result<(), TimingError> {
        write_record(dir, self)
    }
}

/// `dir/timing.json` as a `T`; `Ok(None)` when there is none.
fn read_record<T: serde::de::DeserializeOwned>(dir: &Path) -> Result<Option<T>, TimingError> {
    let path = dir.join(super::TIMING);
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(source) => return Err(TimingError::Io { path, source }),
    };
    serde_json::from_str(&text).map(Some).map_err(|source| TimingError::Json { path, source })
}

/// Write `record` to `dir/timing.json` atomically, as [`super::json_text`].
fn write_record<T: Serialize>(dir: &Path, record: &T) -> Result<(), TimingError> {
    let path = dir.join(super::TIMING);
    pisces_core::file::write_atomic(&path, super::json_text(record).as_bytes())
        .map_err(|source| TimingError::Io { path, source })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn invocation(seconds: f64) -> Invocation {
        Invocation {
            started_unix_seconds: 1.5,
            seconds,
            threads: 2,
            ranks: 1,
            worker_threads: vec![],
            steps_run: 3,
            code_path: Some("avx2".into()),
        }
    }

    #[test]
    fn an_sbc_record_reads_back_and_adds_up() {
        let dir = std::env::temp_dir().join(format!("pisces-sbc-timing-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        assert_eq!(SbcTiming::read(&dir).unwrap(), None);
        let a = SbcInvocation { started_unix_seconds: None, seconds: 1.5, threads: 2, replicates_run: 12 };
        let b = SbcInvocation { started_unix_seconds: Some(3.0), seconds: 0.25, threads: 1, replicates_run: 18 };
        let t = SbcTiming::new(std::slice::from_ref(&a), b);
        assert_eq!(t.total_seconds, 1.75);
        t.write(&dir).unwrap();
        assert_eq!(SbcTiming::read(&dir).unwrap().unwrap(), t);
        std::fs::write(dir.join(super::super::TIMING), "{}").unwrap();
        assert!(matches!(SbcTiming::read(&dir), Err(TimingError::Json { .. })));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_record_reads_back_and_writes_the_same_text() {
        let mut t = Timing::new(&[invocation(2.0)], invocation(0.25), true, vec![StepTime { step: 4, seconds: 0.125 }]);
        t.bridge_seconds = Some(0.5);
        let text = t.to_json();
        let back = Timing::from_json(&text).unwrap();
        assert_eq!(back, t);
        assert_eq!(back.to_json(), text);
        assert_eq!(back.total_seconds, 2.25);
        // The keys in the file's order; `mpi` and `failures_by_reason` only when present.
        let keys: Vec<String> = text
            .lines()
            .filter(|l| l.starts_with("  \""))
            .map(|l| l[3..].split('"').next().unwrap().to_string())
            .collect();
        assert_eq!(
            keys,
            [
                "note",
                "total_seconds",
                "invocations",
                "threads",
                "started_unix_seconds",
                "resume_option",
                "steps",
                "bridge_seconds",
                "first_failure"
            ]
        );
    }

    /// Every committed run directory's timing.json reads, and writes back byte for byte
    /// (the one without invocations, from before they were recorded, counts as one; those
    /// from before MPI ranks were recorded gain `ranks: 1` and `worker_threads: []`).
    #[test]
    fn committed_records_read_and_write_back_unchanged() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("results");
        let mut dirs = vec![];
        for group in std::fs::read_dir(&root).unwrap() {
            for run in std::fs::read_dir(group.unwrap().path()).into_iter().flatten() {
                let run = run.unwrap().path();
                if run.join(crate::run_dir::TIMING).is_file() && run.join(crate::run_dir::SUMMARY).is_file() {
                    dirs.push(run);
                }
            }
        }
        assert!(dirs.len() >= 30, "{} run directories", dirs.len());
        let mut old = 0;
        for dir in dirs {
            let text = std::fs::read_to_string(dir.join(crate::run_dir::TIMING)).unwrap();
            let t = Timing::read(&dir).unwrap().unwrap();
            let all = t.all_invocations();
            assert!(!all.is_empty());
            assert_eq!(Timing::from_json(&t.to_json()).unwrap(), t, "{}", dir.display());
            if t.invocations.is_some() {
                // Byte for byte, but for records from before invocations recorded MPI ranks
                // (the writer adds `ranks` and `worker_threads` with their defaults).
                if text.contains("\"ranks\"") {
                    assert_eq!(t.to_json(), text, "{}", dir.display());
                }
                assert!((all.iter().map(|i| i.seconds).sum::<f64>() - t.total_seconds).abs() < 1e-6);
            } else {
                old += 1;
                assert_eq!((all.len(), all[0].seconds), (1, t.total_seconds), "{}", dir.display());
            }
        }
        assert!(old >= 1, "the record from before invocations were recorded (results/smc_style)");
    }
}
