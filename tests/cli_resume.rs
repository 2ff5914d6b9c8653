//! Checkpoint and resume of `pisces run`: a run killed with SIGKILL during a stage and
//! resumed gives the same files as an uninterrupted run; a changed configuration or data
//! set, and a damaged checkpoint, are refused with exit code 2; an earlier run is not
//! overwritten without --force.

mod cli_common;
use cli_common::*;
use std::path::Path;
use std::time::{Duration, Instant};

#[test]
fn killed_run_resumes_to_identical_files() {
    let dir = tempdir();
    let d = dir.path();
    write_slow_problem(d, 12_000);
    kill_and_resume(d, "slow.toml");
}

/// Metropolis keeps its draws in the step log (`checkpoint.steps`), which the checkpoint
/// references by length: a killed run resumes to the same files, checkpoint and log included.
#[test]
fn killed_metropolis_run_resumes_to_identical_files() {
    let dir = tempdir();
    let d = dir.path();
    write_slow_problem(d, 12_000);
    let cfg = std::fs::read_to_string(d.join("slow.toml")).unwrap();
    let cfg = cfg.replace(
        "[sampler]\ntype = \"tmcmc\"\nsamples = 300\n",
        "[sampler]\ntype = \"metropolis\"\nchains = 2\niterations = 6000\nburn_in = 1000\nthin = 3\nblock = 250\n",
    );
    assert!(cfg.contains("metropolis"));
    std::fs::write(d.join("metro.toml"), cfg).unwrap();
    kill_and_resume(d, "metro.toml");
    for f in ["checkpoint.bin", "checkpoint.steps"] {
        assert!(
            std::fs::read(d.join("ref").join(f)).unwrap() == std::fs::read(d.join("cut").join(f)).unwrap(),
            "{f} differs"
        );
    }
}

/// A run killed in the middle of a stage, with that stage's finished evaluations in its run
/// journal (`checkpoint.runs`; the model is slow enough at one thread, about 0.3 ms a run, to
/// be journaled), resumes from the journal to the same files as an uninterrupted run and
/// leaves no journal behind. (That the resumed step runs none of them again is checked in
/// samplers/tests/driver.rs, where the model's own runs can be counted.)
#[test]
fn run_killed_mid_stage_resumes_from_its_journal_to_identical_files() {
    let dir = tempdir();
    let d = dir.path();
    write_slow_problem(d, 100_000);
    let cfg = std::fs::read_to_string(d.join("slow.toml")).unwrap().replace("samples = 300", "samples = 100");
    std::fs::write(d.join("slow.toml"), cfg).unwrap();
    let args = |out: &'static str| ["run", "slow.toml", "--out", out, "--threads", "1", "-q"];
    assert_ok(&run_in(d, &args("ref")));
    let mut child = spawn_in(d, &args("cut"));
    // Wait for stage 1's files and for records in the journal (its header is 8 + 16 + 64
    // bytes, a record of a 3-parameter point 57), then kill the run in the middle of a stage.
    kill_in_step_and_resume(
        d,
        &mut child,
        "stages/stage_001.csv",
        88 + 5 * 57,
        &["run", "slow.toml", "--out", "cut", "--resume"],
        "the run ended before its journal held a stage's runs",
    );
}

/// A run killed in its first step, before any checkpoint, has its time in timing.json
/// (written at the step's first finished evaluation); resumed from its run journal, the next
/// invocation continues that work, so the record keeps both invocations and adds them up.
#[test]
fn a_run_killed_before_its_first_checkpoint_keeps_its_time() {
    let dir = tempdir();
    let d = dir.path();
    // About 1 ms a run at one thread: the 4000 prior samples take seconds.
    write_slow_problem(d, 300_000);
    let cfg = std::fs::read_to_string(d.join("slow.toml")).unwrap().replace("samples = 300", "samples = 4000");
    std::fs::write(d.join("slow.toml"), cfg).unwrap();
    let args: &[&str] = &["run", "slow.toml", "--out", "cut", "--threads", "1", "-q", "--resume"];
    let journal = d.join("cut/checkpoint.runs");
    let timing = d.join("cut/timing.json");
    let size = |p: &Path| std::fs::metadata(p).map(|m| m.len()).unwrap_or(0);
    let deadline = Instant::now() + Duration::from_secs(300);

    let mut child = spawn_in(d, args);
    wait_until(
        &mut child,
        deadline,
        || timing.exists() && size(&journal) > 88 + 5 * 57,
        "the run ended before its first step had journaled runs",
        "no timing record or journal records appeared",
    );
    child.kill().unwrap(); // SIGKILL
    assert!(!child.wait().unwrap().success());
    assert!(!d.join("cut/checkpoint.bin").exists(), "killed after its first checkpoint");
    let first = recorded_invocations(&timing).expect("a timing record");
    assert_eq!(first.len(), 1);
    assert_eq!(first[0]["steps_run"], 0);

    // Resumed: its first finished evaluation (from the journal) rewrites the record.
    let mut child = spawn_in(d, args);
    wait_until(
        &mut child,
        deadline,
        || recorded_invocations(&timing).is_some_and(|i| i.len() == 2),
        "the resumed run ended without recording two invocations",
        "the resumed run's record did not appear",
    );
    child.kill().unwrap();
    let _ = child.wait();
    let t = read_json(&timing);
    let inv = t["invocations"].as_array().unwrap();
    assert_eq!(inv[0]["started_unix_seconds"], first[0]["started_unix_seconds"], "{t}");
    assert!(inv[0]["seconds"].as_f64().unwrap() > 0.0, "{t}");
    let total: f64 = inv.iter().map(|i| i["seconds"].as_f64().unwrap()).sum();
    assert!((t["total_seconds"].as_f64().unwrap() - total).abs() < 1e-9, "{t}");
}

/// Run `cfg` into `ref`; run it again into `cut`, SIGKILL it after its first checkpointed
/// step, resume it, and compare the two run directories.
fn kill_and_resume(d: &Path, cfg: &str) {
    let t0 = Instant::now();
    assert_ok(&run_in(d, &["run", cfg, "--out", "ref", "-q"]));
    let reference_time = t0.elapsed();
    let ref_stages = stage_files(&d.join("ref"));
    assert!(ref_stages >= 4, "the problem is too easy for this test: {ref_stages} stages");

    let mut child = spawn_in(d, &["run", cfg, "--out", "cut", "-q"]);
    // Wait for the first stage's files (its stage file and, written after it, the timing
    // record of a finished step: the record is also written before, at the step's first
    // finished evaluation), then kill the run during the next stage.
    let deadline = Instant::now() + reference_time * 10 + Duration::from_secs(30);
    let first = ["cut/checkpoint.bin", "cut/stages/stage_001.csv"];
    let a_step_recorded = || {
        recorded_invocations(&d.join("cut/timing.json"))
            .and_then(|i| i.first()?["steps_run"].as_u64())
            .is_some_and(|n| n >= 1)
    };
    wait_until(
        &mut child,
        deadline,
        || first.iter().all(|f| d.join(f).exists()) && a_step_recorded(),
        "the run ended before its first stage was checkpointed",
        "no checkpoint appeared",
    );
    assert!(child.try_wait().unwrap().is_none(), "the run had finished before it could be killed");
    child.kill().unwrap(); // SIGKILL
    let status = child.wait().unwrap();
    assert!(!status.success());
    assert!(!d.join("cut/summary.json").exists(), "the killed run wrote a summary");
    assert!(!d.join("cut/samples.csv").exists(), "the killed run wrote samples.csv");
    let cut_stages = stage_files(&d.join("cut"));
    assert!(cut_stages < ref_stages, "killed after {cut_stages} of {ref_stages} stages");

    let o = run_in(d, &["run", cfg, "--out", "cut", "--resume"]);
    assert_ok(&o);
    assert!(stderr(&o).contains("resumed from the checkpoint"), "{}", stderr(&o));
    assert_same_results(&d.join("ref"), &d.join("cut"));
    for run in ["ref", "cut"] {
        assert!(!d.join(run).join("checkpoint.runs").exists(), "a finished run leaves no run journal");
    }

    // timing.json keeps the killed invocation's time (written after every step) beside the
    // resumed one's, and adds them up; their steps make up the whole run (and at most one
    // more, below).
    let t: serde_json::Value = serde_json::from_slice(&std::fs::read(d.join("cut/timing.json")).unwrap()).unwrap();
    let inv = t["invocations"].as_array().unwrap();
    assert_eq!(inv.len(), 2, "{t}");
    let steps: u64 = inv.iter().map(|i| i["steps_run"].as_u64().unwrap()).sum();
    assert!(inv[0]["steps_run"].as_u64().unwrap() >= 1, "{t}");
    // The killed invocation may have recorded a step whose checkpoint it did not live to
    // write (timing.json is written just before the checkpoint); the resumed run redoes it.
    assert!(steps as usize == ref_stages || steps as usize == ref_stages + 1, "{ref_stages} stages: {t}");
    let total: f64 = inv.iter().map(|i| i["seconds"].as_f64().unwrap()).sum();
    assert!((t["total_seconds"].as_f64().unwrap() - total).abs() < 1e-9, "{t}");
    assert!(inv[0]["seconds"].as_f64().unwrap() > 0.0, "{t}");
}

/// The invocations in a timing record (`None` while there is none).
fn recorded_invocations(timing: &Path) -> Option<Vec<serde_json::Value>> {
    let t: serde_json::Value = serde_json::from_slice(&std::fs::read(timing).ok()?).ok()?;
    t["invocations"].as_array().cloned()
}

/// The number of stage files (`stages/stage_*.csv`; the directory also holds their checksums).
fn stage_files(run: &Path) -> usize {
    std::fs::read_dir(run.join("stages"))
        .unwrap()
        .filter(|e| e.as_ref().unwrap().file_name().to_string_lossy().starts_with("stage_"))
        .count()
}

fn line_run(d: &Path) {
    copy_data("line.toml", d);
    copy_data("line.csv", d);
    assert_ok(&run_in(d, &["run", "line.toml", "--out", "r", "-q"]));
}

fn snapshot(d: &Path) -> Vec<(String, Vec<u8>)> {
    let mut v: Vec<(String, Vec<u8>)> =
        result_files(d).into_iter().map(|f| (f.display().to_string(), std::fs::read(d.join(&f)).unwrap())).collect();
    v.push(("checkpoint.bin".into(), std::fs::read(d.join("checkpoint.bin")).unwrap()));
    v
}

/// Expect exit code 2 with every needle in the message, and `r` untouched.
fn expect_refused(d: &Path, args: &[&str], needles: &[&str]) {
    let before = snapshot(&d.join("r"));
    assert_refused(&run_in(d, args), args, needles);
    assert!(before == snapshot(&d.join("r")), "{args:?}: the run directory changed");
}

#[test]
fn resume_refuses_changed_configuration_or_data() {
    let dir = tempdir();
    let d = dir.path();
    line_run(d);
    expect_refused(
        d,
        &["run", "line.toml", "--out", "r", "--resume", "--set", "sampler.samples=300"],
        &["checkpoint", "different configuration"],
    );
    expect_refused(d, &["run", "line.toml", "--out", "r", "--resume", "--seed", "4"], &["different configuration"]);
    let data = std::fs::read_to_string(d.join("line.csv")).unwrap();
    std::fs::write(d.join("line.csv"), data.replace("0.43", "0.44")).unwrap();
    expect_refused(d, &["run", "line.toml", "--out", "r", "--resume"], &["different configuration or data"]);
    std::fs::write(d.join("line.csv"), data).unwrap();
    // Unchanged: resuming a finished run rewrites the same files, and leaves the record of
    // what the run cost (timing.json: its invocations and steps) as it was.
    let before = snapshot(&d.join("r"));
    let timing = std::fs::read(d.join("r/timing.json")).unwrap();
    assert_ok(&run_in(d, &["run", "line.toml", "--out", "r", "--resume", "-q"]));
    assert!(before == snapshot(&d.join("r")));
    assert!(timing == std::fs::read(d.join("r/timing.json")).unwrap(), "a re-summarise rewrote timing.json");
}

#[test]
fn damaged_checkpoints_are_reported() {
    let dir = tempdir();
    let d = dir.path();
    line_run(d);
    let cp = d.join("r/checkpoint.bin");
    let good = std::fs::read(&cp).unwrap();
    std::fs::write(&cp, &good[..good.len() / 2]).unwrap();
    expect_refused(d, &["run", "line.toml", "--out", "r", "--resume"], &["r/checkpoint.bin", "truncated"]);
    std::fs::write(&cp, &good[..5]).unwrap();
    expect_refused(d, &["run", "line.toml", "--out", "r", "--resume"], &["r/checkpoint.bin", "truncated"]);
    let mut flipped = good.clone();
    let n = flipped.len();
    flipped[n - 10] ^= 0xff;
    std::fs::write(&cp, &flipped).unwrap();
    expect_refused(d, &["run", "line.toml", "--out", "r", "--resume"], &["r/checkpoint.bin", "corrupt"]);
    std::fs::write(&cp, b"this is not a checkpoint at all, but long enough to have a header.....").unwrap();
    expect_refused(
        d,
        &["run", "line.toml", "--out", "r", "--resume"],
        &["r/checkpoint.bin", "not a Pisces checkpoint"],
    );
    // The step log the checkpoint refers to: changed, or missing.
    std::fs::write(&cp, &good).unwrap();
    let log = d.join("r/checkpoint.steps");
    let steps = std::fs::read(&log).unwrap();
    let mut changed = steps.clone();
    changed[30] ^= 1; // in the first record's payload
    std::fs::write(&log, &changed).unwrap();
    expect_refused(d, &["run", "line.toml", "--out", "r", "--resume"], &["r/checkpoint.steps", "checksum"]);
    std::fs::remove_file(&log).unwrap();
    expect_refused(d, &["run", "line.toml", "--out", "r", "--resume"], &["r/checkpoint.steps", "cannot read"]);
}

#[test]
fn earlier_runs_are_not_overwritten_without_force() {
    let dir = tempdir();
    let d = dir.path();
    line_run(d);
    expect_refused(d, &["run", "line.toml", "--out", "r"], &["already holds a run", "--resume", "--force"]);
    expect_refused(d, &["run", "line.toml", "--out", "r", "--seed", "9"], &["--resume", "--force"]);
    // --force starts over: same seed, same files.
    let before = snapshot(&d.join("r"));
    std::fs::write(d.join("r/stages/stage_999.csv"), "left over").unwrap();
    std::fs::write(d.join("r/notes.txt"), "mine").unwrap();
    assert_ok(&run_in(d, &["run", "line.toml", "--out", "r", "--force", "-q"]));
    assert!(!d.join("r/stages/stage_999.csv").exists(), "--force left an old stage file");
    assert!(d.join("r/notes.txt").exists(), "--force removed a file that is not Pisces's");
    assert!(before == snapshot(&d.join("r")));
    // A different seed with --force gives different samples.
    assert_ok(&run_in(d, &["run", "line.toml", "--out", "r", "--force", "-q", "--seed", "9"]));
    assert!(before != snapshot(&d.join("r")));
}

/// A committed run directory holds its checkpoint and step log in the version-1 layout
/// (`PSCKPT01`, `PSSTEP01`; pisces_core::framed): results/plain/e1_01 (plain TMCMC on the
/// swimmer, finished) resumes with this binary, re-summarised from the checkpoint to the
/// committed summary.json, samples.csv and stage files bit for bit, neither checkpoint
/// file rewritten (as `results/run.sh` re-summarises it).
#[test]
fn a_committed_version_one_run_directory_resumes() {
    let committed = root().join("results/plain/e1_01");
    assert_eq!(&std::fs::read(committed.join("checkpoint.bin")).unwrap()[..8], b"PSCKPT01");
    assert_eq!(&std::fs::read(committed.join("checkpoint.steps")).unwrap()[..8], b"PSSTEP01");
    // At the committed directory's depth below the repository: config.toml's `base_dir` is
    // relative to it, and the fingerprint covers the text. The configuration beside the
    // run directory, since a run never reads a file it writes.
    let scratch = root().join("target").join(format!("resume-v1-{}", std::process::id()));
    let (run, cfg) = (scratch.join("e1_01"), scratch.join("cfg"));
    std::fs::create_dir_all(run.join("stages")).unwrap();
    std::fs::create_dir_all(&cfg).unwrap();
    let mut files = vec![];
    for sub in ["", "stages"] {
        for e in std::fs::read_dir(committed.join(sub)).unwrap() {
            let p = e.unwrap().path();
            // The lock is never committed; one left by a local run is rewritten by the next.
            if p.is_file() && p.file_name() != Some(std::ffi::OsStr::new(".pisces.lock")) {
                let rel = Path::new(sub).join(p.file_name().unwrap());
                std::fs::copy(&p, run.join(&rel)).unwrap();
                files.push(rel);
            }
        }
    }
    std::fs::copy(committed.join("config.toml"), cfg.join("e1_01.toml")).unwrap();
    let o = run_in(&scratch, &["run", "cfg/e1_01.toml", "--out", "e1_01", "--resume", "-q"]);
    assert_ok(&o);
    for rel in &files {
        assert!(
            std::fs::read(committed.join(rel)).unwrap() == std::fs::read(run.join(rel)).unwrap(),
            "{} changed",
            rel.display()
        );
    }
    assert!(files.iter().any(|f| f.ends_with("checkpoint.steps")) && files.len() > 8);
    std::fs::remove_dir_all(&scratch).unwrap();
}
