//! The run journal: the finished evaluations of the step in progress, on disk, so that a
//! run killed in the middle of a long step (an exact correction of 500 swimmer runs, say)
//! repeats none of them when it resumes.
//!
//! The sampler driver keeps one beside each checkpoint and empties it after every
//! checkpoint; while it is attached, the [`Posterior`](crate::Posterior) answers a journaled
//! point from it instead of running the model. An evaluation is a pure function of its
//! point, so the answer is the one the model would give: a run's output does not depend on
//! what was journaled, only its cost does.
//!
//! # Format
//!
//! The 8-byte magic `PSRUNS01`, the fingerprint of the run (u32 LE length, UTF-8 bytes),
//! then one record per evaluation: the payload's length (u32 LE), the payload (the
//! quantity as one byte, the point's length as u32 LE and its f64s, the values' length and
//! their f64s, all little endian), and the first 8 bytes of the payload's SHA-256. Records
//! are appended as evaluations finish; a torn or corrupt record (a process killed while
//! writing) ends the journal, which is cut back to the records before it.

use crate::Error;
use crate::batch::Quantity;
use sha2::{Digest, Sha256};
use std::collections::HashMap;
use std::fs::{File, OpenOptions};
use std::io::{Seek as _, SeekFrom, Write as _};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

const MAGIC: &[u8; 8] = b"PSRUNS01";
/// A record's payload is never longer than this (a guard against reading garbage lengths).
const MAX_PAYLOAD: usize = 1 << 30;

type Key = (u8, Vec<u64>);

/// Finished evaluations of the step in progress, in memory and appended to a file.
#[derive(Debug)]
pub struct Journal {
    path: PathBuf,
    inner: Mutex<Inner>,
}

#[derive(Debug)]
struct Inner {
    file: File,
    header_len: u64,
    entries: HashMap<Key, Vec<f64>>,
    /// The first failed write; the journal records nothing after it.
    error: Option<String>,
}

fn tag(what: Quantity) -> u8 {
    match what {
        Quantity::LnLikelihood => 0,
        Quantity::ModelOutputs => 1,
    }
}

fn key(what: Quantity, x: &[f64]) -> Key {
    (tag(what), x.iter().map(|v| v.to_bits()).collect())
}

fn io(path: &Path, e: std::io::Error) -> Error {
    Error::Io { path: path.to_path_buf(), source: e }
}

fn checksum(payload: &[u8]) -> [u8; 8] {
    let h = Sha256::digest(payload);
    let mut c = [0u8; 8];
    c.copy_from_slice(&h[..8]);
    c
}

fn encode(what: Quantity, x: &[f64], values: &[f64]) -> Vec<u8> {
    let mut p = Vec::with_capacity(9 + 8 * (x.len() + values.len()));
    p.push(tag(what));
    for part in [x, values] {
        p.extend_from_slice(&(part.len() as u32).to_le_bytes());
        for v in part {
            p.extend_from_slice(&v.to_le_bytes());
        }
    }
    let mut rec = Vec::with_capacity(p.len() + 12);
    rec.extend_from_slice(&(p.len() as u32).to_le_bytes());
    rec.extend_from_slice(&p);
    rec.extend_from_slice(&checksum(&p));
    rec
}

/// The key and values of a payload, or `None` if it is malformed.
fn decode(p: &[u8]) -> Option<(Key, Vec<f64>)> {
    let (&t, mut rest) = p.split_first()?;
    if t > 1 {
        return None;
    }
    let take = |rest: &mut &[u8]| -> Option<Vec<u64>> {
        let (n, r) = rest.split_first_chunk::<4>()?;
        let n = u32::from_le_bytes(*n) as usize;
        if r.len() < 8 * n {
            return None;
        }
        let (body, r) = r.split_at(8 * n);
        *rest = r;
        Some(body.chunks_exact(8).map(|c| u64::from_le_bytes(c.try_into().expect("8 bytes"))).collect())
    };
    let x = take(&mut rest)?;
    let v = take(&mut rest)?;
    rest.is_empty().then(|| ((t, x), v.into_iter().map(f64::from_bits).collect()))
}

/// The intact records of `bytes` from `at` on, and where they end (at the first torn or
/// corrupt record, or the end).
fn records(bytes: &[u8], mut at: usize) -> (Vec<(Key, Vec<f64>)>, usize) {
    let mut out = Vec::new();
    while let Some(n) = bytes.get(at..at + 4) {
        let n = u32::from_le_bytes(n.try_into().expect("4 bytes")) as usize;
        if n > MAX_PAYLOAD {
            break;
        }
        let (Some(p), Some(c)) = (bytes.get(at + 4..at + 4 + n), bytes.get(at + 4 + n..at + 12 + n)) else { break };
        let Some(r) = decode(p).filter(|_| c == checksum(p)) else { break };
        out.push(r);
        at += 12 + n;
    }
    (out, at)
}

fn header(fingerprint: &str) -> Vec<u8> {
    let mut h = MAGIC.to_vec();
    h.extend_from_slice(&(fingerprint.len() as u32).to_le_bytes());
    h.extend_from_slice(fingerprint.as_bytes());
    h
}

impl Journal {
    /// Open the journal at `path` for a run with this fingerprint. With `keep`, the records
    /// of a journal of the same fingerprint are read back (up to the first torn or corrupt
    /// one); otherwise, or for another run's journal, it starts empty.
    pub fn open(path: &Path, fingerprint: &str, keep: bool) -> Result<Journal, Error> {
        let head = header(fingerprint);
        let mut entries = HashMap::new();
        let mut good = 0u64;
        if keep
            && let Ok(bytes) = std::fs::read(path)
            && bytes.starts_with(&head)
        {
            let (records, end) = records(&bytes, head.len());
            entries.extend(records);
            good = end as u64;
        }
        // Never through a link planted at the journal's name (it would write outside the run).
        let mut file =
            crate::file::open_no_follow(OpenOptions::new().read(true).write(true).create(true).truncate(false), path)
                .map_err(|e| io(path, e))?;
        if good == 0 {
            file.set_len(0).map_err(|e| io(path, e))?;
            file.write_all(&head).map_err(|e| io(path, e))?;
            good = head.len() as u64;
        } else {
            file.set_len(good).map_err(|e| io(path, e))?;
        }
        file.seek(SeekFrom::Start(good)).map_err(|e| io(path, e))?;
        let inner = Inner { file, header_len: head.len() as u64, entries, error: None };
        Ok(Journal { path: path.to_path_buf(), inner: Mutex::new(inner) })
    }

    /// Whether the file at `path` is a journal of the run with this fingerprint (records or
    /// none), which [`open`](Journal::open) with `keep` would continue.
    pub fn is_of(path: &Path, fingerprint: &str) -> bool {
        let head = header(fingerprint);
        let mut start = vec![0u8; head.len()];
        File::open(path).and_then(|mut f| std::io::Read::read_exact(&mut f, &mut start)).is_ok() && start == head
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Number of evaluations it holds.
    pub fn len(&self) -> usize {
        self.lock().entries.len()
    }

    /// Whether it holds no evaluation.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The journaled values of `what` at `x`, if any.
    pub fn get(&self, what: Quantity, x: &[f64]) -> Option<Vec<f64>> {
        self.lock().entries.get(&key(what, x)).cloned()
    }

    /// Journal a finished evaluation. A failed write is kept (see [`error`](Self::error))
    /// and ends the journaling, never the run: the journal only saves work.
    pub fn record(&self, what: Quantity, x: &[f64], values: &[f64]) {
        let mut g = self.lock();
        if g.error.is_some() {
            return;
        }
        let rec = encode(what, x, values);
        match g.file.write_all(&rec) {
            Ok(()) => {
                g.entries.insert(key(what, x), values.to_vec());
            }
            Err(e) => g.error = Some(format!("{}: {e}", self.path.display())),
        }
    }

    /// Drop every record (after a checkpoint, which holds everything they were for).
    pub fn clear(&self) -> Result<(), Error> {
        let mut g = self.lock();
        g.entries.clear();
        let at = g.header_len;
        g.file.set_len(at).map_err(|e| io(&self.path, e))?;
        g.file.seek(SeekFrom::Start(at)).map_err(|e| io(&self.path, e))?;
        Ok(())
    }

    /// The first failed write, if journaling stopped because of one.
    pub fn error(&self) -> Option<String> {
        self.lock().error.clone()
    }

    /// Delete the file (the run is finished; nothing is to be recorded after this).
    pub fn remove(&self) -> Result<(), Error> {
        match std::fs::remove_file(&self.path) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(io(&self.path, e)),
            _ => Ok(()),
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Inner> {
        self.inner.lock().unwrap_or_else(|p| p.into_inner())
    }
}

/// Number of records in a journal file (`None` if it is not a journal or a record is torn
/// or corrupt): for tests and diagnostics.
pub fn count_records(path: &Path) -> Option<usize> {
    let bytes = std::fs::read(path).ok()?;
    if !bytes.starts_with(MAGIC) {
        return None;
    }
    let n = u32::from_le_bytes(bytes.get(8..12)?.try_into().ok()?) as usize;
    let (records, end) = records(&bytes, 12 + n);
    (end == bytes.len()).then_some(records.len())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir() -> tempfile::TempDir {
        tempfile::tempdir().unwrap()
    }

    #[test]
    fn a_journal_is_recognised_by_its_runs_fingerprint() {
        let d = dir();
        let p = d.path().join("j");
        assert!(!Journal::is_of(&p, "fp"), "no file");
        drop(Journal::open(&p, "fp", true).unwrap());
        assert!(Journal::is_of(&p, "fp"), "a journal without records");
        assert!(!Journal::is_of(&p, "fq"));
        assert!(!Journal::is_of(&p, "fp2"));
        std::fs::write(&p, b"PSRUNS0").unwrap();
        assert!(!Journal::is_of(&p, "fp"), "a torn header");
    }

    #[test]
    fn records_survive_reopening_bit_for_bit() {
        let d = dir();
        let p = d.path().join("j");
        let j = Journal::open(&p, "fp", true).unwrap();
        j.record(Quantity::ModelOutputs, &[1.0, -0.0], &[f64::NEG_INFINITY, 1e-300]);
        j.record(Quantity::LnLikelihood, &[1.0, -0.0], &[-3.5]);
        drop(j);
        let j = Journal::open(&p, "fp", true).unwrap();
        assert_eq!(j.len(), 2);
        let v = j.get(Quantity::ModelOutputs, &[1.0, -0.0]).unwrap();
        assert_eq!(v[0], f64::NEG_INFINITY);
        assert_eq!(v[1].to_bits(), 1e-300f64.to_bits());
        assert_eq!(j.get(Quantity::LnLikelihood, &[1.0, -0.0]), Some(vec![-3.5]));
        // −0.0 and 0.0 are different points; so are the two quantities.
        assert_eq!(j.get(Quantity::LnLikelihood, &[1.0, 0.0]), None);
        assert_eq!(j.get(Quantity::LnLikelihood, &[2.0, -0.0]), None);
        assert_eq!(count_records(&p), Some(2));
    }

    #[test]
    fn another_runs_journal_or_a_fresh_start_is_emptied() {
        let d = dir();
        let p = d.path().join("j");
        let j = Journal::open(&p, "one", true).unwrap();
        j.record(Quantity::ModelOutputs, &[1.0], &[2.0]);
        drop(j);
        assert!(Journal::open(&p, "two", true).unwrap().is_empty());
        assert_eq!(count_records(&p), Some(0));
        let j = Journal::open(&p, "two", true).unwrap();
        j.record(Quantity::ModelOutputs, &[1.0], &[2.0]);
        drop(j);
        assert!(Journal::open(&p, "two", false).unwrap().is_empty());
        assert_eq!(count_records(&p), Some(0));
    }

    #[test]
    fn a_torn_record_ends_the_journal_and_is_cut_off() {
        let d = dir();
        let p = d.path().join("j");
        let j = Journal::open(&p, "fp", true).unwrap();
        for i in 0..3 {
            j.record(Quantity::ModelOutputs, &[i as f64], &[10.0 * i as f64]);
        }
        drop(j);
        let full = std::fs::read(&p).unwrap();
        // Killed while writing the third record: its last 5 bytes are missing.
        std::fs::write(&p, &full[..full.len() - 5]).unwrap();
        let j = Journal::open(&p, "fp", true).unwrap();
        assert_eq!(j.len(), 2);
        assert_eq!(j.get(Quantity::ModelOutputs, &[1.0]), Some(vec![10.0]));
        // Appending after the cut gives a readable file again.
        j.record(Quantity::ModelOutputs, &[7.0], &[70.0]);
        drop(j);
        assert_eq!(count_records(&p), Some(3));
        // A flipped bit in the second record: only the first is kept.
        let mut bytes = std::fs::read(&p).unwrap();
        let first_end = 12 + 2 + 12 + (1 + 4 + 8 + 4 + 8);
        bytes[first_end + 10] ^= 1;
        std::fs::write(&p, &bytes).unwrap();
        let j = Journal::open(&p, "fp", true).unwrap();
        assert_eq!(j.len(), 1);
        assert_eq!(j.get(Quantity::ModelOutputs, &[0.0]), Some(vec![0.0]));
    }

    #[test]
    fn clear_keeps_the_header_and_remove_deletes_the_file() {
        let d = dir();
        let p = d.path().join("j");
        let j = Journal::open(&p, "fp", true).unwrap();
        j.record(Quantity::ModelOutputs, &[1.0], &[2.0]);
        j.clear().unwrap();
        assert!(j.is_empty());
        assert_eq!(count_records(&p), Some(0));
        j.record(Quantity::ModelOutputs, &[3.0], &[4.0]);
        assert_eq!(count_records(&p), Some(1));
        j.remove().unwrap();
        assert!(!p.exists());
    }
}
