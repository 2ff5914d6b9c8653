//! The run directory `pisces run` writes: the names and paths of its files, the stage files
//! ([`stages`]), the wall-clock record ([`timing`]) and the directory's lock. The command
//! line writes a run directory through this module; the checkpoint files are the sampler
//! driver's ([`pisces_samplers::driver`]), framed as [`pisces_core::framed`] lays out.
//!
//! ```text
//! DIR/config.toml              effective configuration (after --set, --seed, --bridge)
//! DIR/samples.csv              posterior samples
//! DIR/stages/stage_NNN.csv     the samples after step NNN (1-based)
//! DIR/stages/checksums.sha256  SHA-256 of each stage file (`sha256sum -c` reads it)
//! DIR/summary.json             statistics, evidence, diagnostics (reproducible)
//! DIR/timing.json              wall-clock times, threads (not reproducible)
//! DIR/checkpoint.bin           the driver's checkpoint (kept after the run finishes)
//! DIR/checkpoint.steps         its step log
//! DIR/checkpoint.runs          the run journal (while a run is unfinished)
//! DIR/.pisces.lock             locked while a run writes the directory
//! ```

pub mod samples;
pub mod sbc;
pub mod stages;
pub mod summary;
pub mod timing;

pub use pisces_samplers::driver::{CHECKPOINT_FILE, JOURNAL_FILE, STEP_LOG_FILE};
pub use stages::{CHECKSUMS, STAGES};
pub use timing::Timing;

use std::io;
use std::path::{Path, PathBuf};

/// Effective configuration.
pub const CONFIG: &str = "config.toml";
/// Posterior samples.
pub const SAMPLES: &str = "samples.csv";
/// Statistics and diagnostics; written last, so its presence marks a finished run.
pub const SUMMARY: &str = "summary.json";
/// Wall-clock information (not reproducible).
pub const TIMING: &str = "timing.json";
/// Lock file of a run directory: held exclusively while a run writes it.
pub const LOCK: &str = ".pisces.lock";

/// The files directly in a run directory that a run writes (or removes): what an input
/// file may never be.
pub const OWN_FILES: [&str; 8] = [CONFIG, SAMPLES, SUMMARY, TIMING, CHECKPOINT_FILE, STEP_LOG_FILE, JOURNAL_FILE, LOCK];

/// The result files `pisces run` writes (not the checkpoint), in the order `--force`
/// removes them.
pub fn result_files(dir: &Path) -> Vec<PathBuf> {
    [SUMMARY, SAMPLES, TIMING, CONFIG].iter().map(|f| dir.join(f)).collect()
}

/// The checkpoint's files, removed by `--force`: checkpoint (and its temporary file), step
/// log, run journal.
pub fn checkpoint_files(dir: &Path) -> Vec<PathBuf> {
    let cp = dir.join(CHECKPOINT_FILE);
    vec![cp.clone(), pisces_core::file::temp_path(&cp), dir.join(STEP_LOG_FILE), dir.join(JOURNAL_FILE)]
}

/// The text of a JSON file of a run directory: `serde_json` pretty text plus a final newline.
pub fn json_text<T: serde::Serialize>(v: &T) -> String {
    serde_json::to_string_pretty(v).expect("JSON serialisation of plain data") + "\n"
}

/// Hex SHA-256 of `bytes`.
pub fn sha256_hex(bytes: &[u8]) -> String {
    use sha2::Digest as _;
    sha2::Sha256::digest(bytes).iter().map(|b| format!("{b:02x}")).collect()
}

/// An exclusive lock on a run directory, released when dropped (or the process dies).
#[derive(Debug)]
pub struct DirLock {
    _file: std::fs::File,
}

/// Why a run directory could not be locked.
#[derive(Debug, thiserror::Error)]
pub enum LockError {
    /// Another process holds it; its note (`pid N`) if it could be read.
    #[error("held by another process ({0})")]
    Held(String),
    #[error(transparent)]
    Io(#[from] io::Error),
}

/// Lock `dir` (which must exist) for writing, recording this process's id in the lock file.
pub fn lock_dir(dir: &Path) -> Result<DirLock, LockError> {
    use std::io::Write as _;
    let path = dir.join(LOCK);
    // Never through a link planted at the lock's name (it would write outside DIR).
    let mut f = pisces_core::file::open_no_follow(
        std::fs::OpenOptions::new().read(true).write(true).create(true).truncate(false),
        &path,
    )?;
    match f.try_lock() {
        Ok(()) => {}
        Err(std::fs::TryLockError::WouldBlock) => {
            let note = std::fs::read_to_string(&path).unwrap_or_default().trim().to_string();
            return Err(LockError::Held(note));
        }
        Err(std::fs::TryLockError::Error(e)) => return Err(LockError::Io(e)),
    }
    f.set_len(0)?;
    writeln!(f, "pid {}", std::process::id())?;
    Ok(DirLock { _file: f })
}
