//! Output paths the user names, and paths in messages. The run directory's names, files
//! and records are [`crate::run_dir`]'s (re-exported here for the subcommands).

pub use crate::run_dir::samples::{fmt_f64, read_samples_csv, samples_csv};
pub use crate::run_dir::{CONFIG, LOCK, LockError, SAMPLES, SUMMARY, TIMING, json_text, lock_dir, sha256_hex};
pub use pisces_core::file::write_atomic;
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
    fn relative_paths() {
        assert_eq!(relative_path(Path::new("/a/b/runs/x"), Path::new("/a/b/ex")).unwrap(), PathBuf::from("../../ex"));
        assert_eq!(relative_path(Path::new("/a"), Path::new("/a")).unwrap(), PathBuf::from("."));
        assert_eq!(relative_path(Path::new("/tmp/x"), Path::new("/work/ex")), None);
        assert_eq!(absolute(Path::new("/a/./b/../c")), PathBuf::from("/a/c"));
    }
}
