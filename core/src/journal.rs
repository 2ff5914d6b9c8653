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
//! A framed file of kind `RUNS` ([`crate::framed`], where the bytes are laid out): its first
//! record is the run's fingerprint (UTF-8), then one record per evaluation, whose payload is
//! the quantity as one byte, the point's length as u32 LE and its f64s, the values' length
//! and their f64s (all little endian). Records are appended as evaluations finish; a torn
//! or corrupt record (a process killed while writing) ends the journal, which is cut back
//! to the records before it. A journal in another format (version 1, `PSRUNS01`, from an
//! older Pisces) or of another fingerprint is another run's: [`Journal::open`] starts it
//! empty, and the step's evaluations are run again (only their cost changes).

use crate::Error;
use crate::batch::Quantity;
use crate::framed::{self, JOURNAL};
use std::collections::HashMap;
use std::fs::{File, OpenOptions};
use std::io::{Seek as _, SeekFrom, Write as _};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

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

/// The framed record of an evaluation; `None` if it is over the journal's record limit.
fn encode(what: Quantity, x: &[f64], values: &[f64]) -> Option<Vec<u8>> {
    let mut p = Vec::with_capacity(9 + 8 * (x.len() + values.len()));
    p.push(tag(what));
    for part in [x, values] {
        p.extend_from_slice(&(u32::try_from(part.len()).ok()?).to_le_bytes());
        for v in part {
            p.extend_from_slice(&v.to_le_bytes());
        }
    }
    JOURNAL.record(&p).ok()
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

/// The evaluations of a journal file of this fingerprint (`None` if it is not one), and
/// where its intact records end (at the first torn, corrupt or malformed record, or the end).
fn records(bytes: &[u8], fingerprint: &str) -> Option<(Vec<(Key, Vec<f64>)>, u64)> {
    let mut r = framed::Reader::from_slice(bytes, JOURNAL).ok()?;
    if r.next_record().ok()??.as_slice() != fingerprint.as_bytes() {
        return None;
    }
    let mut out = Vec::new();
    while let Ok(Some(p)) = r.next_record() {
        let Some(rec) = decode(&p) else {
            // Framed intact but not an evaluation: the journal ends before it.
            return Some((out, r.position() - (framed::RECORD_HEADER_LEN + p.len()) as u64));
        };
        out.push(rec);
    }
    Some((out, r.position()))
}

/// The journal's header: the magic and the fingerprint's record.
fn header(fingerprint: &str) -> Vec<u8> {
    let mut h = JOURNAL.magic(framed::VERSION).to_vec();
    // A fingerprint is a short hash; one over the record limit is never a run's.
    let _ = JOURNAL.push_record(&mut h, fingerprint.as_bytes());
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
            && let Some((records, end)) = records(&bytes, fingerprint)
        {
            entries.extend(records);
            good = end;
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
        let Some(rec) = encode(what, x, values) else {
            g.error = Some(format!("{}: an evaluation too large to journal", self.path.display()));
            return;
        };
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
    let mut r = framed::Reader::from_slice(&bytes, JOURNAL).ok()?;
    let fingerprint = String::from_utf8(r.next_record().ok()??).ok()?;
    let (records, end) = records(&bytes, &fingerprint)?;
    (end == bytes.len() as u64).then_some(records.len())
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
        let first_end = 8 + 16 + 2 + 16 + (1 + 4 + 8 + 4 + 8);
        bytes[first_end + 10] ^= 1;
        std::fs::write(&p, &bytes).unwrap();
        let j = Journal::open(&p, "fp", true).unwrap();
        assert_eq!(j.len(), 1);
        assert_eq!(j.get(Quantity::ModelOutputs, &[0.0]), Some(vec![0.0]));
    }

    /// A damaged length (huge, or past the end) ends the journal at that record without
    /// allocating for it; so does a record that is framed intact but no evaluation.
    #[test]
    fn a_damaged_length_ends_the_journal_there() {
        let d = dir();
        let p = d.path().join("j");
        let j = Journal::open(&p, "fp", true).unwrap();
        for i in 0..3 {
            j.record(Quantity::LnLikelihood, &[i as f64], &[-(i as f64)]);
        }
        drop(j);
        let good = std::fs::read(&p).unwrap();
        let rec = 16 + (1 + 4 + 8 + 4 + 8);
        let third = 8 + 16 + 2 + 2 * rec;
        for len in [u64::MAX, 1 << 40, 1 << 20] {
            let mut bytes = good.clone();
            bytes[third..third + 8].copy_from_slice(&len.to_le_bytes());
            std::fs::write(&p, &bytes).unwrap();
            assert_eq!(count_records(&p), None, "not a whole journal");
            let j = Journal::open(&p, "fp", true).unwrap();
            assert_eq!(j.len(), 2, "length {len}");
            drop(j);
            assert_eq!(std::fs::metadata(&p).unwrap().len(), third as u64, "cut back to the intact records");
        }
        let mut bytes = good[..third].to_vec();
        JOURNAL.push_record(&mut bytes, &[7, 1, 2]).unwrap();
        std::fs::write(&p, &bytes).unwrap();
        assert_eq!(Journal::open(&p, "fp", true).unwrap().len(), 2);
    }

    /// A journal of the earlier format (version 1) or another version is another run's.
    #[test]
    fn a_journal_of_another_format_is_not_this_runs() {
        let d = dir();
        let p = d.path().join("j");
        let mut v1 = b"PSRUNS01".to_vec();
        v1.extend_from_slice(&2u32.to_le_bytes());
        v1.extend_from_slice(b"fp");
        std::fs::write(&p, &v1).unwrap();
        assert!(!Journal::is_of(&p, "fp"));
        assert!(Journal::open(&p, "fp", true).unwrap().is_empty());
        assert!(Journal::is_of(&p, "fp"), "rewritten in this format");
        let mut v3 = std::fs::read(&p).unwrap();
        v3[6..8].copy_from_slice(b"03");
        std::fs::write(&p, &v3).unwrap();
        assert!(!Journal::is_of(&p, "fp"));
        assert_eq!(count_records(&p), None);
        assert!(Journal::open(&p, "fp", true).unwrap().is_empty());
        assert_eq!(count_records(&p), Some(0));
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
