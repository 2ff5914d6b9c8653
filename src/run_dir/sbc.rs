//! The SBC directory `pisces sbc` writes: its files' names, their typed records, and the
//! replicate files `--resume` reads back (each checked against its checksum and the SBC's
//! fingerprint).
//!
//! ```text
//! DIR/config.toml                  effective configuration
//! DIR/sbc.json                     what identifies the SBC (Manifest), checked by --resume
//! DIR/replicates/rep_NNNNNN.json   one finished replicate each (ReplicateFile)
//! DIR/partial/rep_NNNNNN/          an unfinished replicate's checkpoint
//! DIR/ranks.csv                    one row per ranked replicate and parameter
//! DIR/calibration.json             the calibration (CalibrationFile)
//! DIR/rank_histograms.{png,svg}    the rank histograms
//! DIR/timing.json                  wall-clock times (timing::SbcTiming; not reproducible)
//! DIR/.pisces.lock                 locked while an SBC writes the directory
//! ```

use super::{json_text, sha256_hex};
use crate::run_dir::samples::fmt_f64;
use pisces_core::EvalCounts;
use pisces_harness::sbc::{Calibration, Replicate};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// What identifies the SBC.
pub const MANIFEST: &str = "sbc.json";
/// Finished replicates, one file each.
pub const REPLICATES: &str = "replicates";
/// Unfinished replicates' checkpoints (`pisces_harness::sbc::Workspace::dir`).
pub const PARTIAL: &str = "partial";
/// Ranks of every replicate and parameter.
pub const RANKS: &str = "ranks.csv";
/// The calibration.
pub const CALIBRATION: &str = "calibration.json";
/// Stem of the rank-histogram pictures (`.png`, `.svg`).
pub const HISTOGRAMS: &str = "rank_histograms";

/// Format tags of the files.
pub const MANIFEST_FORMAT: &str = "pisces-sbc-1";
pub const REPLICATE_FORMAT: &str = "pisces-sbc-replicate-2";
/// Replicate files of Pisces before they carried a checksum: read, unchecked, with a warning.
pub const REPLICATE_FORMAT_UNCHECKED: &str = "pisces-sbc-replicate-1";
pub const CALIBRATION_FORMAT: &str = "pisces-sbc-calibration-1";

/// The files directly in an SBC directory that an SBC writes: what an input may never be.
pub const OWN_FILES: [&str; 6] =
    [MANIFEST, RANKS, CALIBRATION, super::TIMING, "rank_histograms.png", "rank_histograms.svg"];

/// `DIR/sbc.json`: what identifies the SBC, checked by `--resume`.
#[derive(Debug, Serialize, Deserialize, PartialEq)]
pub struct Manifest {
    pub format: String,
    /// SHA-256 of the effective configuration, the data file, the seed and L.
    pub fingerprint: String,
    pub sampler: String,
    pub seed: u64,
    pub draws: usize,
    pub parameters: Vec<String>,
}

/// `DIR/replicates/rep_NNNNNN.json`.
#[derive(Debug, Serialize, Deserialize)]
pub struct ReplicateFile {
    pub format: String,
    pub fingerprint: String,
    pub replicate: Replicate,
    /// [`ReplicateFile::digest`], so that `--resume` refuses a damaged file instead of
    /// ranking it (absent in the files of format 1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sha256: Option<String>,
}

impl ReplicateFile {
    /// The file of a finished replicate, with its checksum.
    pub fn new(fingerprint: &str, replicate: &Replicate) -> ReplicateFile {
        let mut f = ReplicateFile {
            format: REPLICATE_FORMAT.into(),
            fingerprint: fingerprint.into(),
            replicate: replicate.clone(),
            sha256: None,
        };
        f.sha256 = Some(f.digest());
        f
    }

    /// SHA-256 of the compact JSON of `format`, `fingerprint` and `replicate`: canonical
    /// (numbers read back bit for bit), so it covers every value the file holds.
    fn digest(&self) -> String {
        let canonical = serde_json::to_string(&(&self.format, &self.fingerprint, &self.replicate))
            .expect("JSON serialisation of plain data");
        sha256_hex(canonical.as_bytes())
    }

    /// The file's text.
    pub fn to_json(&self) -> String {
        json_text(self)
    }
}

/// The path of replicate `index`'s file in DIR.
pub fn replicate_file(dir: &Path, index: u64) -> PathBuf {
    dir.join(REPLICATES).join(format!("rep_{index:06}.json"))
}

/// Why the finished replicates of DIR could not be read.
#[derive(Debug, thiserror::Error)]
pub enum ReplicateError {
    #[error("{dir}: {name} is a symbolic link, which an SBC never writes through", dir = .dir.display())]
    Link { dir: PathBuf, name: &'static str },
    #[error("cannot read {}: {source}", .path.display())]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{} is damaged ({reason})", .path.display())]
    Damaged { path: PathBuf, reason: String },
    #[error("{} is not a replicate file of this Pisces (format `{format}`)", .path.display())]
    Foreign { path: PathBuf, format: String },
    #[error("{} belongs to another SBC (fingerprint or index)", .path.display())]
    OtherSbc { path: PathBuf },
}

/// The finished replicates among 0..r in DIR, each checked against its checksum and
/// `fingerprint`, and how many of them are unchecked files of format 1.
pub fn read_finished(
    dir: &Path,
    r: u64,
    fingerprint: &str,
) -> Result<(BTreeMap<u64, Replicate>, usize), ReplicateError> {
    for name in [REPLICATES, PARTIAL] {
        if std::fs::symlink_metadata(dir.join(name)).is_ok_and(|m| m.file_type().is_symlink()) {
            return Err(ReplicateError::Link { dir: dir.to_path_buf(), name });
        }
    }
    let mut done = BTreeMap::new();
    let mut unchecked = 0;
    for i in 0..r {
        let path = replicate_file(dir, i);
        let text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => continue,
            Err(source) => return Err(ReplicateError::Io { path, source }),
        };
        let file: ReplicateFile = match serde_json::from_str(&text) {
            Ok(f) => f,
            Err(e) => return Err(ReplicateError::Damaged { path, reason: e.to_string() }),
        };
        let intact = match (file.format.as_str(), &file.sha256) {
            (REPLICATE_FORMAT, Some(sum)) => *sum == file.digest(),
            (REPLICATE_FORMAT_UNCHECKED, None) => {
                unchecked += 1;
                true
            }
            (REPLICATE_FORMAT | REPLICATE_FORMAT_UNCHECKED, _) => false,
            _ => return Err(ReplicateError::Foreign { path, format: file.format }),
        };
        if !intact {
            return Err(ReplicateError::Damaged { path, reason: "its content does not match its sha256".into() });
        }
        if file.fingerprint != fingerprint || file.replicate.index != i {
            return Err(ReplicateError::OtherSbc { path });
        }
        done.insert(i, file.replicate);
    }
    Ok((done, unchecked))
}

/// A replicate the sampler failed on.
#[derive(Debug, Serialize)]
pub struct Failure {
    pub replicate: u64,
    pub reason: String,
}

/// `DIR/calibration.json`.
#[derive(Debug, Serialize)]
pub struct CalibrationFile<'a> {
    pub format: &'static str,
    pub sampler: &'a str,
    pub seed: u64,
    /// Replicates asked for (`calibration.replicates` counts those with ranks).
    pub replicates_requested: u64,
    pub calibration: &'a Calibration,
    /// Replicates the sampler failed on (left out of the calibration).
    pub failed: Vec<Failure>,
    /// Prior draws rejected over all replicates (model failed, degenerate noise).
    pub redraws: u64,
    /// Likelihood evaluations of all replicates' samplers.
    pub evaluations: EvalCounts,
}

impl<'a> CalibrationFile<'a> {
    /// The record of `calibration` over `all` replicates (failures, redraws and evaluations
    /// summed over them).
    pub fn new(sampler: &'a str, seed: u64, requested: u64, calibration: &'a Calibration, all: &[Replicate]) -> Self {
        let mut evaluations = EvalCounts::default();
        for rep in all {
            evaluations.evaluations += rep.evaluations.evaluations;
            evaluations.failures += rep.evaluations.failures;
        }
        let failed = all
            .iter()
            .filter_map(|rep| rep.failure.as_ref().map(|f| Failure { replicate: rep.index, reason: f.clone() }))
            .collect();
        CalibrationFile {
            format: CALIBRATION_FORMAT,
            sampler,
            seed,
            replicates_requested: requested,
            calibration,
            failed,
            redraws: all.iter().map(|rep| u64::from(rep.redraws)).sum(),
            evaluations,
        }
    }
}

/// `ranks.csv`: one row per ranked replicate and parameter.
pub fn ranks_csv(names: &[String], all: &[Replicate]) -> Result<String, csv::Error> {
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record(["replicate", "parameter", "truth", "rank", "fraction_below", "posterior_mean", "posterior_sd"])?;
    for rep in all {
        let Some(k) = &rep.ranks else { continue };
        for (p, name) in names.iter().enumerate() {
            w.write_record([
                rep.index.to_string(),
                name.clone(),
                fmt_f64(rep.truth[p]),
                k.ranks[p].to_string(),
                fmt_f64(k.fraction_below[p]),
                fmt_f64(k.posterior_mean[p]),
                fmt_f64(k.posterior_sd[p]),
            ])?;
        }
    }
    let bytes = w.into_inner().map_err(|e| csv::Error::from(e.into_error()))?;
    Ok(String::from_utf8(bytes).expect("CSV of UTF-8 fields"))
}
