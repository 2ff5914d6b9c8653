//! The one loop every sampler runs in: init, step until finished, an observer after each
//! step, a checkpoint after init and after each step, resume from the last checkpoint.
//!
//! # Checkpoint file
//!
//! `DIR/checkpoint.bin`, replaced atomically (written to `DIR/checkpoint.bin.tmp`,
//! fsynced, renamed, directory fsynced). Layout: the 8-byte magic `PSCKPT01`, the payload
//! length (u64, little endian), the SHA-256 of the payload (32 bytes), the payload. The
//! payload is postcard (a compact binary serde format that keeps every f64 bit for bit,
//! −∞ and NaN included): a header (sampler name, fingerprint, steps done, evaluation
//! counts) followed by the sampler's state and the diagnostics of every step so far.
//!
//! # Counts
//!
//! A fresh run resets the posterior's evaluation counts to zero; a resumed run restores
//! the checkpoint's, so `RunResult::counts` covers the whole run either way.

use crate::sampler::{Progress, RunResult, SampleSet, Sampler, SamplerError};
use pisces_core::{EvalCounts, Posterior};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::io::Write;
use std::path::{Path, PathBuf};

/// Where and how to checkpoint a run.
#[derive(Debug, Clone)]
pub struct Checkpointing {
    /// The run directory (created if missing).
    pub dir: PathBuf,
    /// Hash of the configuration and data, given by the caller; a checkpoint with another
    /// fingerprint is refused.
    pub fingerprint: String,
    /// Continue from `dir`'s checkpoint if there is one (else start fresh).
    pub resume: bool,
}

/// Called after every step with (step index from 0, the step's samples ([`Sampler::step_samples`]),
/// that step's diagnostics as JSON). An error stops the run (the step is not checkpointed).
pub type Observer<'a> = dyn FnMut(usize, &SampleSet, &serde_json::Value) -> Result<(), SamplerError> + 'a;

/// File name of the checkpoint inside the run directory.
pub const CHECKPOINT_FILE: &str = "checkpoint.bin";
const MAGIC: &[u8; 8] = b"PSCKPT01";
const FORMAT: u32 = 1;

#[derive(Debug, Clone, Serialize, Deserialize)]
struct Header {
    format: u32,
    sampler: String,
    fingerprint: String,
    steps_done: u64,
    counts: EvalCounts,
}

/// A checkpoint read back.
#[derive(Debug, Clone)]
pub struct Loaded<S: Sampler> {
    pub steps_done: usize,
    pub counts: EvalCounts,
    pub state: S::State,
    pub diagnostics: Vec<S::Diagnostics>,
}

/// Path of the checkpoint in `dir`.
pub fn checkpoint_path(dir: &Path) -> PathBuf {
    dir.join(CHECKPOINT_FILE)
}

fn io_err(path: &Path, source: std::io::Error) -> SamplerError {
    SamplerError::Io { path: path.display().to_string(), source }
}

fn cp_err(path: &Path, reason: impl Into<String>) -> SamplerError {
    SamplerError::Checkpoint { path: path.display().to_string(), reason: reason.into() }
}

/// Write a checkpoint atomically.
pub fn save<S: Sampler>(
    cp: &Checkpointing,
    sampler: &S,
    steps_done: usize,
    counts: EvalCounts,
    state: &S::State,
    diagnostics: &[S::Diagnostics],
) -> Result<(), SamplerError> {
    std::fs::create_dir_all(&cp.dir).map_err(|e| io_err(&cp.dir, e))?;
    let path = checkpoint_path(&cp.dir);
    let header = Header {
        format: FORMAT,
        sampler: sampler.name().to_string(),
        fingerprint: cp.fingerprint.clone(),
        steps_done: steps_done as u64,
        counts,
    };
    let mut payload = postcard::to_stdvec(&header).map_err(|e| cp_err(&path, format!("cannot encode: {e}")))?;
    let body = postcard::to_stdvec(&(state, diagnostics)).map_err(|e| cp_err(&path, format!("cannot encode: {e}")))?;
    payload.extend_from_slice(&body);
    let digest = Sha256::digest(&payload);
    let tmp = cp.dir.join(format!("{CHECKPOINT_FILE}.tmp"));
    {
        let mut f = std::fs::File::create(&tmp).map_err(|e| io_err(&tmp, e))?;
        f.write_all(MAGIC).map_err(|e| io_err(&tmp, e))?;
        f.write_all(&(payload.len() as u64).to_le_bytes()).map_err(|e| io_err(&tmp, e))?;
        f.write_all(&digest).map_err(|e| io_err(&tmp, e))?;
        f.write_all(&payload).map_err(|e| io_err(&tmp, e))?;
        f.sync_all().map_err(|e| io_err(&tmp, e))?;
    }
    std::fs::rename(&tmp, &path).map_err(|e| io_err(&path, e))?;
    if let Ok(d) = std::fs::File::open(&cp.dir) {
        let _ = d.sync_all();
    }
    Ok(())
}

/// Read `dir`'s checkpoint: `Ok(None)` if there is none; an error if it is truncated,
/// corrupt, or from another sampler or fingerprint.
pub fn load<S: Sampler>(cp: &Checkpointing, sampler: &S) -> Result<Option<Loaded<S>>, SamplerError> {
    let path = checkpoint_path(&cp.dir);
    let bytes = match std::fs::read(&path) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(io_err(&path, e)),
    };
    let unusable = "it cannot be used; remove it to start again, or use a new --out";
    if bytes.len() < 48 || &bytes[..8] != MAGIC {
        if bytes.len() < 8 && MAGIC.starts_with(&bytes) {
            return Err(cp_err(&path, format!("truncated ({} bytes); {unusable}", bytes.len())));
        }
        return Err(cp_err(&path, format!("not a Pisces checkpoint of this version (or truncated); {unusable}")));
    }
    let len = u64::from_le_bytes(bytes[8..16].try_into().unwrap()) as usize;
    let payload = &bytes[48..];
    if payload.len() != len {
        return Err(cp_err(
            &path,
            format!("truncated or damaged: {} payload bytes where the header says {len}; {unusable}", payload.len()),
        ));
    }
    if Sha256::digest(payload).as_slice() != &bytes[16..48] {
        return Err(cp_err(&path, format!("corrupt: checksum mismatch; {unusable}")));
    }
    let (header, rest): (Header, &[u8]) =
        postcard::take_from_bytes(payload).map_err(|e| cp_err(&path, format!("corrupt header: {e}; {unusable}")))?;
    if header.format != FORMAT {
        return Err(cp_err(&path, format!("format version {} is not {FORMAT}; {unusable}", header.format)));
    }
    let mismatch = "the run directory was made with a different configuration or data; use a new --out or remove it";
    if header.sampler != sampler.name() {
        return Err(cp_err(
            &path,
            format!("written by sampler `{}`, this run uses `{}`: {mismatch}", header.sampler, sampler.name()),
        ));
    }
    if header.fingerprint != cp.fingerprint {
        return Err(cp_err(&path, mismatch));
    }
    let (state, diagnostics): (S::State, Vec<S::Diagnostics>) =
        postcard::from_bytes(rest).map_err(|e| cp_err(&path, format!("corrupt state: {e}; {unusable}")))?;
    Ok(Some(Loaded { steps_done: header.steps_done as usize, counts: header.counts, state, diagnostics }))
}

/// Run `sampler` to the end: init (or resume), step until finished, observe and
/// checkpoint after each step, and finish.
pub fn run<S: Sampler>(
    sampler: &S,
    post: &Posterior,
    checkpoint: Option<&Checkpointing>,
    progress: &dyn Progress,
    observer: &mut Observer,
) -> Result<RunResult, SamplerError> {
    let mut loaded = None;
    if let Some(cp) = checkpoint.filter(|c| c.resume) {
        loaded = load(cp, sampler)?;
        if loaded.is_none() {
            progress.end(&format!("no checkpoint in {}; starting a fresh run", cp.dir.display()));
        }
    }
    let (mut state, mut diagnostics, mut step) = match loaded {
        Some(l) => {
            post.set_counts(l.counts);
            progress.end(&format!("resumed from the checkpoint after {} step(s)", l.steps_done));
            (l.state, l.diagnostics, l.steps_done)
        }
        None => {
            post.set_counts(EvalCounts::default());
            let state = sampler.init(post, progress)?;
            if let Some(cp) = checkpoint {
                save(cp, sampler, 0, post.counts(), &state, &[])?;
            }
            (state, Vec::new(), 0)
        }
    };
    while !sampler.is_finished(&state) {
        let (next, diag) = sampler.step(post, state, progress)?;
        state = next;
        let json = serde_json::to_value(&diag)
            .map_err(|e| SamplerError::Failed(format!("cannot write step diagnostics: {e}")))?;
        diagnostics.push(diag);
        observer(step, &sampler.step_samples(&state), &json)?;
        step += 1;
        if let Some(cp) = checkpoint {
            save(cp, sampler, step, post.counts(), &state, &diagnostics)?;
        }
    }
    sampler.finish(post, &state, &diagnostics)
}

/// An observer that does nothing.
pub fn no_observer() -> impl FnMut(usize, &SampleSet, &serde_json::Value) -> Result<(), SamplerError> {
    |_, _, _| Ok(())
}
