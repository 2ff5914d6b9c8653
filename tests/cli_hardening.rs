//! The reproducers of issue 9 (a hostile user's inputs): each asserts the exit code and
//! the message, and that nothing panicked.

mod cli_common;
use cli_common::*;
use std::path::Path;
use std::process::Output;

/// Assert exit code `code`, no panic, and every needle in stderr.
fn expect(o: &Output, code: i32, needles: &[&str]) {
    let err = stderr(o);
    assert_eq!(o.status.code(), Some(code), "expected exit code {code}; stderr:\n{err}\nstdout:\n{}", stdout(o));
    assert!(!err.contains("panicked"), "panic:\n{err}");
    for n in needles {
        assert!(err.contains(n), "the message lacks `{n}`:\n{err}");
    }
}

const FAST: &[&str] = &["--set", "sampler.samples=60"];

fn run_args<'a>(file: &'a str, out: &'a str, extra: &[&'a str]) -> Vec<&'a str> {
    let mut v = vec!["run", file, "--out", out, "-q"];
    v.extend_from_slice(extra);
    v
}

#[cfg(target_os = "linux")]
#[test]
fn d01_unwritable_stdout_is_an_error_not_a_panic() {
    let dir = tempdir();
    let d = dir.path();
    let f = line_variant(d, "line", &[]);
    let full = || std::fs::OpenOptions::new().write(true).open("/dev/full").unwrap();
    let o = pisces().current_dir(d).args(run_args(&f, "a", FAST)).stdout(full()).output().unwrap();
    expect(&o, 1, &["cannot write to standard output"]);
    assert_ok(&run_in(d, &run_args(&f, "b", FAST)));
    let o = pisces().current_dir(d).args(["compare", "b"]).stdout(full()).output().unwrap();
    expect(&o, 1, &["cannot write to standard output"]);
    let o = pisces().current_dir(d).args(["plot", "--table", "b"]).stdout(full()).output().unwrap();
    expect(&o, 1, &["cannot write to standard output"]);
    // Nowhere to write the message either: still the exit code, and no abort.
    let o = pisces().current_dir(d).args(["run", "missing.toml"]).stderr(full()).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn d02_runs_that_cannot_fit_in_memory_are_refused() {
    let dir = tempdir();
    let d = dir.path();
    let f = line_variant(d, "line", &[]);
    let o = run_in(d, &run_args(&f, "a", &["--set", "sampler.samples=4000000000"]));
    expect(&o, 2, &["line.toml", "`samples` = 4000000000", "memory"]);
    assert!(!d.join("a").exists(), "a run directory was left");
    let m =
        line_variant(d, "metro", &[("type = \"tmcmc\"\nsamples = 400", "type = \"metropolis\"\nchains = 1000000000")]);
    let o = run_in(d, &run_args(&m, "b", &[]));
    expect(&o, 2, &["metro.toml", "`chains`", "1000000000", "memory"]);
    assert!(!d.join("b").exists());
}

#[test]
fn d03_every_accepted_seed_works() {
    let dir = tempdir();
    let d = dir.path();
    let f = line_variant(d, "line", &[]);
    let o = run_in(d, &run_args(&f, "a", &["--seed", "9223372036854775808"]));
    expect(&o, 2, &["--seed", "9223372036854775807"]);
    let o = run_in(d, &run_args(&f, "a", &["--set", "sampler.seed=18446744073709551615"]));
    expect(&o, 2, &["sampler.seed", "out of range"]);
    assert!(!d.join("a").exists());
    let mut args = run_args(&f, "a", &["--seed", "9223372036854775807"]);
    args.extend_from_slice(FAST);
    assert_ok(&run_in(d, &args));
    assert_eq!(read_json(&d.join("a/summary.json"))["seed"].as_u64(), Some(i64::MAX as u64));
}

#[test]
fn d04_a_run_directory_in_use_is_refused() {
    let dir = tempdir();
    let d = dir.path();
    let f = line_variant(d, "line", &[]);
    std::fs::create_dir(d.join("busy")).unwrap();
    let lock = std::fs::OpenOptions::new().write(true).create(true).truncate(true).open(d.join("busy/.pisces.lock"));
    let mut lock = lock.unwrap();
    lock.try_lock().unwrap();
    std::io::Write::write_all(&mut lock, b"pid 4242\n").unwrap();
    let o = run_in(d, &run_args(&f, "busy", FAST));
    expect(&o, 2, &["--out busy", "another `pisces run` (pid 4242)"]);
    assert!(!d.join("busy/config.toml").exists(), "the second run wrote into the directory");
    drop(lock);
    assert_ok(&run_in(d, &run_args(&f, "busy", FAST)));
}

#[test]
fn d05_inputs_are_never_overwritten_or_deleted() {
    let dir = tempdir();
    let d = dir.path();
    std::fs::create_dir(d.join("cfg")).unwrap();
    copy_data("line.csv", &d.join("cfg"));
    let text = std::fs::read_to_string(data("line.toml")).unwrap();
    std::fs::write(d.join("cfg/config.toml"), &text).unwrap();
    let o = run_in(d, &run_args("cfg/config.toml", "cfg", FAST));
    expect(&o, 2, &["--out cfg", "config.toml", "which it reads"]);
    assert_eq!(std::fs::read_to_string(d.join("cfg/config.toml")).unwrap(), text);

    // A data file named samples.csv inside the run directory, with --force.
    let f = line_variant(d, "own", &[("file = \"line.csv\"", "file = \"r/samples.csv\"")]);
    std::fs::create_dir(d.join("r")).unwrap();
    std::fs::copy(data("line.csv"), d.join("r/samples.csv")).unwrap();
    let o = run_in(d, &run_args(&f, "r", &["--force", "--set", "sampler.samples=60"]));
    expect(&o, 2, &["samples.csv", "which it reads"]);
    assert!(d.join("r/samples.csv").exists(), "--force deleted the data file");
}

#[test]
fn d06_zero_prior_probabilities_are_refused() {
    let dir = tempdir();
    let d = dir.path();
    let f = line_variant(d, "line", &[]);
    for r in ["a", "b"] {
        assert_ok(&run_in(d, &run_args(&f, r, FAST)));
    }
    let o = run_in(d, &["compare", "a", "b", "--prior-prob", "0,1"]);
    expect(&o, 2, &["--prior-prob", "> 0"]);
    assert!(!stdout(&o).contains("very strong"), "{}", stdout(&o));
    let o = run_in(d, &["compare", "a", "b", "--prior", "a=1"]);
    expect(&o, 2, &["--prior", "leaving nothing"]);
}

#[test]
fn d07_compare_refuses_runs_on_different_data() {
    let dir = tempdir();
    let d = dir.path();
    let f = line_variant(d, "line", &[]);
    let other = std::fs::read_to_string(data("line.csv")).unwrap().replacen("0.12", "0.22", 1);
    std::fs::write(d.join("other.csv"), other).unwrap();
    let g = line_variant(d, "other", &[("line.csv", "other.csv")]);
    assert_ok(&run_in(d, &run_args(&f, "a", FAST)));
    assert_ok(&run_in(d, &run_args(&g, "b", FAST)));
    assert!(read_json(&d.join("a/summary.json"))["data_sha256"].as_str().is_some_and(|s| s.len() == 64));
    let o = run_in(d, &["compare", "a", "b"]);
    expect(&o, 2, &["different data"]);
    assert!(stdout(&o).is_empty());
}

#[test]
fn d08_very_wide_truncated_normal_is_the_uniform_prior() {
    let dir = tempdir();
    let d = dir.path();
    let u = line_variant(d, "uniform", &[]);
    let t = line_variant(
        d,
        "trunc",
        &[(
            "type = \"uniform\"\nlow = -3.0\nhigh = 3.0",
            "type = \"truncated_normal\"\nmean = 0.0\nsd = 1e16\nlow = -3.0\nhigh = 3.0",
        )],
    );
    assert_ok(&run_in(d, &run_args(&u, "u", &[])));
    assert_ok(&run_in(d, &run_args(&t, "t", &[])));
    let (su, st) = (read_json(&d.join("u/summary.json")), read_json(&d.join("t/summary.json")));
    let z = |s: &serde_json::Value| s["log_evidence"]["tmcmc"]["value"].as_f64().unwrap();
    assert!((z(&su) - z(&st)).abs() < 0.3, "ln Z {} vs {}", z(&su), z(&st));
    let b = |s: &serde_json::Value, k: &str| s["parameters"][1][k].as_f64().unwrap();
    assert!((b(&su, "mean") - b(&st, "mean")).abs() < 0.15, "{} vs {}", b(&su, "mean"), b(&st, "mean"));
    assert!((b(&su, "sd") / b(&st, "sd") - 1.0).abs() < 0.25, "{} vs {}", b(&su, "sd"), b(&st, "sd"));
}

#[test]
fn d09_absurd_thread_counts_are_capped() {
    let dir = tempdir();
    let d = dir.path();
    let f = line_variant(d, "line", &[]);
    let mut args = run_args(&f, "a", FAST);
    args.extend_from_slice(&["--threads", "10000"]);
    let o = run_in(d, &args);
    assert_ok(&o);
    assert!(stderr(&o).contains("--threads 10000: capped at"), "{}", stderr(&o));
}

#[test]
fn d10_degenerate_runs_warn_and_mark_the_table() {
    let dir = tempdir();
    let d = dir.path();
    let f = line_variant(d, "line", &[]);
    let o = run_in(d, &["run", &f, "--out", "a", "--set", "sampler.samples=2"]);
    assert_ok(&o);
    assert!(stderr(&o).contains("warning: only 1 stage-0 lineages survive"), "{}", stderr(&o));
    let out = stdout(&o);
    assert!(out.contains("UNRELIABLE") && out.contains("warning: only 1 stage-0"), "{out}");
    // The paper-style table marks that ln Z too.
    let o = run_in(d, &["plot", "--table", "a"]);
    assert_ok(&o);
    assert!(stdout(&o).contains("(tmcmc; UNRELIABLE: see the run's warnings)"), "{}", stdout(&o));
}

#[test]
fn d11_failed_bridge_sampling_says_why() {
    let dir = tempdir();
    let d = dir.path();
    let m = line_variant(
        d,
        "metro",
        &[(
            "type = \"tmcmc\"\nsamples = 400",
            "type = \"metropolis\"\nchains = 2\niterations = 3\nburn_in = 10\nblock = 2",
        )],
    );
    let o = run_in(d, &run_args(&m, "a", &["--bridge"]));
    assert_ok(&o);
    let out = stdout(&o);
    assert!(out.contains("bridge sampling failed: ") && out.contains("at least"), "{out}");
    assert!(!out.contains("use --bridge"), "{out}");
    let s = read_json(&d.join("a/summary.json"));
    assert!(s["evidence_failures"]["bridge"].as_str().is_some(), "{s}");
}

#[test]
fn d12_overflowing_parameters_fail_validation() {
    let dir = tempdir();
    let d = dir.path();
    let mix = "[target]\ntype = \"gaussian_mixture\"\nweights = [1e308, 1e308]\nmeans = [[0.0], [1.0]]\n\
               sds = [[1.0], [1.0]]\n[prior.theta1]\ntype = \"uniform\"\nlow = -5.0\nhigh = 5.0\n";
    std::fs::write(d.join("mix.toml"), mix).unwrap();
    let o = run_in(d, &run_args("mix.toml", "a", &[]));
    expect(&o, 2, &["mix.toml", "target.weights", "sum to inf"]);
    let f = line_variant(
        d,
        "lognormal",
        &[("type = \"uniform\"\nlow = -3.0\nhigh = 3.0", "type = \"log_normal\"\nmu = 1000.0\nsigma = 1.0")],
    );
    let o = run_in(d, &run_args(&f, "a", &[]));
    expect(&o, 2, &["lognormal.toml", "prior.b", "64-bit float"]);
    assert!(!d.join("a").exists(), "a half-written run directory was left");
}

fn stage_names(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir.join("stages"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with("stage_"))
        .collect();
    v.sort();
    v
}

#[test]
fn d13_stale_and_damaged_stage_files() {
    let dir = tempdir();
    let d = dir.path();
    let f = line_variant(d, "line", &[]);
    // A longer earlier run, then a shorter one with --force: no stale stage files.
    assert_ok(&run_in(d, &run_args(&f, "a", &["--set", "sampler.target_cov=0.3", "--set", "sampler.samples=60"])));
    let long = stage_names(&d.join("a")).len();
    assert_ok(&run_in(d, &run_args(&f, "a", &["--force", "--set", "sampler.samples=60"])));
    let n = read_json(&d.join("a/summary.json"))["n_steps"].as_u64().unwrap() as usize;
    assert!(n < long, "the fixture needs fewer stages than the long run ({n} vs {long})");
    assert_eq!(stage_names(&d.join("a")).len(), n);
    // Stage files left without any results are cleared by a fresh run.
    std::fs::create_dir_all(d.join("b/stages")).unwrap();
    std::fs::write(d.join("b/stages/stage_042.csv"), "x\n").unwrap();
    assert_ok(&run_in(d, &run_args(&f, "b", FAST)));
    assert!(!d.join("b/stages/stage_042.csv").exists());
    // Resuming a finished run checks its stage files.
    let resume = run_args(&f, "a", &["--resume", "--set", "sampler.samples=60"]);
    assert_ok(&run_in(d, &resume));
    let s2 = d.join("a/stages/stage_002.csv");
    let text = std::fs::read_to_string(&s2).unwrap();
    std::fs::write(&s2, &text[..text.len() / 2]).unwrap();
    expect(&run_in(d, &resume), 2, &["stage_002.csv", "damaged", "--force"]);
    std::fs::remove_file(&s2).unwrap();
    expect(&run_in(d, &resume), 2, &["stage_002.csv", "--force"]);
}

#[test]
fn d14_messages() {
    let dir = tempdir();
    let d = dir.path();
    // JSON data with a byte-order mark is accepted, like CSV and TOML.
    let json = "\u{feff}{\"values\": [0.12, 0.43, 1.02, 1.18, 1.61, 1.89], \"channels\": [\"y\",\"y\",\"y\",\"y\",\"y\",\"y\"]}";
    std::fs::write(d.join("bom.json"), json).unwrap();
    let f = line_variant(d, "bom", &[("line.csv", "bom.json")]);
    assert_ok(&run_in(d, &run_args(&f, "bom", FAST)));
    // A dangling symbolic link as --out.
    let f = line_variant(d, "line", &[]);
    #[cfg(unix)]
    {
        std::os::unix::fs::symlink(d.join("nowhere"), d.join("dangling")).unwrap();
        expect(&run_in(d, &run_args(&f, "dangling", FAST)), 2, &["--out dangling", "symbolic link", "does not exist"]);
    }
    // A cause is not printed twice.
    std::fs::create_dir_all(d.join("twice/stages/.checksums.sha256.tmp")).unwrap();
    let o = run_in(d, &run_args(&f, "twice", FAST));
    expect(&o, 1, &["Is a directory"]);
    assert_eq!(stderr(&o).matches("Is a directory").count(), 1, "{}", stderr(&o));
    // A missing field is named as missing in its table, not as another field.
    let g = line_variant(d, "no_sd", &[("sd = 2.0\n", "")]);
    let o = run_in(d, &run_args(&g, "x", &[]));
    expect(&o, 2, &["[prior.a]", "missing field `sd`"]);
    assert!(!stderr(&o).contains("prior.a.mean"), "{}", stderr(&o));
    // An empty design.
    let g = line_variant(
        d,
        "no_design",
        &[("design = [[1.0, 0.0], [1.0, 0.5], [1.0, 1.0], [1.0, 1.5], [1.0, 2.0], [1.0, 2.5]]", "design = []")],
    );
    expect(&run_in(d, &run_args(&g, "x", &[])), 2, &["model.design", "no rows"]);
    // [sampler] without `type` is TMCMC, as documented.
    let g = line_variant(d, "no_type", &[("type = \"tmcmc\"\n", "")]);
    assert_ok(&run_in(d, &run_args(&g, "nt", FAST)));
    assert_eq!(read_json(&d.join("nt/summary.json"))["sampler"], "tmcmc");
    // --noise too large to print as a percentage, or to give finite data.
    let g = line_variant(d, "nominal", &[("names = [\"a\", \"b\"]", "names = [\"a\", \"b\"]\nnominal = [0.5, 1.0]")]);
    let o = run_in(d, &["synth", &g, "--noise", "1e300", "--out", "s.csv"]);
    assert_ok(&o);
    assert!(stderr(&o).contains("noise 1e302%") && !stderr(&o).contains("inf"), "{}", stderr(&o));
    let o = run_in(d, &["synth", &g, "--noise", "1e308", "--out", "s2.csv"]);
    expect(&o, 2, &["--noise 1e308", "is inf"]);
    // plot --table on an unfinished run names it and counts its latest stage's samples.
    std::fs::create_dir_all(d.join("unfinished/stages")).unwrap();
    std::fs::copy(d.join("nt/stages/stage_001.csv"), d.join("unfinished/stages/stage_001.csv")).unwrap();
    let o = run_in(d, &["plot", "--table", "unfinished"]);
    assert_ok(&o);
    let out = stdout(&o);
    let line = out.lines().find(|l| l.contains("log-evidence")).unwrap_or_default();
    assert!(
        line.starts_with("unfinished") && line.contains("unfinished run") && line.contains("× 60 samples"),
        "{out}"
    );
}

#[test]
fn d15_metropolis_stage_files_hold_each_draw_once() {
    let dir = tempdir();
    let d = dir.path();
    let m = line_variant(
        d,
        "metro",
        &[(
            "type = \"tmcmc\"\nsamples = 400",
            "type = \"metropolis\"\nchains = 2\niterations = 500\nburn_in = 100\nblock = 50",
        )],
    );
    assert_ok(&run_in(d, &run_args(&m, "a", &[])));
    let (_, all) = read_csv(&d.join("a/samples.csv"));
    assert_eq!(all.len(), 1000);
    let mut rows = 0;
    for name in stage_names(&d.join("a")) {
        let (_, r) = read_csv(&d.join("a/stages").join(&name));
        assert!(r.len() <= 100, "{name} holds {} rows (more than one block's draws)", r.len());
        rows += r.len();
    }
    assert_eq!(rows, all.len(), "the stage files together hold every draw once");
}
