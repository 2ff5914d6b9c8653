//! What the command line writes: sample CSV files, JSON text, output paths the user names.
//! The run directory's names, stage files, checksums, timing record and lock are
//! [`crate::run_dir`]'s (re-exported here for the subcommands).

pub use crate::run_dir::stages::{CHECKSUMS, STAGES, read_checksums, write_checksums};
pub use crate::run_dir::{
    CONFIG, DirLock, LOCK, LockError, SAMPLES, SUMMARY, TIMING, lock_dir, result_files, sha256_hex,
};
pub use pisces_core::file::{temp_path, write_atomic};
use pisces_samplers::SampleSet;
use std::fmt::Write as _;
use std::io;
use std::path::{Path, PathBuf};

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
