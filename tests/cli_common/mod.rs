//! Shared helpers of the end-to-end tests of the `pisces` binary (`tests/cli_*.rs`).
#![allow(dead_code)]

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

/// The binary under test.
pub fn pisces() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_pisces"));
    c.env_remove("RAYON_NUM_THREADS");
    c
}

/// Run `pisces ARGS` in `dir`.
pub fn run_in(dir: &Path, args: &[&str]) -> Output {
    pisces().current_dir(dir).args(args).output().expect("the pisces binary runs")
}

/// Start `pisces ARGS` in `dir` in the background, its output discarded (to be killed).
pub fn spawn_in(dir: &Path, args: &[&str]) -> Child {
    pisces().current_dir(dir).args(args).stdout(Stdio::null()).stderr(Stdio::null()).spawn().unwrap()
}

/// Poll (every millisecond) until `ready`; fail with `ended` if `child` exits first, with
/// `late` after `deadline`.
pub fn wait_until(child: &mut Child, deadline: Instant, ready: impl Fn() -> bool, ended: &str, late: &str) {
    while !ready() {
        assert!(child.try_wait().unwrap().is_none(), "{ended}");
        assert!(Instant::now() < deadline, "{late}");
        std::thread::sleep(Duration::from_millis(1));
    }
}

/// The journal test of a resume: wait (at most 300 s) until the `pisces run` `child` into
/// `d`/cut has written `stage` (e.g. `stages/stage_001.csv`) and its run journal holds more
/// than `journal_bytes`, SIGKILL it (`ended`: the message if it finishes first), run
/// `pisces resume_args` in `d`, and check that it resumed from the journal to the files of
/// `d`/ref and left no journal.
pub fn kill_in_step_and_resume(
    d: &Path,
    child: &mut Child,
    stage: &str,
    journal_bytes: u64,
    resume_args: &[&str],
    ended: &str,
) {
    let (cut, journal) = (d.join("cut"), d.join("cut/checkpoint.runs"));
    let deadline = Instant::now() + Duration::from_secs(300);
    let ready = || cut.join(stage).exists() && file_size(&journal) > journal_bytes;
    wait_until(child, deadline, ready, ended, "the run did not get there in 300 s");
    child.kill().unwrap(); // SIGKILL
    assert!(!child.wait().unwrap().success());
    assert!(!cut.join("summary.json").exists(), "the killed run had finished");
    let o = run_in(d, resume_args);
    assert_ok(&o);
    assert!(stderr(&o).contains("the run journal holds"), "{}", stderr(&o));
    assert_same_results(&d.join("ref"), &cut);
    assert!(!journal.exists(), "a finished run leaves no run journal");
}

/// The size of a file in bytes (0 while it does not exist).
pub fn file_size(p: &Path) -> u64 {
    std::fs::metadata(p).map(|m| m.len()).unwrap_or(0)
}

pub fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Assert a successful exit, showing stderr otherwise.
pub fn assert_ok(o: &Output) {
    assert!(o.status.success(), "pisces failed ({:?}):\n{}\n{}", o.status.code(), stdout(o), stderr(o));
}

/// Expect exit code 2 (a configuration or input problem), no panic, and every needle in
/// the message.
pub fn assert_refused(o: &Output, args: &[&str], needles: &[&str]) {
    let err = stderr(o);
    assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
    assert!(!err.contains("panicked"), "{err}");
    for n in needles {
        assert!(err.contains(n), "{args:?}: no `{n}` in: {err}");
    }
}

/// The repository root.
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// `tests/data/NAME`.
pub fn data(name: &str) -> PathBuf {
    root().join("tests").join("data").join(name)
}

/// A fresh temporary directory.
pub fn tempdir() -> tempfile::TempDir {
    tempfile::Builder::new().prefix("pisces-cli-").tempdir().expect("a temporary directory")
}

/// Copy `tests/data/NAME` into `dir`.
pub fn copy_data(name: &str, dir: &Path) -> PathBuf {
    let to = dir.join(name);
    std::fs::copy(data(name), &to).expect("copy a fixture");
    to
}

/// The files a run directory holds that must be reproducible (all but timing.json and
/// the checkpoint), relative to it, sorted.
pub fn result_files(dir: &Path) -> Vec<PathBuf> {
    let mut v = vec![PathBuf::from("config.toml"), PathBuf::from("samples.csv"), PathBuf::from("summary.json")];
    let mut stages: Vec<PathBuf> = std::fs::read_dir(dir.join("stages"))
        .expect("a stages directory")
        .map(|e| PathBuf::from("stages").join(e.unwrap().file_name()))
        .collect();
    stages.sort();
    assert!(!stages.is_empty(), "no stage files in {}", dir.display());
    v.extend(stages);
    v
}

/// Assert that two run directories hold byte-identical results.
pub fn assert_same_results(a: &Path, b: &Path) {
    let fa = result_files(a);
    let fb = result_files(b);
    assert_eq!(fa, fb, "different file sets in {} and {}", a.display(), b.display());
    for f in &fa {
        let x = std::fs::read(a.join(f)).unwrap();
        let y = std::fs::read(b.join(f)).unwrap();
        assert!(x == y, "{} differs between {} and {}", f.display(), a.display(), b.display());
    }
}

/// Read a CSV written by `pisces run`: header and rows of numbers.
pub fn read_csv(path: &Path) -> (Vec<String>, Vec<Vec<f64>>) {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut lines = text.lines();
    let header = lines.next().unwrap().split(',').map(str::to_string).collect();
    let rows = lines.map(|l| l.split(',').map(|v| v.parse::<f64>().unwrap()).collect()).collect();
    (header, rows)
}

/// Parse a JSON file.
pub fn read_json(path: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap()
}

/// Compile a C plug-in (relative to the repository root) into `dir/lib{name}.so`.
pub fn cc(dir: &Path, src: &str, name: &str, defines: &[&str]) -> PathBuf {
    let flags: Vec<String> = defines.iter().map(|d| format!("-D{d}")).collect();
    cc_with(dir, src, name, &flags)
}

/// [`cc`] with compiler flags of one's own (`-DNAME`, `-ffp-contract=off`).
pub fn cc_with(dir: &Path, src: &str, name: &str, flags: &[String]) -> PathBuf {
    let out = dir.join(format!("lib{name}.so"));
    let mut c = Command::new("cc");
    c.args(["-O2", "-shared", "-fPIC", "-I"]).arg(root().join("include")).arg(root().join(src)).args(flags);
    let o = c.arg("-o").arg(&out).arg("-lm").output().expect("the system C compiler `cc` runs");
    assert!(o.status.success(), "cc failed: {}", String::from_utf8_lossy(&o.stderr));
    out
}

/// `tests/data/line.toml` with `edits` (from, to) applied once each, written with its data
/// (`line.csv`) as `dir/NAME.toml`; returns the file name.
pub fn line_variant(dir: &Path, name: &str, edits: &[(&str, &str)]) -> String {
    if !dir.join("line.csv").exists() {
        copy_data("line.csv", dir);
    }
    let mut text = std::fs::read_to_string(data("line.toml")).unwrap();
    for (from, to) in edits {
        assert!(text.contains(from), "fixture has no `{from}`");
        text = text.replacen(from, to, 1);
    }
    let file = format!("{name}.toml");
    std::fs::write(dir.join(&file), text).unwrap();
    file
}

/// The linear-Gaussian toy (examples/toy) with σ estimated and 300 samples, in `dir` as
/// `lg.toml`: a small problem for `pisces sbc`.
pub fn write_sbc_toy(dir: &Path) {
    let toy = root().join("examples/toy");
    std::fs::copy(toy.join("linear_gaussian_2d.json"), dir.join("linear_gaussian_2d.json")).unwrap();
    let cfg = std::fs::read_to_string(toy.join("linear_gaussian_2d.toml")).unwrap();
    let cfg = cfg.replace("type = \"gaussian_known\"\nsigma = 0.5", "type = \"gaussian\"");
    let cfg = cfg.replace("samples = 2000", "samples = 300");
    std::fs::write(dir.join("lg.toml"), cfg + "\n[prior.sigma]\ntype = \"uniform\"\nlow = 0.2\nhigh = 1.0\n").unwrap();
}

/// The `[model]` table of the test program that misbehaves on purpose, chosen by its
/// parameters (models/tests/programs/misbehave.py; the model of tests/data/line.toml).
pub fn misbehave_model() -> String {
    let script = root().join("models/tests/programs/misbehave.py");
    format!(
        "[model]\ntype = \"program\"\ncommand = [\"python3\", \"{}\"]\nnames = [\"a\", \"b\"]\noutputs = 6\ntimeout = 20.0\n",
        script.display()
    )
}

/// `tests/data/line.toml` with its `[model]` table replaced by `model`.
pub fn line_with(model: &str) -> String {
    let text = std::fs::read_to_string(data("line.toml")).unwrap();
    let start = text.find("[model]").unwrap();
    let end = text.find("[noise]").unwrap();
    format!("{}{model}\n{}", &text[..start], &text[end..])
}

/// A linear-Gaussian problem with a large design matrix (so that each TMCMC stage takes
/// a noticeable time), written into `dir` as `slow.toml` + `design.csv` + `data.json`.
pub fn write_slow_problem(dir: &Path, rows: usize) {
    let theta = [0.7, -0.4, 0.2];
    let mut design = String::from("t1,t2,t3\n");
    let mut values = Vec::with_capacity(rows);
    // Deterministic pseudo-random design and noise (a fixed LCG; no RNG crate needed).
    let mut s: u64 = 12345;
    let mut uniform = || {
        s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (s >> 11) as f64 / (1u64 << 53) as f64
    };
    for _ in 0..rows {
        let x = [1.0, 2.0 * uniform() - 1.0, 2.0 * uniform() - 1.0];
        let _ = writeln!(design, "{},{},{}", x[0], x[1], x[2]);
        let noise = (uniform() + uniform() + uniform() - 1.5) * 2.0;
        values.push(x.iter().zip(&theta).map(|(a, b)| a * b).sum::<f64>() + noise);
    }
    std::fs::write(dir.join("design.csv"), design).unwrap();
    let data = serde_json::json!({ "values": values, "channels": vec!["y"; rows] });
    std::fs::write(dir.join("data.json"), data.to_string()).unwrap();
    let mut cfg = String::from(
        "[model]\ntype = \"linear_gaussian\"\ndesign_file = \"design.csv\"\n\n\
         [noise]\ntype = \"gaussian_known\"\nsigma = 1.0\n\n[data]\nfile = \"data.json\"\n\n",
    );
    for n in ["t1", "t2", "t3"] {
        let _ = write!(cfg, "[prior.{n}]\ntype = \"uniform\"\nlow = -2.0\nhigh = 2.0\n\n");
    }
    cfg.push_str("[sampler]\ntype = \"tmcmc\"\nsamples = 300\nseed = 11\n");
    std::fs::write(dir.join("slow.toml"), cfg).unwrap();
}
