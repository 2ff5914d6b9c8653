//! The one loop every sampler runs in: init, step until finished, an observer after each
//! step, a checkpoint after init and after each step, resume from the last checkpoint.
//!
//! # Checkpoint file
//!
//! `DIR/checkpoint.bin`, replaced atomically ([`pisces_core::file::write_atomic`]:
//! `DIR/.checkpoint.bin.tmp`, fsynced, renamed, directory fsynced): a framed file of kind
//! `CKPT` with one record ([`pisces_core::framed`] lays out the bytes of all three checkpoint
//! files, and the version-1 layout committed run directories hold, which is read too). The
//! record is postcard (a compact binary serde format that keeps every f64 bit for bit, −∞
//! and NaN included): a header (payload format 2, sampler name, fingerprint, steps done,
//! evaluation counts, and the length and SHA-256 of the step log's part that belongs to the
//! checkpoint) followed by the sampler's state. Its size does not grow with the number of
//! steps.
//!
//! # Step log
//!
//! `DIR/checkpoint.steps`, append-only: a framed file of kind `STEP`, one record per step
//! (postcard of the step's diagnostics and, for a sampler that
//! [accumulates](Sampler::accumulates) its result over the steps, the samples the step
//! added). Each record is written and fsynced before the checkpoint that counts it; on
//! resume the log is checked against the checkpoint and cut back to its part (records of a
//! step the checkpoint does not count are dropped, a torn one included).
//!
//! The checkpoint names its part of the log by the length and SHA-256 of those records'
//! canonical encoding, `PSSTEP01` then each record as its payload length (u64 LE) and
//! payload: the bytes of a version-1 log. The numbers thus mean the same whatever the log's
//! version, so a version-1 run continues: its log is rewritten in the current format before
//! its first new record (a finished run resumed to re-summarise it rewrites neither file),
//! and its checkpoint with the next step.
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
use pisces_core::framed::{self, CHECKPOINT, FramedError, STEP_LOG};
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
/// The start of the step log's canonical encoding (the checkpoint's `log_len`, `log_sha256`).
const CANONICAL_LOG_START: &[u8; 8] = b"PSSTEP01";
/// Payload format 2: diagnostics and accumulated samples moved from the checkpoint to the
/// step log (the framing's version is in the file's magic).
const FORMAT: u32 = 2;

#[derive(Debug, Clone, Serialize, Deserialize)]
struct Header {
    format: u32,
    sampler: String,
    fingerprint: String,
    steps_done: u64,
    counts: EvalCounts,
    /// The canonical length of the step log's part that belongs to this checkpoint, and
    /// its SHA-256 (module docs).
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

/// The step log being written: its file, length, and the canonical length and running
/// SHA-256 of its records (module docs).
struct StepLog {
    path: PathBuf,
    /// `None` until a version-1 log is rewritten in the current format (`pending`).
    file: Option<std::fs::File>,
    canonical_len: u64,
    hash: Sha256,
    /// The checkpointed part of a version-1 log in the current format, written over it
    /// before the first new record.
    pending: Option<Vec<u8>>,
}

/// Where the checkpointed part of a step log ends ([`read_log`]), to continue it.
struct LogEnd {
    /// Bytes of the file that belong to the checkpoint.
    file_len: u64,
    canonical_len: u64,
    hash: Sha256,
    /// For a version-1 log: its checkpointed part in the current format.
    pending: Option<Vec<u8>>,
}

/// A canonical hash and length started: [`CANONICAL_LOG_START`].
fn canonical_start() -> (Sha256, u64) {
    let mut hash = Sha256::new();
    hash.update(CANONICAL_LOG_START);
    (hash, CANONICAL_LOG_START.len() as u64)
}

/// Add one record's payload to a canonical hash and length.
fn canonical_add(hash: &mut Sha256, len: &mut u64, payload: &[u8]) {
    hash.update((payload.len() as u64).to_le_bytes());
    hash.update(payload);
    *len += 8 + payload.len() as u64;
}

impl StepLog {
    /// A new, empty log in `dir` (replacing any earlier one).
    fn create(dir: &Path) -> Result<StepLog, SamplerError> {
        let path = step_log_path(dir);
        let mut file = open_log(&path, std::fs::OpenOptions::new().write(true).create(true).truncate(true))?;
        file.write_all(&STEP_LOG.magic(framed::VERSION)).map_err(|e| io_err(&path, e))?;
        let (hash, canonical_len) = canonical_start();
        let mut log = StepLog { path, file: Some(file), canonical_len, hash, pending: None };
        log.sync()?;
        Ok(log)
    }

    /// The log of a loaded checkpoint: cut back to the checkpoint's part, appended to after it.
    fn reopen(dir: &Path, end: LogEnd) -> Result<StepLog, SamplerError> {
        let path = step_log_path(dir);
        let file = match end.pending {
            Some(_) => None,
            None => {
                let file = open_log(&path, std::fs::OpenOptions::new().append(true))?;
                file.set_len(end.file_len).map_err(|e| io_err(&path, e))?;
                Some(file)
            }
        };
        Ok(StepLog { path, file, canonical_len: end.canonical_len, hash: end.hash, pending: end.pending })
    }

    /// Append one step's record.
    fn append<D: Serialize>(&mut self, diagnostics: &D, draws: &SampleSet) -> Result<(), SamplerError> {
        let body = postcard::to_stdvec(&(diagnostics, draws))
            .map_err(|e| cp_err(&self.path, format!("cannot encode a step: {e}")))?;
        let rec = STEP_LOG.record(&body).map_err(|e| cp_err(&self.path, format!("cannot record a step: {e}")))?;
        if let Some(bytes) = self.pending.take() {
            // A version-1 log continued: the checkpoint's part in this format first.
            pisces_core::file::write_atomic(&self.path, &bytes).map_err(|e| io_err(&self.path, e))?;
            self.file = Some(open_log(&self.path, std::fs::OpenOptions::new().append(true))?);
        }
        let file = self.file.as_mut().ok_or_else(|| cp_err(&self.path, "the step log is not open"))?;
        file.write_all(&rec).map_err(|e| io_err(&self.path, e))?;
        canonical_add(&mut self.hash, &mut self.canonical_len, &body);
        self.sync()
    }

    fn sync(&mut self) -> Result<(), SamplerError> {
        match &self.file {
            Some(f) => f.sync_data().map_err(|e| io_err(&self.path, e)),
            None => Ok(()),
        }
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
        log_len: log.canonical_len,
        log_sha256: log.digest(),
    };
    let mut payload = postcard::to_stdvec(&header).map_err(|e| cp_err(&path, format!("cannot encode: {e}")))?;
    let body = postcard::to_stdvec(state).map_err(|e| cp_err(&path, format!("cannot encode: {e}")))?;
    payload.extend_from_slice(&body);
    let bytes = CHECKPOINT.single(&payload).map_err(|e| cp_err(&path, format!("cannot encode: {e}")))?;
    pisces_core::file::write_atomic(&path, &bytes).map_err(|e| io_err(&path, e))?;
    Ok(())
}

/// Read `dir`'s checkpoint and its step log: `Ok(None)` if there is no checkpoint; an
/// error if either is truncated, corrupt, or from another sampler or fingerprint.
pub fn load<S: Sampler>(cp: &Checkpointing, sampler: &S) -> Result<Option<Loaded<S>>, SamplerError> {
    Ok(read(cp, sampler)?.map(|(l, _)| l))
}

/// The steps the checkpoint in `cp.dir` holds after checking it ([`load`]), `None` when
/// there is none: for [`SamplerConfig::check_checkpoint`](crate::SamplerConfig::check_checkpoint).
pub fn steps_done<S: Sampler>(cp: &Checkpointing, sampler: &S) -> Result<Option<usize>, SamplerError> {
    Ok(load(cp, sampler)?.map(|l| l.steps_done))
}

/// A damaged checkpoint file's message.
fn damaged(e: FramedError) -> String {
    match e {
        FramedError::ShortMagic { len } => format!("truncated ({len} bytes); {UNUSABLE}"),
        FramedError::NotKind { .. } => format!("not a Pisces checkpoint; {UNUSABLE}"),
        FramedError::Torn { .. } => format!("truncated or damaged: {e}; {UNUSABLE}"),
        FramedError::Checksum { .. } => format!("corrupt: checksum mismatch; {UNUSABLE}"),
        e => format!("corrupt: {e}; {UNUSABLE}"),
    }
}

/// [`load`], plus where the checkpoint's part of the log ends.
fn read<S: Sampler>(cp: &Checkpointing, sampler: &S) -> Result<Option<(Loaded<S>, LogEnd)>, SamplerError> {
    let path = checkpoint_path(&cp.dir);
    let bytes = match std::fs::read(&path) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(io_err(&path, e)),
    };
    let payload = match CHECKPOINT.version_of(&bytes) {
        Ok(1) => framed::v1::read_checkpoint(&bytes).map(<[u8]>::to_vec),
        Ok(framed::VERSION) => CHECKPOINT.read_single(&bytes),
        Ok(found) => Err(FramedError::Version { found, supported: "01, 02" }),
        Err(e) => Err(e),
    }
    .map_err(|e| cp_err(&path, damaged(e)))?;
    let payload = payload.as_slice();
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
    let (diagnostics, draws, end) = read_log::<S>(&cp.dir, &header)?;
    if diagnostics.len() != steps_done {
        return Err(cp_err(
            &step_log_path(&cp.dir),
            format!("holds {} step(s) where the checkpoint counts {steps_done}; {UNUSABLE}", diagnostics.len()),
        ));
    }
    let draws = if sampler.accumulates() { draws } else { Vec::new() };
    Ok(Some((Loaded { steps_done, counts: header.counts, state, diagnostics, draws }, end)))
}

/// The records of the step log's part that `header` counts (canonical length and hash
/// checked), from a log of either version, and where that part ends.
fn read_log<S: Sampler>(
    dir: &Path,
    header: &Header,
) -> Result<(Vec<S::Diagnostics>, Vec<SampleSet>, LogEnd), SamplerError> {
    let path = step_log_path(dir);
    let bytes = std::fs::read(&path).map_err(|e| {
        cp_err(&path, format!("cannot read the step log that {CHECKPOINT_FILE} refers to ({e}); {UNUSABLE}"))
    })?;
    let want = header.log_len;
    let mismatch =
        || cp_err(&path, format!("corrupt: it does not match the checksum in {CHECKPOINT_FILE}; {UNUSABLE}"));
    let short =
        |have: String| cp_err(&path, format!("truncated: {have} where {CHECKPOINT_FILE} counts more; {UNUSABLE}"));
    let (mut hash, mut canonical_len) = canonical_start();
    let mut payloads: Vec<Vec<u8>> = Vec::new();
    let (file_len, pending) = match STEP_LOG.version_of(&bytes) {
        Ok(1) => {
            // The canonical encoding is the file itself.
            let len = usize::try_from(want).unwrap_or(usize::MAX);
            if bytes.len() < len {
                return Err(short(format!("{} bytes", bytes.len())));
            }
            if Sha256::digest(&bytes[..len]).as_slice() != header.log_sha256 {
                return Err(mismatch());
            }
            for rec in framed::v1::step_records(&bytes[..len]) {
                let (p, _) = rec.map_err(|e| cp_err(&path, format!("corrupt record: {e}; {UNUSABLE}")))?;
                canonical_add(&mut hash, &mut canonical_len, p);
                payloads.push(p.to_vec());
            }
            let mut current = STEP_LOG.magic(framed::VERSION).to_vec();
            for p in &payloads {
                STEP_LOG.push_record(&mut current, p).map_err(|e| cp_err(&path, format!("{e}; {UNUSABLE}")))?;
            }
            (len as u64, Some(current))
        }
        Ok(framed::VERSION) => {
            let mut r = framed::Reader::from_slice(&bytes, STEP_LOG).map_err(|e| cp_err(&path, e.to_string()))?;
            while canonical_len < want {
                match r.next_record() {
                    Ok(Some(p)) => {
                        canonical_add(&mut hash, &mut canonical_len, &p);
                        payloads.push(p);
                    }
                    Ok(None) => return Err(short(format!("{} step(s)", payloads.len()))),
                    Err(e @ FramedError::Torn { .. }) => return Err(cp_err(&path, format!("{e}; {UNUSABLE}"))),
                    Err(e) => return Err(cp_err(&path, format!("corrupt: {e}; {UNUSABLE}"))),
                }
            }
            if canonical_len != want || hash.clone().finalize().as_slice() != header.log_sha256 {
                return Err(mismatch());
            }
            (r.position(), None)
        }
        Ok(found) => {
            let e = FramedError::Version { found, supported: "01, 02" };
            return Err(cp_err(&path, format!("{e}; {UNUSABLE}")));
        }
        Err(_) => return Err(cp_err(&path, format!("not a Pisces step log; {UNUSABLE}"))),
    };
    let corrupt = |what: String| cp_err(&path, format!("corrupt record: {what}; {UNUSABLE}"));
    let (mut diagnostics, mut draws) = (Vec::new(), Vec::new());
    for p in &payloads {
        let (d, s): (S::Diagnostics, SampleSet) = postcard::from_bytes(p).map_err(|e| corrupt(e.to_string()))?;
        diagnostics.push(d);
        draws.push(s);
    }
    Ok((diagnostics, draws, LogEnd { file_len, canonical_len, hash, pending }))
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
        Some((l, end)) => {
            post.set_counts(l.counts);
            progress.end(&format!("resumed from the checkpoint after {} step(s)", l.steps_done));
            let log = match checkpoint {
                Some(cp) => Some(StepLog::reopen(&cp.dir, end)?),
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
