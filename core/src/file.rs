//! Replacing a file atomically and durably, so that a killed or crashed run never leaves a
//! half-written file under the final name. The one implementation: the sampler driver's
//! checkpoint and every result file of the command line use it.

use std::fs::File;
use std::io::{self, Write as _};
use std::path::{Path, PathBuf};

/// The temporary file [`write_atomic`] writes before the rename: `.NAME.tmp` beside `path`.
pub fn temp_path(path: &Path) -> PathBuf {
    let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("file");
    path.with_file_name(format!(".{name}.tmp"))
}

/// Write `contents` to `path`: into [`temp_path`], fsync it, rename it over `path`, then
/// fsync the directory so the rename itself survives a crash.
pub fn write_atomic(path: &Path, contents: &[u8]) -> io::Result<()> {
    let tmp = temp_path(path);
    {
        let mut f = File::create(&tmp)?;
        f.write_all(contents)?;
        f.sync_all()?;
    }
    std::fs::rename(&tmp, path)?;
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    // Best effort: some file systems cannot open or sync a directory.
    if let Ok(d) = File::open(dir) {
        let _ = d.sync_all();
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn replaces_whole_files_and_leaves_no_temporary() {
        let dir = std::env::temp_dir().join(format!("pisces-file-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("a.txt");
        write_atomic(&p, b"first, longer content").unwrap();
        write_atomic(&p, b"second").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"second");
        assert!(!temp_path(&p).exists());
        assert_eq!(temp_path(&p), dir.join(".a.txt.tmp"));
        // A directory in the way of the temporary file: an error, the old file intact.
        std::fs::create_dir(temp_path(&p)).unwrap();
        assert!(write_atomic(&p, b"third").is_err());
        assert_eq!(std::fs::read(&p).unwrap(), b"second");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
