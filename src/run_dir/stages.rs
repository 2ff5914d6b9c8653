//! The stage files of a run directory: `stages/stage_NNN.csv`, the samples after step NNN
//! (counted from 1, at least three digits), and `stages/checksums.sha256`, the SHA-256 of
//! each (`sha256sum` format), which `--resume` checks. The one place their names are made
//! and read.

use std::collections::BTreeMap;
use std::io;
use std::path::{Path, PathBuf};

/// Directory of the stage files, in the run directory.
pub const STAGES: &str = "stages";
/// SHA-256 of each stage file, in [`STAGES`].
pub const CHECKSUMS: &str = "checksums.sha256";
/// How every stage file's name starts.
pub const PREFIX: &str = "stage_";
const EXTENSION: &str = ".csv";

/// `stage_NNN`, the stem of step `number`'s (from 1) files: the stage file, and the plots
/// of it (`corner_stage_NNN.png`).
pub fn stem(number: usize) -> String {
    format!("{PREFIX}{number:03}")
}

/// `stage_NNN.csv`, the name of step `number`'s (from 1) stage file.
pub fn file_name(number: usize) -> String {
    stem(number) + EXTENSION
}

/// The stage file of step `index` (from 0, as the driver's observer counts):
/// `DIR/stages/stage_001.csv` for 0.
pub fn path(dir: &Path, index: usize) -> PathBuf {
    dir.join(STAGES).join(file_name(index + 1))
}

/// The step number (from 1) of a stage file's name (`stage_007.csv` → 7), `None` for any
/// other name.
pub fn number(name: &str) -> Option<usize> {
    name.strip_prefix(PREFIX)?.strip_suffix(EXTENSION)?.parse().ok()
}

/// Whether a name in [`STAGES`] is the temporary file of a stage file being written
/// (`.stage_NNN.csv.tmp`).
pub fn is_temp(name: &str) -> bool {
    name.strip_prefix('.').is_some_and(|n| n.starts_with(PREFIX))
}

/// Whether a name in [`STAGES`] is a run's own stage file or the temporary file of one:
/// what `--force` removes.
pub fn is_own(name: &str) -> bool {
    name.starts_with(PREFIX) || is_temp(name)
}

/// The stage files of `dir`, in step order.
pub fn files(dir: &Path) -> Vec<PathBuf> {
    let mut files: Vec<(usize, PathBuf)> = std::fs::read_dir(dir.join(STAGES))
        .into_iter()
        .flatten()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter_map(|p| Some((number(p.file_name()?.to_str()?)?, p)))
        .collect();
    files.sort();
    files.into_iter().map(|(_, p)| p).collect()
}

/// Path of the checksums file of `dir`.
pub fn checksums_path(dir: &Path) -> PathBuf {
    dir.join(STAGES).join(CHECKSUMS)
}

/// The stage checksums of `dir` (file name → hex digest); `None` when there is no file.
pub fn read_checksums(dir: &Path) -> Option<BTreeMap<String, String>> {
    let text = std::fs::read_to_string(checksums_path(dir)).ok()?;
    Some(
        text.lines()
            .filter_map(|l| l.split_once("  ").map(|(h, n)| (n.trim().to_string(), h.trim().to_string())))
            .collect(),
    )
}

/// Write the stage checksums of `dir` atomically.
pub fn write_checksums(dir: &Path, sums: &BTreeMap<String, String>) -> io::Result<()> {
    let text: String = sums.iter().map(|(n, h)| format!("{h}  {n}\n")).collect();
    pisces_core::file::write_atomic(&checksums_path(dir), text.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_read_back() {
        assert_eq!(file_name(1), "stage_001.csv");
        assert_eq!(file_name(1234), "stage_1234.csv");
        assert_eq!(path(Path::new("r"), 0), Path::new("r/stages/stage_001.csv"));
        for n in [1, 7, 999, 1000, 123456] {
            assert_eq!(number(&file_name(n)), Some(n));
        }
        assert_eq!(number("stage_007.csv"), Some(7));
        assert_eq!(number(".stage_007.csv.tmp"), None);
        assert_eq!(number(CHECKSUMS), None);
        assert_eq!(number("stage_x.csv"), None);
        assert!(is_own("stage_001.csv") && is_own(".stage_001.csv.tmp"));
        assert!(!is_own(CHECKSUMS) && !is_own(".other"));
    }

    #[test]
    fn files_are_in_step_order_and_checksums_round_trip() {
        let d = tempfile::tempdir().unwrap();
        std::fs::create_dir(d.path().join(STAGES)).unwrap();
        for n in [10, 2, 1000, 1] {
            std::fs::write(path(d.path(), n - 1), "x").unwrap();
        }
        std::fs::write(d.path().join(STAGES).join("notes.txt"), "x").unwrap();
        let names: Vec<_> = files(d.path()).iter().map(|p| number(p.file_name().unwrap().to_str().unwrap())).collect();
        assert_eq!(names, [Some(1), Some(2), Some(10), Some(1000)]);
        assert_eq!(read_checksums(d.path()), None);
        let sums: BTreeMap<_, _> = [(file_name(1), "ab".to_string()), (file_name(2), "cd".to_string())].into();
        write_checksums(d.path(), &sums).unwrap();
        assert_eq!(
            std::fs::read_to_string(checksums_path(d.path())).unwrap(),
            "ab  stage_001.csv\ncd  stage_002.csv\n"
        );
        assert_eq!(read_checksums(d.path()), Some(sums));
    }
}
