//! The one framed-record format of a run's binary files: the sampler driver's checkpoint
//! (`checkpoint.bin`) and step log (`checkpoint.steps`), and the run journal
//! (`checkpoint.runs`, [`crate::journal`]). This module holds their layout byte for byte;
//! the driver and the journal say only what their records hold.
//!
//! # Version 2 (written)
//!
//! All integers little endian.
//!
//! ```text
//! offset  bytes  field
//! 0       2      "PS"
//! 2       4      file kind: "CKPT" checkpoint.bin, "STEP" checkpoint.steps, "RUNS" checkpoint.runs
//! 6       2      format version, two ASCII digits: "02"
//! 8       ...    records, one after another, each:
//!           8      payload length n (u64); at most the kind's limit (below)
//!           8      checksum: the first 8 bytes of SHA-256(length bytes ‖ payload)
//!           n      payload
//! ```
//!
//! | kind | records | limit per record | a torn or corrupt record |
//! |---|---|---|---|
//! | `CKPT` | exactly one (nothing after it); replaced atomically | 64 GiB | refuses the file |
//! | `STEP` | one per step, appended | 4 GiB | refuses the file before the checkpoint's part ends; after it, dropped |
//! | `RUNS` | the run's fingerprint (UTF-8), then one per evaluation, appended | 1 GiB | ends the journal: it is cut back to the records before it |
//!
//! A record's length is checked against the limit, and against the bytes the file has left
//! where that is known, before anything is allocated for it: a damaged or hostile length is
//! a [`FramedError`], never a huge allocation or a panic. A writer refuses a payload over
//! the limit, so everything written reads back.
//!
//! # Version 1 (read only)
//!
//! Before this format each file framed its records its own way, and the first eight bytes
//! (`PSCKPT01`, `PSSTEP01`, `PSRUNS01`) were the same magic with version `01`. Committed run
//! directories hold version-1 checkpoints and step logs, which resume (a finished run is
//! re-summarised from them without being rewritten), so [`v1`] reads those two:
//!
//! ```text
//! checkpoint.bin    "PSCKPT01", payload length (u64), SHA-256 of the payload (32 bytes), payload
//! checkpoint.steps  "PSSTEP01", then per record: payload length (u64), payload
//!                   (no checksum of its own: the checkpoint holds the SHA-256 of its part)
//! ```
//!
//! A version-1 run journal (`PSRUNS01`: a u32 length and the fingerprint, then per record a
//! u32 length, the payload and 8 checksum bytes) is not read: it only caches evaluations
//! of one step, so the journal treats it as another run's and starts empty (the step's
//! evaluations are run again; the results are the same bits).

use sha2::{Digest, Sha256};
use std::io::Read;

/// The format version this module writes.
pub const VERSION: u8 = 2;
/// Bytes before the first record: "PS", the kind, the version.
pub const MAGIC_LEN: usize = 8;
/// Bytes of a record before its payload: length and checksum.
pub const RECORD_HEADER_LEN: usize = 16;

/// One kind of framed file: its tag in the magic and its records' length limit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Kind {
    /// What the file is, in messages ("checkpoint").
    pub name: &'static str,
    /// Bytes 2..6 of the magic.
    pub tag: [u8; 4],
    /// Longest payload of one record, in bytes.
    pub max_record: u64,
}

/// `checkpoint.bin`: one record, the checkpoint.
pub const CHECKPOINT: Kind = Kind { name: "checkpoint", tag: *b"CKPT", max_record: 1 << 36 };
/// `checkpoint.steps`: one record per step.
pub const STEP_LOG: Kind = Kind { name: "step log", tag: *b"STEP", max_record: 1 << 32 };
/// `checkpoint.runs`: the fingerprint, then one record per evaluation.
pub const JOURNAL: Kind = Kind { name: "run journal", tag: *b"RUNS", max_record: 1 << 30 };

/// Why framed bytes cannot be read (or a payload cannot be written).
#[derive(Debug, thiserror::Error)]
pub enum FramedError {
    /// Shorter than the magic, but what there is starts like one.
    #[error("truncated ({len} bytes, shorter than the {MAGIC_LEN}-byte header)")]
    ShortMagic { len: usize },
    /// The first bytes are not the magic of this kind of file.
    #[error("not a Pisces {kind} file")]
    NotKind { kind: &'static str },
    /// A version this Pisces does not read.
    #[error("format version {found}, which this Pisces does not read (it reads {supported})")]
    Version { found: u8, supported: &'static str },
    /// A record's length over the kind's limit (a damaged length).
    #[error("a record at byte {at} claims {len} bytes, over the limit of {limit}")]
    TooLong { at: u64, len: u64, limit: u64 },
    /// The file ends inside a record (a write cut short).
    #[error("truncated: the record at byte {at} is cut short")]
    Torn { at: u64 },
    /// A record whose checksum does not match its bytes.
    #[error("checksum mismatch in the record at byte {at}")]
    Checksum { at: u64 },
    /// Bytes after the last record of a one-record file.
    #[error("{extra} unexpected bytes after the record")]
    Trailing { extra: u64 },
    /// The underlying reader failed.
    #[error(transparent)]
    Io(#[from] std::io::Error),
}

impl Kind {
    /// The 8-byte magic of this kind at `version`.
    pub fn magic(&self, version: u8) -> [u8; MAGIC_LEN] {
        let mut m = [0u8; MAGIC_LEN];
        m[..2].copy_from_slice(b"PS");
        m[2..6].copy_from_slice(&self.tag);
        m[6] = b'0' + (version / 10) % 10;
        m[7] = b'0' + version % 10;
        m
    }

    /// The format version of a file of this kind that starts with `start` (any version,
    /// for the caller to dispatch on).
    pub fn version_of(&self, start: &[u8]) -> Result<u8, FramedError> {
        let prefix = self.magic(VERSION);
        if start.len() < MAGIC_LEN {
            return Err(if prefix[..start.len().min(6)] == start[..start.len().min(6)] {
                FramedError::ShortMagic { len: start.len() }
            } else {
                FramedError::NotKind { kind: self.name }
            });
        }
        let (d1, d2) = (start[6], start[7]);
        if start[..6] != prefix[..6] || !d1.is_ascii_digit() || !d2.is_ascii_digit() {
            return Err(FramedError::NotKind { kind: self.name });
        }
        Ok((d1 - b'0') * 10 + (d2 - b'0'))
    }

    /// Append one record holding `payload` to `out`; a payload over the limit is refused.
    pub fn push_record(&self, out: &mut Vec<u8>, payload: &[u8]) -> Result<(), FramedError> {
        let len = payload.len() as u64;
        if len > self.max_record {
            return Err(FramedError::TooLong { at: out.len() as u64, len, limit: self.max_record });
        }
        out.reserve(RECORD_HEADER_LEN + payload.len());
        out.extend_from_slice(&len.to_le_bytes());
        out.extend_from_slice(&checksum(len, payload));
        out.extend_from_slice(payload);
        Ok(())
    }

    /// One record holding `payload`, framed.
    pub fn record(&self, payload: &[u8]) -> Result<Vec<u8>, FramedError> {
        let mut out = Vec::new();
        self.push_record(&mut out, payload)?;
        Ok(out)
    }

    /// A whole one-record file: the magic, then `payload` as its record.
    pub fn single(&self, payload: &[u8]) -> Result<Vec<u8>, FramedError> {
        let mut out = self.magic(VERSION).to_vec();
        self.push_record(&mut out, payload)?;
        Ok(out)
    }

    /// The payload of a one-record file of this kind at [`VERSION`]: exactly one intact
    /// record and nothing after it.
    pub fn read_single(&self, bytes: &[u8]) -> Result<Vec<u8>, FramedError> {
        let mut r = Reader::from_slice(bytes, *self)?;
        let payload = r.next_record()?.ok_or(FramedError::Torn { at: MAGIC_LEN as u64 })?;
        let extra = bytes.len() as u64 - r.position();
        if extra > 0 {
            return Err(FramedError::Trailing { extra });
        }
        Ok(payload)
    }
}

/// The checksum of a record: the first 8 bytes of SHA-256 over its length and payload.
pub fn checksum(len: u64, payload: &[u8]) -> [u8; 8] {
    let mut h = Sha256::new();
    h.update(len.to_le_bytes());
    h.update(payload);
    let d = h.finalize();
    let mut c = [0u8; 8];
    c.copy_from_slice(&d[..8]);
    c
}

/// Reads the records of a version-2 file one at a time.
#[derive(Debug)]
pub struct Reader<R> {
    inner: R,
    kind: Kind,
    /// Offset just after the last intact record (or the magic).
    pos: u64,
    /// Bytes the file has after `pos`, where known.
    remaining: Option<u64>,
}

impl<'a> Reader<&'a [u8]> {
    /// A reader of the framed file `bytes`.
    pub fn from_slice(bytes: &'a [u8], kind: Kind) -> Result<Self, FramedError> {
        Reader::new(bytes, kind, Some(bytes.len() as u64))
    }
}

impl<R: Read> Reader<R> {
    /// Read and check the magic (this kind, [`VERSION`]). `size`: the file's length where it
    /// is known, so that a length beyond its end is found before allocating.
    pub fn new(mut inner: R, kind: Kind, size: Option<u64>) -> Result<Self, FramedError> {
        let mut magic = [0u8; MAGIC_LEN];
        let got = read_full(&mut inner, &mut magic)?;
        let version = kind.version_of(&magic[..got])?;
        if version != VERSION {
            return Err(FramedError::Version { found: version, supported: "02" });
        }
        let remaining = size.map(|s| s.saturating_sub(MAGIC_LEN as u64));
        Ok(Reader { inner, kind, pos: MAGIC_LEN as u64, remaining })
    }

    /// Offset just after the last record read (the magic's end before the first): where an
    /// append-only file is cut back to when the next record is torn or corrupt.
    pub fn position(&self) -> u64 {
        self.pos
    }

    /// The next record's payload; `None` at the end of the file (exactly after a record).
    /// On an error the position stays at the start of the bad record.
    pub fn next_record(&mut self) -> Result<Option<Vec<u8>>, FramedError> {
        let at = self.pos;
        let mut head = [0u8; RECORD_HEADER_LEN];
        match read_full(&mut self.inner, &mut head)? {
            0 => return Ok(None),
            RECORD_HEADER_LEN => {}
            _ => return Err(FramedError::Torn { at }),
        }
        let len = u64::from_le_bytes(head[..8].try_into().expect("8 bytes"));
        if len > self.kind.max_record {
            return Err(FramedError::TooLong { at, len, limit: self.kind.max_record });
        }
        let body_left = self.remaining.map(|r| r.saturating_sub(RECORD_HEADER_LEN as u64));
        if body_left.is_some_and(|r| len > r) {
            return Err(FramedError::Torn { at });
        }
        let n = usize::try_from(len).map_err(|_| FramedError::TooLong { at, len, limit: usize::MAX as u64 })?;
        let mut payload = vec![0u8; n];
        if read_full(&mut self.inner, &mut payload)? != n {
            return Err(FramedError::Torn { at });
        }
        if head[8..] != checksum(len, &payload) {
            return Err(FramedError::Checksum { at });
        }
        let used = RECORD_HEADER_LEN as u64 + len;
        self.pos += used;
        self.remaining = self.remaining.map(|r| r - used);
        Ok(Some(payload))
    }
}

/// Fill `buf` from `r` as far as it goes: the bytes read (fewer at the end of the input).
fn read_full(r: &mut impl Read, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut got = 0;
    while got < buf.len() {
        match r.read(&mut buf[got..]) {
            Ok(0) => break,
            Ok(k) => got += k,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(got)
}

/// Version 1, read only: the checkpoint and the step log as Pisces wrote them before this
/// format (module docs).
pub mod v1 {
    use super::{FramedError, MAGIC_LEN};
    use sha2::{Digest, Sha256};

    /// The payload of a version-1 `checkpoint.bin` (magic already checked), its SHA-256
    /// checked.
    pub fn read_checkpoint(bytes: &[u8]) -> Result<&[u8], FramedError> {
        const HEAD: usize = MAGIC_LEN + 8 + 32;
        if bytes.len() < HEAD {
            return Err(FramedError::Torn { at: MAGIC_LEN as u64 });
        }
        let len = u64::from_le_bytes(bytes[8..16].try_into().expect("8 bytes"));
        let payload = &bytes[HEAD..];
        if payload.len() as u64 != len {
            return Err(if (payload.len() as u64) < len {
                FramedError::Torn { at: MAGIC_LEN as u64 }
            } else {
                FramedError::Trailing { extra: payload.len() as u64 - len }
            });
        }
        if Sha256::digest(payload).as_slice() != &bytes[16..HEAD] {
            return Err(FramedError::Checksum { at: MAGIC_LEN as u64 });
        }
        Ok(payload)
    }

    /// The records of a version-1 step log (magic already checked): each payload and the
    /// offset after it.
    pub fn step_records(bytes: &[u8]) -> impl Iterator<Item = Result<(&[u8], usize), FramedError>> + '_ {
        let mut at = MAGIC_LEN;
        std::iter::from_fn(move || {
            if at >= bytes.len() {
                return None;
            }
            let start = at;
            let torn = Err(FramedError::Torn { at: start as u64 });
            let Some(n) = bytes.get(at..at + 8) else {
                at = bytes.len();
                return Some(torn);
            };
            let n = u64::from_le_bytes(n.try_into().expect("8 bytes"));
            let end = usize::try_from(n).ok().and_then(|n| (at + 8).checked_add(n)).filter(|&e| e <= bytes.len());
            let Some(end) = end else {
                at = bytes.len();
                return Some(torn);
            };
            at = end;
            Some(Ok((&bytes[start + 8..end], end)))
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn file(kind: Kind, payloads: &[&[u8]]) -> Vec<u8> {
        let mut out = kind.magic(VERSION).to_vec();
        for p in payloads {
            kind.push_record(&mut out, p).unwrap();
        }
        out
    }

    fn all(bytes: &[u8], kind: Kind) -> Result<Vec<Vec<u8>>, FramedError> {
        let mut r = Reader::from_slice(bytes, kind)?;
        let mut out = Vec::new();
        while let Some(p) = r.next_record()? {
            out.push(p);
        }
        Ok(out)
    }

    #[test]
    fn the_layout_is_as_documented() {
        let bytes = file(STEP_LOG, &[b"abc"]);
        assert_eq!(&bytes[..8], b"PSSTEP02");
        assert_eq!(&bytes[8..16], &3u64.to_le_bytes());
        let mut h = Sha256::new();
        h.update(3u64.to_le_bytes());
        h.update(b"abc");
        assert_eq!(&bytes[16..24], &h.finalize()[..8]);
        assert_eq!(&bytes[24..], b"abc");
        assert_eq!(CHECKPOINT.magic(2), *b"PSCKPT02");
        assert_eq!(JOURNAL.magic(1), *b"PSRUNS01");
    }

    #[test]
    fn records_read_back_bit_for_bit() {
        let payloads: [&[u8]; 3] = [b"", &[0, 255, 7], &[42; 1000]];
        let bytes = file(JOURNAL, &payloads);
        let back = all(&bytes, JOURNAL).unwrap();
        assert_eq!(back, payloads.iter().map(|p| p.to_vec()).collect::<Vec<_>>());
        let one = CHECKPOINT.single(b"state").unwrap();
        assert_eq!(CHECKPOINT.read_single(&one).unwrap(), b"state");
    }

    #[test]
    fn the_magic_names_kind_and_version() {
        assert_eq!(CHECKPOINT.version_of(b"PSCKPT01").unwrap(), 1);
        assert_eq!(CHECKPOINT.version_of(b"PSCKPT02....").unwrap(), 2);
        assert!(matches!(CHECKPOINT.version_of(b"PSSTEP02"), Err(FramedError::NotKind { .. })));
        assert!(matches!(CHECKPOINT.version_of(b"PSCKPTxy"), Err(FramedError::NotKind { .. })));
        assert!(matches!(CHECKPOINT.version_of(b"PSCK"), Err(FramedError::ShortMagic { len: 4 })));
        assert!(matches!(CHECKPOINT.version_of(b""), Err(FramedError::ShortMagic { len: 0 })));
        assert!(matches!(CHECKPOINT.version_of(b"hello"), Err(FramedError::NotKind { .. })));
        // Another version is refused by the reader, with a typed error.
        let mut bytes = file(STEP_LOG, &[b"x"]);
        bytes[6..8].copy_from_slice(b"07");
        assert!(matches!(all(&bytes, STEP_LOG), Err(FramedError::Version { found: 7, .. })));
        bytes[6..8].copy_from_slice(b"01");
        assert!(matches!(all(&bytes, STEP_LOG), Err(FramedError::Version { found: 1, .. })));
    }

    /// A length over the limit, or past the end of the file, is an error before anything is
    /// allocated for it (a length of 2^63 would abort the process if it were allocated).
    #[test]
    fn a_huge_length_is_refused_before_allocating() {
        let mut bytes = file(JOURNAL, &[b"fingerprint", b"record"]);
        let second = MAGIC_LEN + RECORD_HEADER_LEN + 11;
        for len in [u64::MAX, 1 << 63, JOURNAL.max_record + 1] {
            bytes[second..second + 8].copy_from_slice(&len.to_le_bytes());
            let mut r = Reader::from_slice(&bytes, JOURNAL).unwrap();
            assert_eq!(r.next_record().unwrap().unwrap(), b"fingerprint");
            let e = r.next_record().unwrap_err();
            assert!(matches!(e, FramedError::TooLong { at, .. } if at == second as u64), "{e}");
            assert_eq!(r.position(), second as u64, "the position stays before the bad record");
        }
        // Within the limit but past the end of the file: torn, found without allocating.
        bytes[second..second + 8].copy_from_slice(&(1u64 << 29).to_le_bytes());
        assert!(matches!(all(&bytes, JOURNAL), Err(FramedError::Torn { .. })));
        // A streaming reader of unknown size still stops at the limit.
        bytes[second..second + 8].copy_from_slice(&u64::MAX.to_le_bytes());
        let mut r = Reader::new(&bytes[..], JOURNAL, None).unwrap();
        r.next_record().unwrap();
        assert!(matches!(r.next_record(), Err(FramedError::TooLong { .. })));
        // A writer refuses what a reader would.
        let small = Kind { max_record: 4, ..JOURNAL };
        assert!(matches!(small.record(b"12345"), Err(FramedError::TooLong { len: 5, limit: 4, .. })));
        assert!(small.record(b"1234").is_ok());
    }

    #[test]
    fn torn_tails_and_flipped_bytes_are_found_where_they_are() {
        let bytes = file(STEP_LOG, &[b"first", b"second record"]);
        let second = (MAGIC_LEN + RECORD_HEADER_LEN + 5) as u64;
        for cut in [bytes.len() - 1, second as usize + 3, second as usize + RECORD_HEADER_LEN] {
            let mut r = Reader::from_slice(&bytes[..cut], STEP_LOG).unwrap();
            assert_eq!(r.next_record().unwrap().unwrap(), b"first");
            assert!(matches!(r.next_record(), Err(FramedError::Torn { at }) if at == second), "cut at {cut}");
            assert_eq!(r.position(), second);
        }
        // Every single flipped bit after the magic is found, in the record it is in.
        for i in MAGIC_LEN..bytes.len() {
            for bit in 0..8 {
                let mut b = bytes.clone();
                b[i] ^= 1 << bit;
                let e = all(&b, STEP_LOG).expect_err("a flipped bit");
                let at = match e {
                    FramedError::Checksum { at } | FramedError::Torn { at } | FramedError::TooLong { at, .. } => at,
                    e => panic!("{e}"),
                };
                assert_eq!(at, if (i as u64) < second { MAGIC_LEN as u64 } else { second }, "byte {i}");
            }
        }
        // A one-record file: nothing may follow, nothing may be missing.
        let one = CHECKPOINT.single(b"state").unwrap();
        assert!(matches!(CHECKPOINT.read_single(&one[..one.len() - 1]), Err(FramedError::Torn { .. })));
        assert!(matches!(CHECKPOINT.read_single(&one[..MAGIC_LEN]), Err(FramedError::Torn { .. })));
        let mut longer = one.clone();
        longer.push(0);
        assert!(matches!(CHECKPOINT.read_single(&longer), Err(FramedError::Trailing { extra: 1 })));
        assert!(matches!(CHECKPOINT.read_single(&one[..3]), Err(FramedError::ShortMagic { len: 3 })));
    }

    #[test]
    fn version_one_files_read() {
        let payload = b"old checkpoint payload";
        let mut cp = b"PSCKPT01".to_vec();
        cp.extend_from_slice(&(payload.len() as u64).to_le_bytes());
        cp.extend_from_slice(&Sha256::digest(payload));
        cp.extend_from_slice(payload);
        assert_eq!(v1::read_checkpoint(&cp).unwrap(), payload);
        let n = cp.len();
        cp[n - 1] ^= 1;
        assert!(matches!(v1::read_checkpoint(&cp), Err(FramedError::Checksum { .. })));
        assert!(matches!(v1::read_checkpoint(&cp[..n - 1]), Err(FramedError::Torn { .. })));

        let mut log = b"PSSTEP01".to_vec();
        for p in [&b"a"[..], b"bc"] {
            log.extend_from_slice(&(p.len() as u64).to_le_bytes());
            log.extend_from_slice(p);
        }
        let recs: Vec<_> = v1::step_records(&log).collect::<Result<_, _>>().unwrap();
        assert_eq!(recs, vec![(&b"a"[..], 17), (&b"bc"[..], 27)]);
        let mut huge = log.clone();
        huge[8..16].copy_from_slice(&u64::MAX.to_le_bytes());
        assert!(matches!(v1::step_records(&huge).next(), Some(Err(FramedError::Torn { at: 8 }))));
        assert!(v1::step_records(&log[..log.len() - 1]).nth(1).unwrap().is_err());
    }
}
