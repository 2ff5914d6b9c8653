//! `pisces run` end to end: the run directory's files and their format, the summary table,
//! byte-identical results with 1 and 2 threads, `--set` and `--seed`.

mod cli_common;
use cli_common::*;
use std::path::Path;

fn setup() -> tempfile::TempDir {
    let dir = tempdir();
    for f in ["line.toml", "line.csv", "banana_metropolis.toml"] {
        copy_data(f, dir.path());
    }
    dir
}

#[test]
fn same_seed_same_files_with_1_and_2_threads() {
    let dir = setup();
    let d = dir.path();
    for (cfg, extra) in [("line.toml", vec![]), ("banana_metropolis.toml", vec!["--bridge"])] {
        let mut a1 = vec!["run", cfg, "--out", "t1", "--threads", "1", "--force"];
        let mut a2 = vec!["run", cfg, "--out", "t2", "--threads", "2", "--force"];
        a1.extend(&extra);
        a2.extend(&extra);
        let o1 = run_in(d, &a1);
        assert_ok(&o1);
        let o2 = run_in(d, &a2);
        assert_ok(&o2);
        assert_same_results(&d.join("t1"), &d.join("t2"));
        assert_eq!(stdout(&o1).replace("t1", "t2"), stdout(&o2), "{cfg}: different summary tables");
        assert_eq!(read_json(&d.join("t1/timing.json"))["threads"], 1);
        assert_eq!(read_json(&d.join("t2/timing.json"))["threads"], 2);
    }
}

/// The files and their columns/keys.
#[test]
fn run_directory_format() {
    let dir = setup();
    let d = dir.path();
    let o = run_in(d, &["run", "line.toml", "-q"]);
    assert_ok(&o);
    let r = d.join("runs/line"); // the default --out
    for f in ["config.toml", "samples.csv", "summary.json", "timing.json", "checkpoint.bin", "stages/stage_001.csv"] {
        assert!(r.join(f).is_file(), "no {f}");
    }

    let (header, rows) = read_csv(&r.join("samples.csv"));
    assert_eq!(header, ["a", "b", "ln_likelihood", "ln_prior"]);
    assert_eq!(rows.len(), 400);
    assert!(rows.iter().all(|row| row.len() == 4 && row.iter().all(|v| v.is_finite())));

    let s = read_json(&r.join("summary.json"));
    let keys: Vec<&str> = s.as_object().unwrap().keys().map(String::as_str).collect();
    for k in [
        "format",
        "sampler",
        "seed",
        "n_samples",
        "n_steps",
        "parameters",
        "correlation",
        "log_evidence",
        "evaluations",
        "steps",
        "diagnostics",
    ] {
        assert!(keys.contains(&k), "summary.json lacks `{k}`: {keys:?}");
    }
    assert_eq!(s["sampler"], "tmcmc");
    assert_eq!(s["seed"], 3);
    assert_eq!(s["n_samples"], 400);
    let n_steps = s["n_steps"].as_u64().unwrap() as usize;
    assert_eq!(s["steps"].as_array().unwrap().len(), n_steps);
    let stage_csvs = std::fs::read_dir(r.join("stages"))
        .unwrap()
        .filter(|e| e.as_ref().unwrap().file_name().to_string_lossy().starts_with("stage_"))
        .count();
    assert_eq!(stage_csvs, n_steps);
    let sums = std::fs::read_to_string(r.join("stages/checksums.sha256")).unwrap();
    assert_eq!(sums.lines().count(), n_steps, "one checksum per stage file:\n{sums}");
    assert!(sums.lines().all(|l| l.len() == 64 + 2 + "stage_001.csv".len()), "{sums}");
    let last_stage = std::fs::read(r.join(format!("stages/stage_{n_steps:03}.csv"))).unwrap();
    assert_eq!(last_stage, std::fs::read(r.join("samples.csv")).unwrap(), "TMCMC's last stage is the posterior");
    assert!(s["evaluations"]["evaluations"].as_u64().unwrap() > 400);
    assert_eq!(s["evaluations"]["failures"], 0);
    let ev = &s["log_evidence"]["tmcmc"];
    assert!(ev["value"].as_f64().unwrap().is_finite() && ev["std_error"].as_f64().unwrap() > 0.0);

    // The statistics agree with samples.csv (same summation order: exactly).
    for (k, p) in s["parameters"].as_array().unwrap().iter().enumerate() {
        assert_eq!(p["name"], header[k]);
        let col: Vec<f64> = rows.iter().map(|r| r[k]).collect();
        let mean = col.iter().sum::<f64>() / col.len() as f64;
        assert_eq!(p["mean"].as_f64().unwrap(), mean);
        let sd = p["sd"].as_f64().unwrap();
        let var = col.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / (col.len() - 1) as f64;
        assert!((sd - var.sqrt()).abs() <= 1e-12 * sd);
        assert!((p["cov_percent"].as_f64().unwrap() - sd / mean.abs() * 100.0).abs() < 1e-9);
        let (q05, q50, q95) = (p["q05"].as_f64().unwrap(), p["q50"].as_f64().unwrap(), p["q95"].as_f64().unwrap());
        assert!(q05 < q50 && q50 < q95);
        let below = col.iter().filter(|&&x| x < q50).count();
        assert!((below as i64 - 200).abs() <= 1, "q50 is not a median");
    }
    let corr = &s["correlation"]["matrix"];
    assert_eq!(corr[0][0], 1.0);
    assert_eq!(corr[0][1], corr[1][0]);
    assert!(corr[0][1].as_f64().unwrap() < 0.0, "intercept and slope anticorrelate");

    // Stdout: the summary table.
    let out = stdout(&o);
    for needle in
        ["parameter", "mean", "sd", "CoV %", "q05", "q50", "q95", "log-evidence (tmcmc)", "±", "failed evaluations: 0"]
    {
        assert!(out.contains(needle), "no `{needle}` in:\n{out}");
    }
    assert!(out.lines().any(|l| l.starts_with("a ")) && out.lines().any(|l| l.starts_with("b ")));

    // timing.json holds the wall-clock times.
    let t = read_json(&r.join("timing.json"));
    assert_eq!(t["steps"].as_array().unwrap().len(), n_steps);
    assert!(t["total_seconds"].as_f64().unwrap() >= 0.0);

    // The effective configuration redoes the run: same samples from the copy.
    let o = run_in(d, &["run", "runs/line/config.toml", "--out", "again", "-q"]);
    assert_ok(&o);
    assert_eq!(std::fs::read(r.join("samples.csv")).unwrap(), std::fs::read(d.join("again/samples.csv")).unwrap());
    assert_eq!(std::fs::read(r.join("summary.json")).unwrap(), std::fs::read(d.join("again/summary.json")).unwrap());
}

fn config(dir: &Path) -> toml::Table {
    std::fs::read_to_string(dir.join("config.toml")).unwrap().parse().unwrap()
}

#[test]
fn set_and_seed_override_the_file() {
    let dir = setup();
    let d = dir.path();
    let o = run_in(
        d,
        &[
            "run",
            "line.toml",
            "--out",
            "s",
            "-q",
            "--set",
            "sampler.samples=150",
            "--seed",
            "77",
            "--set",
            "prior.b.high=2.5",
        ],
    );
    assert_ok(&o);
    let c = config(&d.join("s"));
    assert_eq!(c["sampler"]["samples"].as_integer(), Some(150));
    assert_eq!(c["sampler"]["seed"].as_integer(), Some(77));
    assert_eq!(c["prior"]["b"]["high"].as_float(), Some(2.5));
    assert_eq!(c["sampler"]["scale"].as_float(), Some(0.2), "defaults are written out");
    let (_, rows) = read_csv(&d.join("s/samples.csv"));
    assert_eq!(rows.len(), 150);
    assert!(rows.iter().all(|r| r[1] <= 2.5));
    assert_eq!(read_json(&d.join("s/summary.json"))["seed"], 77);

    // Overriding the model and noise tables, and a new table ([evidence]) via --set.
    let o = run_in(
        d,
        &[
            "run",
            "line.toml",
            "--out",
            "s2",
            "-q",
            "--set",
            "noise.sigma=0.25",
            "--set",
            "sampler.samples=100",
            "--set",
            "evidence.bridge=true",
        ],
    );
    assert_ok(&o);
    let c = config(&d.join("s2"));
    assert_eq!(c["noise"]["sigma"].as_float(), Some(0.25));
    assert_eq!(c["evidence"]["bridge"].as_bool(), Some(true));
    let s = read_json(&d.join("s2/summary.json"));
    assert!(s["log_evidence"]["bridge"].is_object() || stderr(&o).contains("bridge sampling failed"), "{}", stderr(&o));
}

#[test]
fn progress_lines_when_stderr_is_not_a_terminal() {
    let dir = setup();
    let d = dir.path();
    let o = run_in(d, &["run", "line.toml", "--out", "p"]);
    assert_ok(&o);
    let err = stderr(&o);
    let n_steps = read_json(&d.join("p/summary.json"))["n_steps"].as_u64().unwrap() as usize;
    let stage_lines: Vec<&str> = err.lines().filter(|l| l.starts_with("stage ") && l.ends_with(" s]")).collect();
    assert_eq!(stage_lines.len(), n_steps + 1, "one line per stage (and stage 0):\n{err}");
    assert!(stage_lines.last().unwrap().contains("q = 1"), "{err}");
    assert!(stage_lines[1].contains("acceptance"), "{err}");
    assert!(!err.contains('\r') && !err.contains('\x1b'), "terminal control characters in plain output");
    let o = run_in(d, &["run", "line.toml", "--out", "p", "--force", "--quiet"]);
    assert_ok(&o);
    assert!(stderr(&o).is_empty(), "--quiet printed: {}", stderr(&o));
}
