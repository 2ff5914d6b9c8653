//! The one loop every sampler runs in: init, step until finished, an observer after each
//! step, a checkpoint after init and after each step, resume from the last checkpoint.
//!
//! # Checkpoint file
//!
//! `DIR/checkpoint.bin`, replaced atomically ([`pisces_core::file::write_atomic`]:
//! `DIR/.checkpoint.bin.tmp`, fsynced, renamed, directory fsynced). Layout: the 8-byte magic
//! `PSCKPT01`, the payload length (u64, little endian), the SHA-256 of the payload (32
//! bytes), the payload. The payload is postcard (a compact binary serde format that keeps
//! every f64 bit for bit, −∞ and NaN included): a header (format 2, sampler name,
//! fingerprint, steps done, evaluation counts, and the length and SHA-256 of the step log's
//! part that belongs to the checkpoint) followed by the sampler's state. Its size does not
//! grow with the number of steps.
//!
//! # Step log
//!
//! `DIR/checkpoint.steps`, append-only: the 8-byte magic `PSSTEP01`, then one record per step
//! (its length as u64 LE, then postcard of the step's diagnostics and, for a sampler that
//! [accumulates](Sampler::accumulates) its result over the steps, the samples the step
//! added). Each record is written and fsynced before the checkpoint that counts it; on
//! resume the log is checked against the checkpoint's length and checksum and cut back to
//! that length (records of a step the checkpoint does not count are dropped).
//!
//! # Run journal
//!
//! `DIR/checkpoint.runs` ([`pisces_core::journal`]): the evaluations of the step in progress,
//! appended as each finishes (only for a model slow enough to be worth it), emptied after
//! every checkpoint and deleted when the run is finished. A resumed run answers its
//! interrupted step's finished evaluations from it, so a run killed in the middle of a long
//! step (500 exact swimmer runs) loses none of them; the output is the same bits either way.
//!
//! # Counts
//!
//! A fresh run resets the posterior's evaluation counts to zero; a resumed run restores
//! the checkpoint's, so `RunResult::counts` covers the whole run either way.

use crate::sampler::{Progress, RunResult, SampleSet, Sampler, SamplerError, StepRecord};
use pisces_core::{EvalCounts, Journal, Posterior};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Arc;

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
/// that step's diagnostics). An error stops the run (the step is not checkpointed).
pub type Observer<'a> = dyn FnMut(usize, &SampleSet, &StepRecord) -> Result<(), SamplerError> + 'a;

/// File name of the checkpoint inside the run directory.
pub const CHECKPOINT_FILE: &str = "checkpoint.bin";
/// File name of the step log inside the run directory.
pub const STEP_LOG_FILE: &str = "checkpoint.steps";
/// File name of the run journal inside the run directory.
pub const JOURNAL_FILE: &str = "checkpoint.runs";
const MAGIC: &[u8; 8] = b"PSCKPT01";
const LOG_MAGIC: &[u8; 8] = b"PSSTEP01";
/// Format 2: diagnostics and accumulated samples moved from the checkpoint to the step log.
const FORMAT: u32 = 2;

#[derive(Debug, Clone, Serialize, Deserialize)]
struct Header {
    format: u32,
    sampler: String,
    fingerprint: String,
    steps_done: u64,
    counts: EvalCounts,
    /// Bytes of the step log that belong to this checkpoint, and their SHA-256.
    log_len: u64,
    log_sha256: [u8; 32],
}

/// A checkpoint read back, with its step log.
#[derive(Debug, Clone)]
pub struct Loaded<S: Sampler> {
    pub steps_done: usize,
    pub counts: EvalCounts,
    pub state: S::State,
    /// Every step's diagnostics.
    pub diagnostics: Vec<S::Diagnostics>,
    /// Every step's samples for a sampler that [accumulates](Sampler::accumulates) them
    /// (empty otherwise).
    pub draws: Vec<SampleSet>,
}

/// Path of the checkpoint in `dir`.
pub fn checkpoint_path(dir: &Path) -> PathBuf {
    dir.join(CHECKPOINT_FILE)
}

/// Path of the step log in `dir`.
pub fn step_log_path(dir: &Path) -> PathBuf {
    dir.join(STEP_LOG_FILE)
}

/// Path of the run journal in `dir`.
pub fn journal_path(dir: &Path) -> PathBuf {
    dir.join(JOURNAL_FILE)
}

/// Whether a run with `cp` will continue an earlier invocation's run journal (one killed
/// in a step, the first included, before its checkpoint).
pub fn continues_journal(cp: &Checkpointing) -> bool {
    cp.resume && Journal::is_of(&journal_path(&cp.dir), &cp.fingerprint)
}

/// The run journal, attached to the posterior while the run lasts.
struct Attached<'a> {
    post: &'a Posterior,
    journal: Arc<Journal>,
    /// Whether a failed write has been reported.
    warned: bool,
}

impl<'a> Attached<'a> {
    fn open(post: &'a Posterior, cp: &Checkpointing, progress: &dyn Progress) -> Result<Self, SamplerError> {
        let path = journal_path(&cp.dir);
        let journal = Journal::open(&path, &cp.fingerprint, cp.resume).map_err(|e| journal_err(&path, e))?;
        if !journal.is_empty() {
            progress.end(&format!(
                "the run journal holds {} finished evaluation(s) of the interrupted step; they are not run again",
                journal.len()
            ));
        }
        let journal = Arc::new(journal);
        post.set_journal(Some(journal.clone()));
        Ok(Attached { post, journal, warned: false })
    }

    /// After a checkpoint: the journal's records are no longer needed.
    fn saved(&mut self, progress: &dyn Progress) -> Result<(), SamplerError> {
        if let (Some(e), false) = (self.journal.error(), self.warned) {
            progress.end(&format!("warning: the run journal stopped recording ({e}); a resumed step repeats its runs"));
            self.warned = true;
        }
        self.journal.clear().map_err(|e| journal_err(self.journal.path(), e))
    }

    /// The run is finished: detach and delete the journal.
    fn remove(self) -> Result<(), SamplerError> {
        self.post.set_journal(None);
        self.journal.remove().map_err(|e| journal_err(self.journal.path(), e))
    }
}

impl Drop for Attached<'_> {
    fn drop(&mut self) {
        self.post.set_journal(None);
    }
}

fn journal_err(path: &Path, e: pisces_core::Error) -> SamplerError {
    match e {
        pisces_core::Error::Io { source, .. } => io_err(path, source),
        e => cp_err(path, e.to_string()),
    }
}

fn io_err(path: &Path, source: std::io::Error) -> SamplerError {
    SamplerError::Io { path: path.display().to_string(), source }
}

fn cp_err(path: &Path, reason: impl Into<String>) -> SamplerError {
    SamplerError::Checkpoint { path: path.display().to_string(), reason: reason.into() }
}

const UNUSABLE: &str = "it cannot be used; remove it to start again, or use a new --out";

/// Open the step log, never through a link planted at its name.
fn open_log(path: &Path, options: &mut std::fs::OpenOptions) -> Result<std::fs::File, SamplerError> {
    pisces_core::file::open_no_follow(options, path).map_err(|e| io_err(path, e))
}

/// The step log being written: its file, length and running SHA-256.
struct StepLog {
    path: PathBuf,
    file: std::fs::File,
    len: u64,
    hash: Sha256,
}

impl StepLog {
    /// A new, empty log in `dir` (replacing any earlier one).
    fn create(dir: &Path) -> Result<StepLog, SamplerError> {
        let path = step_log_path(dir);
        let mut file = open_log(&path, std::fs::OpenOptions::new().write(true).create(true).truncate(true))?;
        file.write_all(LOG_MAGIC).map_err(|e| io_err(&path, e))?;
        let mut hash = Sha256::new();
        hash.update(LOG_MAGIC);
        let mut log = StepLog { path, file, len: LOG_MAGIC.len() as u64, hash };
        log.sync()?;
        Ok(log)
    }

    /// The log of a loaded checkpoint: cut back to the checkpoint's part, appended to after it.
    fn reopen(dir: &Path, len: u64, hash: Sha256) -> Result<StepLog, SamplerError> {
        let path = step_log_path(dir);
        let file = open_log(&path, std::fs::OpenOptions::new().append(true))?;
        file.set_len(len).map_err(|e| io_err(&path, e))?;
        Ok(StepLog { path, file, len, hash })
    }

    /// Append one step's record.
    fn append<D: Serialize>(&mut self, diagnostics: &D, draws: &SampleSet) -> Result<(), SamplerError> {
        let body = postcard::to_stdvec(&(diagnostics, draws))
            .map_err(|e| cp_err(&self.path, format!("cannot encode a step: {e}")))?;
        let mut rec = Vec::with_capacity(8 + body.len());
        rec.extend_from_slice(&(body.len() as u64).to_le_bytes());
        rec.extend_from_slice(&body);
        self.file.write_all(&rec).map_err(|e| io_err(&self.path, e))?;
        self.hash.update(&rec);
        self.len += rec.len() as u64;
        self.sync()
    }

    fn sync(&mut self) -> Result<(), SamplerError> {
        self.file.sync_data().map_err(|e| io_err(&self.path, e))
    }

    fn digest(&self) -> [u8; 32] {
        self.hash.clone().finalize().into()
    }
}

/// Write a checkpoint atomically: `steps_done` steps, whose records `log` holds.
fn save<S: Sampler>(
    cp: &Checkpointing,
    sampler: &S,
    steps_done: usize,
    counts: EvalCounts,
    state: &S::State,
    log: &StepLog,
) -> Result<(), SamplerError> {
    let path = checkpoint_path(&cp.dir);
    let header = Header {
        format: FORMAT,
        sampler: sampler.name().to_string(),
        fingerprint: cp.fingerprint.clone(),
        steps_done: steps_done as u64,
        counts,
        log_len: log.len,
        log_sha256: log.digest(),
    };
    let mut payload = postcard::to_stdvec(&header).map_err(|e| cp_err(&path, format!("cannot encode: {e}")))?;
    let body = postcard::to_stdvec(state).map_err(|e| cp_err(&path, format!("cannot encode: {e}")))?;
    payload.extend_from_slice(&body);
    let digest = Sha256::digest(&payload);
    let mut bytes = Vec::with_capacity(48 + payload.len());
    bytes.extend_from_slice(MAGIC);
    bytes.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    bytes.extend_from_slice(&digest);
    bytes.extend_from_slice(&payload);
    pisces_core::file::write_atomic(&path, &bytes).map_err(|e| io_err(&path, e))?;
    Ok(())
}

/// Read `dir`'s checkpoint and its step log: `Ok(None)` if there is no checkpoint; an
/// error if either is truncated, corrupt, or from another sampler or fingerprint.
pub fn load<S: Sampler>(cp: &Checkpointing, sampler: &S) -> Result<Option<Loaded<S>>, SamplerError> {
    Ok(read(cp, sampler)?.map(|(l, _, _)| l))
}

/// The steps the checkpoint in `cp.dir` holds after checking it ([`load`]), `None` when
/// there is none: for [`SamplerConfig::check_checkpoint`](crate::SamplerConfig::check_checkpoint).
pub fn steps_done<S: Sampler>(cp: &Checkpointing, sampler: &S) -> Result<Option<usize>, SamplerError> {
    Ok(load(cp, sampler)?.map(|l| l.steps_done))
}

/// [`load`], plus the checkpoint's part of the log: its length and running hash.
fn read<S: Sampler>(cp: &Checkpointing, sampler: &S) -> Result<Option<(Loaded<S>, u64, Sha256)>, SamplerError> {
    let path = checkpoint_path(&cp.dir);
    let bytes = match std::fs::read(&path) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(io_err(&path, e)),
    };
    if bytes.len() < 48 || &bytes[..8] != MAGIC {
        if bytes.len() < 8 && MAGIC.starts_with(&bytes) {
            return Err(cp_err(&path, format!("truncated ({} bytes); {UNUSABLE}", bytes.len())));
        }
        return Err(cp_err(&path, format!("not a Pisces checkpoint of this version (or truncated); {UNUSABLE}")));
    }
    let len = u64::from_le_bytes(bytes[8..16].try_into().unwrap()) as usize;
    let payload = &bytes[48..];
    if payload.len() != len {
        return Err(cp_err(
            &path,
            format!("truncated or damaged: {} payload bytes where the header says {len}; {UNUSABLE}", payload.len()),
        ));
    }
    if Sha256::digest(payload).as_slice() != &bytes[16..48] {
        return Err(cp_err(&path, format!("corrupt: checksum mismatch; {UNUSABLE}")));
    }
    let (format, _): (u32, &[u8]) =
        postcard::take_from_bytes(payload).map_err(|e| cp_err(&path, format!("corrupt header: {e}; {UNUSABLE}")))?;
    if format != FORMAT {
        return Err(cp_err(&path, format!("format version {format} (an older Pisces) is not {FORMAT}; {UNUSABLE}")));
    }
    let (header, rest): (Header, &[u8]) =
        postcard::take_from_bytes(payload).map_err(|e| cp_err(&path, format!("corrupt header: {e}; {UNUSABLE}")))?;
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
    let state: S::State =
        postcard::from_bytes(rest).map_err(|e| cp_err(&path, format!("corrupt state: {e}; {UNUSABLE}")))?;
    let steps_done = header.steps_done as usize;
    let (diagnostics, draws, hash) = read_log::<S>(&cp.dir, &header)?;
    if diagnostics.len() != steps_done {
        return Err(cp_err(
            &step_log_path(&cp.dir),
            format!("holds {} step(s) where the checkpoint counts {steps_done}; {UNUSABLE}", diagnostics.len()),
        ));
    }
    let draws = if sampler.accumulates() { draws } else { Vec::new() };
    Ok(Some((Loaded { steps_done, counts: header.counts, state, diagnostics, draws }, header.log_len, hash)))
}

/// The records of the step log's first `header.log_len` bytes, checked against the header.
fn read_log<S: Sampler>(
    dir: &Path,
    header: &Header,
) -> Result<(Vec<S::Diagnostics>, Vec<SampleSet>, Sha256), SamplerError> {
    let path = step_log_path(dir);
    let mut bytes = std::fs::read(&path).map_err(|e| {
        cp_err(&path, format!("cannot read the step log that {CHECKPOINT_FILE} refers to ({e}); {UNUSABLE}"))
    })?;
    let len = header.log_len as usize;
    if bytes.len() < len {
        return Err(cp_err(
            &path,
            format!("truncated: {} bytes where {CHECKPOINT_FILE} counts {len}; {UNUSABLE}", bytes.len()),
        ));
    }
    bytes.truncate(len);
    let mut hash = Sha256::new();
    hash.update(&bytes);
    if hash.clone().finalize().as_slice() != header.log_sha256 {
        return Err(cp_err(&path, format!("corrupt: it does not match the checksum in {CHECKPOINT_FILE}; {UNUSABLE}")));
    }
    if !bytes.starts_with(LOG_MAGIC) {
        return Err(cp_err(&path, format!("not a Pisces step log; {UNUSABLE}")));
    }
    let corrupt = |what: String| cp_err(&path, format!("corrupt record: {what}; {UNUSABLE}"));
    let (mut diagnostics, mut draws) = (Vec::new(), Vec::new());
    let mut at = LOG_MAGIC.len();
    while at < len {
        let n = bytes.get(at..at + 8).ok_or_else(|| corrupt("cut short".into()))?;
        let n = u64::from_le_bytes(n.try_into().unwrap()) as usize;
        let rec = bytes.get(at + 8..at + 8 + n).ok_or_else(|| corrupt("cut short".into()))?;
        let (d, s): (S::Diagnostics, SampleSet) = postcard::from_bytes(rec).map_err(|e| corrupt(e.to_string()))?;
        diagnostics.push(d);
        draws.push(s);
        at += 8 + n;
    }
    Ok((diagnostics, draws, hash))
}

/// A model found unavailable in this step ends the run before the step is kept: its
/// checkpoint stays at the step before, and the journal keeps the evaluations that succeeded.
fn stop_if_unavailable(post: &Posterior) -> Result<(), SamplerError> {
    match post.unavailable() {
        Some(why) => Err(SamplerError::Unavailable(why)),
        None => Ok(()),
    }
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
        loaded = read(cp, sampler)?;
        if loaded.is_none() {
            progress.end(&format!("no checkpoint in {}; starting a fresh run", cp.dir.display()));
        }
    }
    if let Some(cp) = checkpoint {
        std::fs::create_dir_all(&cp.dir).map_err(|e| io_err(&cp.dir, e))?;
    }
    let mut journal = checkpoint.map(|cp| Attached::open(post, cp, progress)).transpose()?;
    let (mut state, mut diagnostics, mut draws, mut step, mut log) = match loaded {
        Some((l, log_len, hash)) => {
            post.set_counts(l.counts);
            progress.end(&format!("resumed from the checkpoint after {} step(s)", l.steps_done));
            let log = match checkpoint {
                Some(cp) => Some(StepLog::reopen(&cp.dir, log_len, hash)?),
                None => None,
            };
            (l.state, l.diagnostics, l.draws, l.steps_done, log)
        }
        None => {
            post.set_counts(EvalCounts::default());
            let state = sampler.init(post, progress);
            stop_if_unavailable(post)?;
            let state = state?;
            let mut log = None;
            if let Some(cp) = checkpoint {
                let l = StepLog::create(&cp.dir)?;
                save(cp, sampler, 0, post.counts(), &state, &l)?;
                log = Some(l);
            }
            if let Some(j) = journal.as_mut() {
                j.saved(progress)?;
            }
            (state, Vec::new(), Vec::new(), 0, log)
        }
    };
    while !sampler.is_finished(&state) {
        let stepped = sampler.step(post, state, progress);
        stop_if_unavailable(post)?;
        let (next, diag) = stepped?;
        state = next;
        let record = StepRecord::new(&diag);
        let samples = sampler.step_samples(&state);
        if let Some(log) = log.as_mut() {
            let empty = SampleSet::default();
            log.append(&diag, if sampler.accumulates() { &samples } else { &empty })?;
        }
        diagnostics.push(diag);
        observer(step, &samples, &record)?;
        if sampler.accumulates() {
            draws.push(samples);
        }
        step += 1;
        if let (Some(cp), Some(log)) = (checkpoint, log.as_ref()) {
            save(cp, sampler, step, post.counts(), &state, log)?;
        }
        if let Some(j) = journal.as_mut() {
            j.saved(progress)?;
        }
    }
    if let Some(j) = journal {
        j.remove()?;
    }
    sampler.finish(post, &state, &diagnostics, &draws)
}

/// An observer that does nothing.
pub fn no_observer() -> impl FnMut(usize, &SampleSet, &StepRecord) -> Result<(), SamplerError> {
    |_, _, _| Ok(())
}
