//! Writing files safely. A file a run owns is replaced atomically and durably, so that a
//! killed or crashed run never leaves a half-written file under the final name, and is
//! never written through a symbolic link, so that a link planted in a run directory cannot
//! make a run write outside it. The one implementation: the sampler driver's checkpoint,
//! its step log, the run journal and every result file of the command line use it.

use std::fs::{File, OpenOptions};
use std::io::{self, Write as _};
use std::path::{Path, PathBuf};

/// The temporary file [`write_atomic`] writes before the rename: `.NAME.tmp` beside `path`.
pub fn temp_path(path: &Path) -> PathBuf {
    let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("file");
    path.with_file_name(format!(".{name}.tmp"))
}

/// Write `contents` to `path`: into [`temp_path`] (created exclusively, after removing
/// whatever a crash or anyone else left there, a symbolic link included, never its target),
/// fsync it, rename it over `path` (a link at `path` is replaced, its target untouched),
/// then fsync the directory so the rename itself survives a crash.
pub fn write_atomic(path: &Path, contents: &[u8]) -> io::Result<()> {
    let tmp = temp_path(path);
    let mut f = create_fresh(&tmp)?;
    let written = f.write_all(contents).and_then(|()| f.sync_all()).and_then(|()| std::fs::rename(&tmp, path));
    drop(f);
    if let Err(e) = written {
        let _ = std::fs::remove_file(&tmp);
        return Err(e);
    }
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

/// Create `path` as a new, empty file opened for writing (`O_EXCL`, which never follows a
/// link), removing a stale file or link in the way first; a directory in the way is an error.
fn create_fresh(path: &Path) -> io::Result<File> {
    let mut last = None;
    for _ in 0..4 {
        match OpenOptions::new().write(true).create_new(true).open(path) {
            Ok(f) => return Ok(f),
            Err(e) if e.kind() == io::ErrorKind::AlreadyExists => {
                match std::fs::remove_file(path) {
                    Ok(()) => {}
                    Err(r) if r.kind() == io::ErrorKind::NotFound => {}
                    // E.g. "Is a directory": says why better than "File exists".
                    Err(r) => return Err(r),
                }
                last = Some(e);
            }
            Err(e) => return Err(e),
        }
    }
    // Someone keeps creating it again: give up rather than loop.
    Err(last.unwrap_or_else(|| io::Error::from(io::ErrorKind::AlreadyExists)))
}

/// Open `path` with `options` (for writing or appending) unless it is a symbolic link
/// (`O_NOFOLLOW` on Unix): the one way a run opens a file it keeps writing to in place.
/// A link is refused with an error that says so; its target is never touched.
pub fn open_no_follow(options: &mut OpenOptions, path: &Path) -> io::Result<File> {
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt as _;
        options.custom_flags(libc::O_NOFOLLOW);
        options
            .open(path)
            .map_err(|e| if e.raw_os_error() == Some(libc::ELOOP) && is_link(path) { link_refused() } else { e })
    }
    #[cfg(not(unix))]
    {
        // Without O_NOFOLLOW: look first (a race remains, which Unix closes).
        if is_link(path) {
            return Err(link_refused());
        }
        options.open(path)
    }
}

fn is_link(path: &Path) -> bool {
    std::fs::symlink_metadata(path).is_ok_and(|m| m.file_type().is_symlink())
}

fn link_refused() -> io::Error {
    io::Error::other("a symbolic link, which Pisces never writes through; remove it")
}

/// Write `contents` to a file a user named on the command line (`compare --json`,
/// `synth --out`): a regular file or a new name is replaced atomically ([`write_atomic`]);
/// anything else (a symbolic link, a FIFO, a device such as `/dev/stdout`) is opened and
/// written in place, links followed, as the shell's `>` does.
pub fn write_named(path: &Path, contents: &[u8]) -> io::Result<()> {
    match std::fs::symlink_metadata(path) {
        Ok(m) if !m.is_file() && !m.is_dir() => {
            let mut f = OpenOptions::new().write(true).create(true).truncate(true).open(path)?;
            f.write_all(contents)?;
            f.flush()
        }
        _ => write_atomic(path, contents),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn replaces_whole_files_and_leaves_no_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.txt");
        write_atomic(&p, b"first, longer content").unwrap();
        write_atomic(&p, b"second").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"second");
        assert!(!temp_path(&p).exists());
        assert_eq!(temp_path(&p), dir.path().join(".a.txt.tmp"));
        // A directory in the way of the temporary file: an error, the old file intact.
        std::fs::create_dir(temp_path(&p)).unwrap();
        assert!(write_atomic(&p, b"third").is_err());
        assert_eq!(std::fs::read(&p).unwrap(), b"second");
    }

    /// A stale temporary file (a crash) or a link planted at the temporary name is removed,
    /// never written through; the write succeeds and the link's target is untouched.
    #[cfg(unix)]
    #[test]
    fn never_writes_through_a_link_at_the_temporary_name() {
        let dir = tempfile::tempdir().unwrap();
        let victim = dir.path().join("victim");
        std::fs::write(&victim, b"keep me").unwrap();
        let p = dir.path().join("samples.csv");
        std::os::unix::fs::symlink(&victim, temp_path(&p)).unwrap();
        write_atomic(&p, b"new").unwrap();
        assert_eq!(std::fs::read(&victim).unwrap(), b"keep me");
        assert_eq!(std::fs::read(&p).unwrap(), b"new");
        assert!(std::fs::symlink_metadata(temp_path(&p)).is_err(), "the link is gone");

        std::fs::write(temp_path(&p), b"a crash left this, much longer than the new text").unwrap();
        write_atomic(&p, b"newer").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"newer");

        // A link at the final name is replaced by the file, its target untouched.
        let q = dir.path().join("summary.json");
        std::os::unix::fs::symlink(&victim, &q).unwrap();
        write_atomic(&q, b"summary").unwrap();
        assert_eq!(std::fs::read(&victim).unwrap(), b"keep me");
        assert!(std::fs::symlink_metadata(&q).unwrap().is_file());
    }

    #[cfg(unix)]
    #[test]
    fn open_no_follow_refuses_a_link_and_opens_a_file() {
        let dir = tempfile::tempdir().unwrap();
        let victim = dir.path().join("victim");
        std::fs::write(&victim, b"keep me").unwrap();
        let link = dir.path().join("checkpoint.runs");
        std::os::unix::fs::symlink(&victim, &link).unwrap();
        let e = open_no_follow(OpenOptions::new().write(true).create(true).truncate(true), &link).unwrap_err();
        assert!(e.to_string().contains("symbolic link"), "{e}");
        assert_eq!(std::fs::read(&victim).unwrap(), b"keep me");
        // A dangling link is refused as well (nothing created at its target).
        let dangling = dir.path().join("checkpoint.steps");
        std::os::unix::fs::symlink(dir.path().join("nowhere"), &dangling).unwrap();
        assert!(open_no_follow(OpenOptions::new().write(true).create(true), &dangling).is_err());
        assert!(!dir.path().join("nowhere").exists());
        // A plain file (or a new one) opens.
        let plain = dir.path().join("plain");
        let mut f = open_no_follow(OpenOptions::new().append(true).create(true), &plain).unwrap();
        f.write_all(b"x").unwrap();
        assert_eq!(std::fs::read(&plain).unwrap(), b"x");
    }

    #[cfg(unix)]
    #[test]
    fn write_named_writes_through_links_and_fifos_and_replaces_files() {
        let dir = tempfile::tempdir().unwrap();
        // A regular file: replaced.
        let p = dir.path().join("out.json");
        std::fs::write(&p, b"old, longer content").unwrap();
        write_named(&p, b"new").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"new");
        // A link: its target is written, the link kept.
        let link = dir.path().join("link.json");
        std::os::unix::fs::symlink(&p, &link).unwrap();
        write_named(&link, b"through").unwrap();
        assert!(std::fs::symlink_metadata(&link).unwrap().file_type().is_symlink());
        assert_eq!(std::fs::read(&p).unwrap(), b"through");
        // A FIFO: written to (and left a FIFO), as a reader sees.
        let fifo = dir.path().join("fifo");
        let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
        // SAFETY: `c` is a valid NUL-terminated path that outlives the call.
        assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
        let reader = {
            let fifo = fifo.clone();
            std::thread::spawn(move || std::fs::read(&fifo).unwrap())
        };
        write_named(&fifo, b"to the reader").unwrap();
        assert_eq!(reader.join().unwrap(), b"to the reader");
        use std::os::unix::fs::FileTypeExt as _;
        assert!(std::fs::symlink_metadata(&fifo).unwrap().file_type().is_fifo());
        // A device: written to, not replaced.
        write_named(Path::new("/dev/null"), b"gone").unwrap();
        assert!(std::fs::symlink_metadata("/dev/null").unwrap().file_type().is_char_device());
    }
}
