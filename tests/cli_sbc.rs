//! `pisces sbc` end to end: a small SBC writes its table and files; a partial SBC resumed
//! to more replicates, one with a deleted replicate, one killed inside a replicate and one
//! run on another thread count give byte-identical files; bad input is refused with exit
//! code 2, leaving an existing SBC untouched.

mod cli_common;
use cli_common::*;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// The files of an SBC directory that must be reproducible, relative to it, sorted.
fn sbc_files(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> =
        ["config.toml", "sbc.json", "ranks.csv", "calibration.json", "rank_histograms.png", "rank_histograms.svg"]
            .iter()
            .map(PathBuf::from)
            .collect();
    let mut reps: Vec<PathBuf> = std::fs::read_dir(dir.join("replicates"))
        .expect("a replicates directory")
        .map(|e| PathBuf::from("replicates").join(e.unwrap().file_name()))
        .collect();
    reps.sort();
    v.extend(reps);
    v
}

fn assert_same_sbc(a: &Path, b: &Path) {
    let (fa, fb) = (sbc_files(a), sbc_files(b));
    assert_eq!(fa, fb, "different file sets in {} and {}", a.display(), b.display());
    for f in &fa {
        let x = std::fs::read(a.join(f)).unwrap();
        let y = std::fs::read(b.join(f)).unwrap();
        assert!(x == y, "{} differs between {} and {}", f.display(), a.display(), b.display());
    }
}

#[test]
fn sbc_writes_results_and_resumes_to_identical_files() {
    let dir = tempdir();
    let d = dir.path();
    write_sbc_toy(d);
    let o = run_in(d, &["sbc", "lg.toml", "--replicates", "30", "--out", "full"]);
    assert_ok(&o);
    let table = stdout(&o);
    for needle in ["p-value", "90% cover", "\na ", "\nb ", "\nsigma ", "failed replicates: 0"] {
        assert!(table.contains(needle), "no `{needle}` in:\n{table}");
    }
    assert!(stderr(&o).contains("replicate"), "no progress on stderr: {}", stderr(&o));
    let ranks = std::fs::read_to_string(d.join("full/ranks.csv")).unwrap();
    assert_eq!(ranks.lines().count(), 1 + 30 * 3);
    assert!(ranks.starts_with("replicate,parameter,truth,rank,fraction_below,posterior_mean,posterior_sd\n"));
    let cal = read_json(&d.join("full/calibration.json"));
    assert_eq!(cal["calibration"]["replicates"], 30);
    assert_eq!(cal["calibration"]["parameters"].as_array().unwrap().len(), 3);
    let hist: u64 =
        cal["calibration"]["parameters"][0]["histogram"].as_array().unwrap().iter().map(|h| h.as_u64().unwrap()).sum();
    assert_eq!(hist, 30);
    assert!(std::fs::read_dir(d.join("full/partial")).unwrap().next().is_none(), "checkpoints left behind");

    // 12 replicates on one thread, then resumed to 30 on two.
    assert_ok(&run_in(d, &["-j", "1", "sbc", "lg.toml", "-r", "12", "--out", "part", "-q"]));
    let o = run_in(d, &["-j", "2", "sbc", "lg.toml", "-r", "30", "--out", "part", "--resume"]);
    assert_ok(&o);
    assert!(stderr(&o).contains("12 done before"), "{}", stderr(&o));
    assert_same_sbc(&d.join("full"), &d.join("part"));
    let timing = read_json(&d.join("part/timing.json"));
    let runs: Vec<u64> =
        timing["invocations"].as_array().unwrap().iter().map(|i| i["replicates_run"].as_u64().unwrap()).collect();
    assert_eq!(runs, vec![12, 18], "timing.json keeps both invocations: {timing}");
    // A lost replicate file is run again.
    std::fs::remove_file(d.join("part/replicates/rep_000004.json")).unwrap();
    assert_ok(&run_in(d, &["sbc", "lg.toml", "-r", "30", "--out", "part", "--resume", "-q"]));
    assert_same_sbc(&d.join("full"), &d.join("part"));
}

#[test]
fn killed_sbc_resumes_inside_a_replicate() {
    let dir = tempdir();
    let d = dir.path();
    write_slow_problem(d, 8_000); // replicates slow enough to be killed inside one
    let args = |out: &'static str| vec!["-j", "1", "sbc", "slow.toml", "-r", "2", "--draws", "49", "--out", out, "-q"];
    let t0 = Instant::now();
    assert_ok(&run_in(d, &args("ref")));
    let reference_time = t0.elapsed();

    let mut child = spawn_in(d, &args("cut"));
    // Wait until a replicate has checkpointed a step, then kill the SBC inside it.
    let deadline = Instant::now() + reference_time * 10 + Duration::from_secs(30);
    let cp = d.join("cut/partial/rep_000000/checkpoint.bin");
    wait_until(
        &mut child,
        deadline,
        || cp.exists() && std::fs::metadata(&cp).map(|m| m.len() > 0).unwrap_or(false),
        "the SBC ended before its first replicate checkpointed",
        "no checkpoint appeared",
    );
    assert!(child.try_wait().unwrap().is_none(), "the SBC had finished before it could be killed");
    child.kill().unwrap(); // SIGKILL
    assert!(!child.wait().unwrap().success());
    assert!(!d.join("cut/calibration.json").exists(), "the killed SBC wrote its calibration");

    let mut resume = args("cut");
    resume.push("--resume");
    assert_ok(&run_in(d, &resume));
    assert_same_sbc(&d.join("ref"), &d.join("cut"));
}

/// Expect exit code 2 with every needle in the message and `dir` (if given) unchanged.
fn expect_refused(d: &Path, args: &[&str], needles: &[&str], untouched: Option<&Path>) {
    let snapshot = |p: &Path| -> Vec<(PathBuf, Vec<u8>)> {
        sbc_files(p).into_iter().map(|f| (f.clone(), std::fs::read(p.join(&f)).unwrap())).collect()
    };
    let before = untouched.map(snapshot);
    assert_refused(&run_in(d, args), args, needles);
    if let (Some(p), Some(b)) = (untouched, before) {
        assert!(b == snapshot(p), "{args:?}: {} changed", p.display());
    }
}

#[test]
fn sbc_refuses_bad_input() {
    let dir = tempdir();
    let d = dir.path();
    write_sbc_toy(d);
    expect_refused(d, &["sbc", "lg.toml", "-r", "0", "--out", "x"], &["--replicates", "0"], None);
    expect_refused(d, &["sbc", "lg.toml", "-r", "5", "--bins", "7", "--out", "x"], &["--bins", "divide", "100"], None);
    expect_refused(
        d,
        &["sbc", "lg.toml", "-r", "5", "--draws", "301", "--out", "x"],
        &["--draws", "300 samples"],
        None,
    );
    expect_refused(
        d,
        &[
            "sbc",
            "lg.toml",
            "-r",
            "5",
            "--out",
            "x",
            "--set",
            "prior.sigma={ type = \"gamma\", shape = 1e-300, rate = 1 }",
        ],
        &["prior of `sigma`", "cannot be sampled"],
        None,
    );
    let banana = root().join("examples/toy/banana.toml");
    expect_refused(d, &["sbc", banana.to_str().unwrap(), "-r", "5", "--out", "x"], &["[target]", "[model]"], None);
    expect_refused(d, &["sbc", "lg.toml", "-r", "5", "--out", "x", "--set", "sampler.samples=1"], &["samples"], None);
    assert!(!d.join("x").exists(), "a refused SBC left files");

    assert_ok(&run_in(d, &["sbc", "lg.toml", "-r", "4", "--out", "s", "-q"]));
    let s = d.join("s");
    expect_refused(d, &["sbc", "lg.toml", "-r", "4", "--out", "s"], &["already holds an SBC", "--resume"], Some(&s));
    expect_refused(
        d,
        &["sbc", "lg.toml", "-r", "4", "--out", "s", "--resume", "--seed", "5"],
        &["another configuration", "seed"],
        Some(&s),
    );
    expect_refused(
        d,
        &["sbc", "lg.toml", "-r", "4", "--out", "s", "--resume", "--set", "sampler.samples=200"],
        &["another configuration"],
        Some(&s),
    );
    std::fs::write(d.join("s/replicates/rep_000001.json"), "{ not json").unwrap();
    expect_refused(d, &["sbc", "lg.toml", "-r", "4", "--out", "s", "--resume"], &["rep_000001.json", "damaged"], None);
    // A `pisces run` directory is not an SBC directory.
    assert_ok(&run_in(d, &["run", "lg.toml", "--out", "r", "-q"]));
    expect_refused(d, &["sbc", "lg.toml", "-r", "4", "--out", "r", "--resume"], &["not an SBC directory"], None);
}
