//! The run directory: file names, sample CSV files.
//!
//! ```text
//! DIR/config.toml        effective configuration (after --set, --seed, --bridge)
//! DIR/samples.csv        posterior samples
//! DIR/stages/stage_NNN.csv  the samples after step NNN (1-based)
//! DIR/summary.json       statistics, evidence, diagnostics (reproducible)
//! DIR/timing.json        wall-clock times, threads (not reproducible)
//! ```
//! plus the sampler driver's checkpoint (`checkpoint.bin` and its step log
//! `checkpoint.steps`, kept after the run finishes:
//! `--resume` of a finished run rewrites the same files), its run journal
//! (`checkpoint.runs`, while a run is unfinished), `stages/checksums.sha256`
//! (the SHA-256 of each stage file, checked by `--resume`; `sha256sum -c` reads it) and
//! `.pisces.lock` (locked while a run writes the directory).

pub use pisces_core::file::{temp_path, write_atomic};
use pisces_samplers::SampleSet;
use std::fmt::Write as _;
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
/// Directory of per-step sample files.
pub const STAGES: &str = "stages";

/// SHA-256 of each stage file (`sha256sum` format), in `stages/`.
pub const CHECKSUMS: &str = "checksums.sha256";
/// Lock file of a run directory: held exclusively while a run writes it.
pub const LOCK: &str = ".pisces.lock";

/// Hex SHA-256 of `bytes`.
pub fn sha256_hex(bytes: &[u8]) -> String {
    use sha2::Digest as _;
    sha2::Sha256::digest(bytes).iter().map(|b| format!("{b:02x}")).collect()
}

/// The stage checksums of `dir` (file name → hex digest); `None` when there is no file.
pub fn read_checksums(dir: &Path) -> Option<std::collections::BTreeMap<String, String>> {
    let text = std::fs::read_to_string(dir.join(STAGES).join(CHECKSUMS)).ok()?;
    Some(
        text.lines()
            .filter_map(|l| l.split_once("  ").map(|(h, n)| (n.trim().to_string(), h.trim().to_string())))
            .collect(),
    )
}

/// Write the stage checksums of `dir` atomically.
pub fn write_checksums(dir: &Path, sums: &std::collections::BTreeMap<String, String>) -> io::Result<()> {
    let text: String = sums.iter().map(|(n, h)| format!("{h}  {n}\n")).collect();
    write_atomic(&dir.join(STAGES).join(CHECKSUMS), text.as_bytes())
}

/// Write `contents` to an output file the user named (`compare --json`, `synth --out`):
/// `-` is standard output; otherwise [`pisces_core::file::write_named`] (a regular file or
/// a new name replaced atomically, a symbolic link, FIFO or device written in place).
pub fn write_named(path: &Path, contents: &[u8]) -> io::Result<()> {
    if path.as_os_str() == "-" {
        use std::io::Write as _;
        let mut out = io::stdout().lock();
        return out.write_all(contents).and_then(|()| out.flush());
    }
    pisces_core::file::write_named(path, contents)
}

/// How an output path is named in messages: `standard output` for `-`.
pub fn named(path: &Path) -> String {
    if path.as_os_str() == "-" { "standard output".to_string() } else { path.display().to_string() }
}

/// An exclusive lock on a run directory, released when dropped (or the process dies).
#[derive(Debug)]
pub struct DirLock {
    _file: std::fs::File,
}

/// Why a run directory could not be locked.
#[derive(Debug)]
pub enum LockError {
    /// Another process holds it; its note (`pid N`) if it could be read.
    Held(String),
    Io(io::Error),
}

/// Lock `dir` (which must exist) for writing, recording this process's id in the lock file.
pub fn lock_dir(dir: &Path) -> Result<DirLock, LockError> {
    use std::io::Write as _;
    let path = dir.join(LOCK);
    // Never through a link planted at the lock's name (it would write outside DIR).
    let mut f = pisces_core::file::open_no_follow(
        std::fs::OpenOptions::new().read(true).write(true).create(true).truncate(false),
        &path,
    )
    .map_err(LockError::Io)?;
    match f.try_lock() {
        Ok(()) => {}
        Err(std::fs::TryLockError::WouldBlock) => {
            let note = std::fs::read_to_string(&path).unwrap_or_default().trim().to_string();
            return Err(LockError::Held(note));
        }
        Err(std::fs::TryLockError::Error(e)) => return Err(LockError::Io(e)),
    }
    f.set_len(0).map_err(LockError::Io)?;
    writeln!(f, "pid {}", std::process::id()).map_err(LockError::Io)?;
    Ok(DirLock { _file: f })
}

/// The file of step `index` (0-based, as the driver's observer counts): `stages/stage_001.csv` for 0.
pub fn stage_file(dir: &Path, index: usize) -> PathBuf {
    dir.join(STAGES).join(format!("stage_{:03}.csv", index + 1))
}

/// Shortest text that parses back to the same `f64`: plain decimal for moderate
/// magnitudes, exponent notation otherwise; `inf`, `-inf`, `NaN` for the rest.
pub fn fmt_f64(x: f64) -> String {
    if x.is_nan() {
        "NaN".to_string()
    } else if x.is_infinite() {
        if x > 0.0 { "inf".to_string() } else { "-inf".to_string() }
    } else if x == 0.0 || (1e-5..1e16).contains(&x.abs()) {
        format!("{x}")
    } else {
        format!("{x:e}")
    }
}

/// CSV text of a sample set: a column per parameter, then `ln_likelihood`, `ln_prior`.
pub fn samples_csv(names: &[String], set: &SampleSet) -> String {
    let mut s = String::with_capacity(set.samples.len() * (names.len() + 2) * 20);
    for n in names {
        s.push_str(&csv_field(n));
        s.push(',');
    }
    s.push_str("ln_likelihood,ln_prior\n");
    for ((theta, ll), lp) in set.samples.iter().zip(&set.ln_likelihood).zip(&set.ln_prior) {
        for v in theta {
            let _ = write!(s, "{},", fmt_f64(*v));
        }
        let _ = writeln!(s, "{},{}", fmt_f64(*ll), fmt_f64(*lp));
    }
    s
}

fn csv_field(name: &str) -> String {
    if name.contains([',', '"', '\n', '\r']) { format!("\"{}\"", name.replace('"', "\"\"")) } else { name.to_string() }
}

/// Read a sample CSV written by [`samples_csv`]: parameter names and the samples.
pub fn read_samples_csv(path: &Path) -> Result<(Vec<String>, SampleSet), String> {
    let mut rdr = csv::Reader::from_path(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let headers: Vec<String> =
        rdr.headers().map_err(|e| format!("{}: {e}", path.display()))?.iter().map(str::to_string).collect();
    let n = headers.len();
    if n < 2 || headers[n - 2] != "ln_likelihood" || headers[n - 1] != "ln_prior" {
        return Err(format!("{}: the last two columns must be `ln_likelihood,ln_prior`", path.display()));
    }
    let mut set = SampleSet::default();
    for (row, rec) in rdr.records().enumerate() {
        let rec = rec.map_err(|e| format!("{}: row {}: {e}", path.display(), row + 1))?;
        let vals: Vec<f64> = rec
            .iter()
            .map(|f| f.parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|e| format!("{}: row {}: {e}", path.display(), row + 1))?;
        if vals.len() != n {
            return Err(format!("{}: row {} has {} fields, expected {n}", path.display(), row + 1, vals.len()));
        }
        set.samples.push(vals[..n - 2].to_vec());
        set.ln_likelihood.push(vals[n - 2]);
        set.ln_prior.push(vals[n - 1]);
    }
    Ok((headers[..n - 2].to_vec(), set))
}

/// `serde_json` pretty text plus a final newline.
pub fn json_text<T: serde::Serialize>(v: &T) -> String {
    serde_json::to_string_pretty(v).expect("JSON serialisation of plain data") + "\n"
}

/// The result files `pisces run` writes (not the checkpoint), in the order they are removed
/// by `--force`.
pub fn result_files(dir: &Path) -> Vec<PathBuf> {
    [SUMMARY, SAMPLES, TIMING, CONFIG].iter().map(|f| dir.join(f)).collect()
}

/// Relative path from directory `from` to `to` (both absolute and normalised); `None`
/// when they share nothing below the root (then the absolute path reads better).
pub fn relative_path(from: &Path, to: &Path) -> Option<PathBuf> {
    use std::path::Component;
    let a: Vec<Component> = from.components().collect();
    let b: Vec<Component> = to.components().collect();
    let common = a.iter().zip(&b).take_while(|(x, y)| x == y).count();
    let root = a.iter().take_while(|c| matches!(c, Component::Prefix(_) | Component::RootDir)).count();
    if common <= root && !(a.len() == root && b.len() == root) {
        return None;
    }
    let mut p = PathBuf::new();
    for _ in common..a.len() {
        p.push("..");
    }
    for c in &b[common..] {
        p.push(c.as_os_str());
    }
    if p.as_os_str().is_empty() {
        p.push(".");
    }
    Some(p)
}

/// Make a path absolute and lexically normalised (`.` and `..` removed) without touching
/// the file system beyond the current directory.
pub fn absolute(p: &Path) -> PathBuf {
    use std::path::Component;
    let abs = if p.is_absolute() {
        p.to_path_buf()
    } else {
        std::env::current_dir().map(|d| d.join(p)).unwrap_or_else(|_| p.to_path_buf())
    };
    let mut out = PathBuf::new();
    for c in abs.components() {
        match c {
            Component::CurDir => {}
            Component::ParentDir => {
                out.pop();
            }
            other => out.push(other.as_os_str()),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn floats_round_trip() {
        for x in [0.0, -0.0, 1.0, 0.1, 1.0 / 3.0, 1e-300, -2.5e-7, 123456.789, 6.02e23, f64::MAX, f64::MIN_POSITIVE] {
            let s = fmt_f64(x);
            assert_eq!(s.parse::<f64>().unwrap().to_bits(), x.to_bits(), "{x} -> {s}");
        }
        assert_eq!(fmt_f64(f64::NEG_INFINITY), "-inf");
        assert_eq!("-inf".parse::<f64>().unwrap(), f64::NEG_INFINITY);
        assert_eq!(fmt_f64(0.25), "0.25");
        assert_eq!(fmt_f64(1e-7), "1e-7");
    }

    #[test]
    fn csv_round_trip() {
        let set = SampleSet {
            samples: vec![vec![1.0, -0.1], vec![1.0 / 3.0, 2e-9]],
            ln_likelihood: vec![-1.5, f64::NEG_INFINITY],
            ln_prior: vec![0.0, -0.7],
        };
        let names = vec!["a".to_string(), "b".to_string()];
        let dir = std::env::temp_dir().join(format!("pisces-out-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("s.csv");
        write_atomic(&p, samples_csv(&names, &set).as_bytes()).unwrap();
        let (n2, s2) = read_samples_csv(&p).unwrap();
        assert_eq!(n2, names);
        assert_eq!(s2, set);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn relative_paths() {
        assert_eq!(relative_path(Path::new("/a/b/runs/x"), Path::new("/a/b/ex")).unwrap(), PathBuf::from("../../ex"));
        assert_eq!(relative_path(Path::new("/a"), Path::new("/a")).unwrap(), PathBuf::from("."));
        assert_eq!(relative_path(Path::new("/tmp/x"), Path::new("/work/ex")), None);
        assert_eq!(absolute(Path::new("/a/./b/../c")), PathBuf::from("/a/c"));
    }
}
