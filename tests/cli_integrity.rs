//! Nothing silently wrong, nothing written outside the run (issue 22, items 3–6 and 16),
//! end to end on the tiny line problem (`tests/data/line.toml`) and a small SBC: a resume
//! without the stage checksums and a damaged SBC replicate are refused (exit 2); links
//! planted in a run directory are never written through; `compare --json` and
//! `synth --out` write through links, FIFOs and `-` alike and replace only regular files;
//! `synth` overwrites an existing file only with `--force`.

mod cli_common;
use cli_common::*;
use std::path::Path;

const PRECIOUS: &[u8] = b"precious, not a Pisces file\n";

/// The line problem in `d`, and a finished run of it in `d/r`.
fn line_run(d: &Path) {
    copy_data("line.toml", d);
    copy_data("line.csv", d);
    assert_ok(&run_in(d, &["run", "line.toml", "--out", "r", "-q"]));
}

/// Change one digit of the first number after `after` in `path` (the file still parses).
fn flip_a_digit(path: &Path, after: &str) {
    let mut text = std::fs::read(path).unwrap();
    let start = text.windows(after.len()).position(|w| w == after.as_bytes()).expect("the marker") + after.len();
    let i = start + text[start..].iter().position(|c| c.is_ascii_digit() && *c != b'0').expect("a digit");
    text[i] ^= 1; // '1' ↔ '0', '2' ↔ '3', …: still a digit
    std::fs::write(path, text).unwrap();
}

#[test]
fn resume_refuses_stage_files_whose_checksums_are_missing() {
    let dir = tempdir();
    let d = dir.path();
    line_run(d);
    let sums = d.join("r/stages/checksums.sha256");
    std::fs::remove_file(&sums).unwrap();
    // A damaged stage file: kept silently before, with a new checksum file covering it.
    flip_a_digit(&d.join("r/stages/stage_001.csv"), "\n");
    let args = ["run", "line.toml", "--out", "r", "--resume", "-q"];
    assert_refused(&run_in(d, &args), &args, &["checksums.sha256", "missing", "--force"]);
    assert!(!sums.exists(), "a checksum file was written for unchecked stage files");
    // --force starts over.
    assert_ok(&run_in(d, &["run", "line.toml", "--out", "r", "--force", "-q"]));
    assert!(sums.is_file());
    assert_ok(&run_in(d, &["run", "line.toml", "--out", "r", "--resume", "-q"]));
}

#[test]
fn resume_refuses_a_damaged_sbc_replicate() {
    let dir = tempdir();
    let d = dir.path();
    write_sbc_toy(d);
    assert_ok(&run_in(d, &["sbc", "lg.toml", "-r", "10", "--out", "s", "-q"]));
    let ranks = std::fs::read(d.join("s/ranks.csv")).unwrap();
    let rep = d.join("s/replicates/rep_000009.json");
    let good = std::fs::read(&rep).unwrap();
    assert!(String::from_utf8_lossy(&good).contains("\"sha256\""), "no checksum in the replicate file");
    flip_a_digit(&rep, "\"truth\"");
    let args = ["sbc", "lg.toml", "-r", "10", "--out", "s", "--resume", "-q"];
    assert_refused(&run_in(d, &args), &args, &["rep_000009.json", "damaged", "delete it"]);
    assert_eq!(std::fs::read(d.join("s/ranks.csv")).unwrap(), ranks, "ranks.csv changed");

    // Intact again: resumed to the same files.
    std::fs::write(&rep, &good).unwrap();
    assert_ok(&run_in(d, &args));
    assert_eq!(std::fs::read(d.join("s/ranks.csv")).unwrap(), ranks);

    // A file of format 1 (before checksums): used, with a warning, and left as it was.
    let mut v: serde_json::Value = serde_json::from_slice(&good).unwrap();
    v.as_object_mut().unwrap().remove("sha256");
    v["format"] = "pisces-sbc-replicate-1".into();
    let old = serde_json::to_string_pretty(&v).unwrap();
    std::fs::write(&rep, &old).unwrap();
    let o = run_in(d, &["sbc", "lg.toml", "-r", "10", "--out", "s", "--resume"]);
    assert_ok(&o);
    assert!(stderr(&o).contains("used unchecked"), "{}", stderr(&o));
    assert_eq!(std::fs::read(d.join("s/ranks.csv")).unwrap(), ranks);
    assert_eq!(std::fs::read_to_string(&rep).unwrap(), old);
}

#[cfg(unix)]
mod unix {
    use super::*;
    use std::os::unix::fs::{FileTypeExt as _, OpenOptionsExt as _, symlink};

    fn is_link(p: &Path) -> bool {
        std::fs::symlink_metadata(p).unwrap().file_type().is_symlink()
    }

    fn mkfifo(p: &Path) {
        let c = std::ffi::CString::new(p.to_str().unwrap()).unwrap();
        // SAFETY: `c` is a valid NUL-terminated path that outlives the call.
        assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0, "mkfifo {}", p.display());
    }

    /// Open a FIFO for reading without waiting for a writer, so that a test cannot hang.
    fn fifo_reader(p: &Path) -> std::fs::File {
        std::fs::OpenOptions::new().read(true).custom_flags(libc::O_NONBLOCK).open(p).unwrap()
    }

    /// What a writer left in the FIFO (read without blocking).
    fn drain(mut f: std::fs::File) -> Vec<u8> {
        use std::io::Read as _;
        let mut out = Vec::new();
        let mut buf = [0u8; 4096];
        loop {
            match f.read(&mut buf) {
                Ok(0) => break,
                Ok(n) => out.extend_from_slice(&buf[..n]),
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => break,
                Err(e) => panic!("{e}"),
            }
        }
        out
    }

    /// A temporary file name planted as a link (or left by a crash) is removed, never
    /// written through: the run succeeds and the link's target is untouched.
    #[test]
    fn a_run_never_writes_through_a_link_at_a_temporary_name() {
        let dir = tempdir();
        let d = dir.path();
        copy_data("line.toml", d);
        copy_data("line.csv", d);
        assert_ok(&run_in(d, &["run", "line.toml", "--out", "clean", "-q"]));
        for name in [".samples.csv.tmp", ".checkpoint.bin.tmp", ".timing.json.tmp", ".summary.json.tmp"] {
            let out = d.join(format!("out{name}"));
            std::fs::create_dir_all(out.join("stages")).unwrap();
            let victim = d.join(format!("victim{name}"));
            std::fs::write(&victim, PRECIOUS).unwrap();
            symlink(&victim, out.join(name)).unwrap();
            // A stale temporary of a crash, as a regular file, in the stages as well.
            std::fs::write(out.join("stages/.stage_001.csv.tmp"), b"half a stage").unwrap();
            let o = run_in(d, &["run", "line.toml", "--out", out.to_str().unwrap(), "-q"]);
            assert_ok(&o);
            assert_eq!(std::fs::read(&victim).unwrap(), PRECIOUS, "{name}: the link's target was written");
            assert!(std::fs::symlink_metadata(out.join(name)).is_err(), "{name}: the link is left");
            assert_eq!(
                std::fs::read(out.join("samples.csv")).unwrap(),
                std::fs::read(d.join("clean/samples.csv")).unwrap(),
                "{name}: other samples"
            );
        }
    }

    /// A link at a file a run keeps open for writing (lock, step log, run journal) is
    /// refused with an error that says so; its target is untouched.
    #[test]
    fn a_run_refuses_a_link_at_a_file_it_writes_in_place() {
        let dir = tempdir();
        let d = dir.path();
        copy_data("line.toml", d);
        copy_data("line.csv", d);
        for name in [".pisces.lock", "checkpoint.steps", "checkpoint.runs"] {
            let out = d.join(format!("out{name}"));
            std::fs::create_dir_all(&out).unwrap();
            let victim = d.join(format!("victim{name}"));
            std::fs::write(&victim, PRECIOUS).unwrap();
            symlink(&victim, out.join(name)).unwrap();
            let o = run_in(d, &["run", "line.toml", "--out", out.to_str().unwrap(), "-q"]);
            assert!(!o.status.success(), "{name}: exit 0");
            assert!(stderr(&o).contains("symbolic link"), "{name}: {}", stderr(&o));
            assert!(!stderr(&o).contains("panicked"), "{}", stderr(&o));
            assert_eq!(std::fs::read(&victim).unwrap(), PRECIOUS, "{name}: the link's target was written");
            assert!(is_link(&out.join(name)), "{name}: the link was replaced");
        }
        // A linked `stages` directory: refused before anything is written (exit 2).
        let out = d.join("out_stages");
        std::fs::create_dir_all(&out).unwrap();
        std::fs::create_dir_all(d.join("elsewhere")).unwrap();
        symlink(d.join("elsewhere"), out.join("stages")).unwrap();
        let args = ["run", "line.toml", "--out", out.to_str().unwrap(), "-q"];
        assert_refused(&run_in(d, &args), &args, &["stages", "symbolic link"]);
        assert_eq!(std::fs::read_dir(d.join("elsewhere")).unwrap().count(), 0, "written outside the run");
    }

    /// Two runs of the line problem (same data) to compare.
    fn two_runs(d: &Path) {
        copy_data("line.toml", d);
        copy_data("line.csv", d);
        assert_ok(&run_in(d, &["run", "line.toml", "--out", "a", "-q"]));
        assert_ok(&run_in(d, &["run", "line.toml", "--out", "b", "-q", "--seed", "4"]));
    }

    #[test]
    fn compare_json_writes_through_links_fifos_and_stdout() {
        let dir = tempdir();
        let d = dir.path();
        two_runs(d);
        let compare = |json: &str| run_in(d, &["compare", "a", "b", "--json", json]);
        assert_ok(&compare("plain.json"));
        let want = std::fs::read(d.join("plain.json")).unwrap();
        assert!(read_json(&d.join("plain.json"))["comparison"].is_object());

        // A regular file: replaced.
        std::fs::write(d.join("old.json"), PRECIOUS).unwrap();
        assert_ok(&compare("old.json"));
        assert_eq!(std::fs::read(d.join("old.json")).unwrap(), want);

        // A link: its target written, the link kept.
        std::fs::write(d.join("target.json"), PRECIOUS).unwrap();
        symlink(d.join("target.json"), d.join("link.json")).unwrap();
        assert_ok(&compare("link.json"));
        assert!(is_link(&d.join("link.json")), "the link was replaced");
        assert_eq!(std::fs::read(d.join("target.json")).unwrap(), want);

        // A FIFO: written to, still a FIFO.
        let fifo = d.join("fifo");
        mkfifo(&fifo);
        let reader = fifo_reader(&fifo);
        assert_ok(&compare("fifo"));
        assert!(std::fs::symlink_metadata(&fifo).unwrap().file_type().is_fifo(), "the FIFO was replaced");
        assert_eq!(drain(reader), want);

        // `-`: standard output, after the table; no file named `-`.
        let o = compare("-");
        assert_ok(&o);
        assert!(stdout(&o).ends_with(std::str::from_utf8(&want).unwrap()), "{}", stdout(&o));
        assert!(!d.join("-").exists(), "a file named `-`");
    }

    #[test]
    fn synth_out_writes_through_links_and_fifos_like_compare() {
        let dir = tempdir();
        let d = dir.path();
        line_with_nominal(d);
        let synth = |out: &str, force: bool| {
            let mut args = vec!["synth", "line.toml", "--noise", "0.1", "--seed", "2", "-q", "--out", out];
            if force {
                args.push("--force");
            }
            run_in(d, &args)
        };
        assert_ok(&synth("want.json", false));
        let want = std::fs::read(d.join("want.json")).unwrap();

        std::fs::write(d.join("target.json"), PRECIOUS).unwrap();
        symlink(d.join("target.json"), d.join("link.json")).unwrap();
        assert_ok(&synth("link.json", true));
        assert!(is_link(&d.join("link.json")), "the link was replaced");
        assert_eq!(std::fs::read(d.join("target.json")).unwrap(), want);

        let fifo = d.join("fifo");
        mkfifo(&fifo);
        let reader = fifo_reader(&fifo);
        assert_ok(&synth("fifo", false));
        assert!(std::fs::symlink_metadata(&fifo).unwrap().file_type().is_fifo(), "the FIFO was replaced");
        assert_eq!(drain(reader), want);

        let o = synth("-", false);
        assert_ok(&o);
        assert_eq!(o.stdout, want);
        assert!(!d.join("-").exists(), "a file named `-`");
    }
}

/// `tests/data/line.toml` with nominal values (for `synth`), in `d`.
fn line_with_nominal(d: &Path) {
    let text = std::fs::read_to_string(data("line.toml")).unwrap();
    std::fs::write(d.join("line.toml"), text.replace("[noise]", "nominal = [1.0, 2.0]\n\n[noise]")).unwrap();
}

#[test]
fn synth_refuses_to_overwrite_an_existing_file_without_force() {
    let dir = tempdir();
    let d = dir.path();
    line_with_nominal(d);
    // Without --out: the configuration's [data] file, here an unrelated file.
    std::fs::write(d.join("line.csv"), PRECIOUS).unwrap();
    let args = ["synth", "line.toml", "--noise", "0.1", "-q"];
    assert_refused(&run_in(d, &args), &args, &["line.csv", "exists", "--force"]);
    assert_eq!(std::fs::read(d.join("line.csv")).unwrap(), PRECIOUS);
    assert_ok(&run_in(d, &["synth", "line.toml", "--noise", "0.1", "-q", "--force"]));
    assert!(pisces_core::Dataset::read(&d.join("line.csv")).is_ok());

    // With --out: the same rule.
    std::fs::write(d.join("x.json"), PRECIOUS).unwrap();
    let args = ["synth", "line.toml", "--noise", "0.1", "-q", "--out", "x.json"];
    assert_refused(&run_in(d, &args), &args, &["x.json", "exists", "--force"]);
    assert_eq!(std::fs::read(d.join("x.json")).unwrap(), PRECIOUS);
    assert_ok(&run_in(d, &["synth", "line.toml", "--noise", "0.1", "-q", "--out", "x.json", "--force"]));
    assert!(pisces_core::Dataset::read(&d.join("x.json")).is_ok());
    // A new name needs no --force.
    assert_ok(&run_in(d, &["synth", "line.toml", "--noise", "0.1", "-q", "--out", "new/y.json"]));
}
