//! A run where every evaluation fails says why: the error quotes the first failure and the
//! tally by reason, and timing.json records both (issue 22, item 9: before, the error said
//! only "every sample has zero likelihood" and timing.json had `"first_failure": null`).

mod cli_common;
use cli_common::*;
use std::path::Path;

/// Run `cfg` in `d`, expect exit 1 with the reasons named; return stderr and timing.json.
fn run_failing(d: &Path, cfg: &str, needles: &[&str]) -> (String, serde_json::Value) {
    let o = run_in(d, &["run", cfg, "--out", "out", "--set", "sampler.samples=40", "--threads", "2"]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    for n in ["every sample has zero likelihood", "likelihood evaluations of this invocation failed; the first:"]
        .iter()
        .chain(needles)
    {
        assert!(err.contains(n), "`{n}` missing from: {err}");
    }
    let timing = read_json(&d.join("out/timing.json"));
    assert!(timing["first_failure"].as_str().is_some_and(|f| needles.iter().all(|n| f.contains(n))), "{timing}");
    (err, timing)
}

/// The tally in timing.json: every one of the stage-0 evaluations, under one reason.
fn assert_one_reason(timing: &serde_json::Value, n: u64) -> String {
    let by = timing["failures_by_reason"].as_object().unwrap_or_else(|| panic!("no failures_by_reason: {timing}"));
    assert_eq!(by.len(), 1, "{timing}");
    let (reason, count) = by.iter().next().unwrap();
    assert_eq!(count.as_u64(), Some(n), "{timing}");
    reason.clone()
}

#[test]
fn a_plugin_that_always_fails_is_quoted_with_its_status() {
    let dir = tempdir();
    let d = dir.path();
    copy_data("line.csv", d);
    cc(d, "models/tests/plugins/broken.c", "fail", &["FAIL_EVALUATE"]);
    // The plug-in fails (status 7) for a < 0: all of this prior.
    let text = line_with("[model]\ntype = \"plugin\"\nlibrary = \"libfail.so\"\n").replace(
        "[prior.a]\ntype = \"normal\"\nmean = 0.0\nsd = 2.0",
        "[prior.a]\ntype = \"uniform\"\nlow = -2.0\nhigh = -1.0",
    );
    std::fs::write(d.join("fail.toml"), text).unwrap();
    let (err, timing) = run_failing(d, "fail.toml", &["status 7", "did not converge"]);
    assert!(err.contains("failures by reason:\n  40 × "), "{err}");
    let reason = assert_one_reason(&timing, 40);
    assert!(reason.contains("status #"), "{reason}");
}

#[test]
fn a_program_that_always_crashes_or_errs_is_quoted() {
    let dir = tempdir();
    let d = dir.path();
    copy_data("line.csv", d);
    let model = misbehave_model();
    // a < -5: the program crashes at every request.
    let crash = line_with(&model).replace(
        "[prior.a]\ntype = \"normal\"\nmean = 0.0\nsd = 2.0",
        "[prior.a]\ntype = \"uniform\"\nlow = -6.0\nhigh = -5.5",
    );
    std::fs::write(d.join("crash.toml"), crash).unwrap();
    let (_, timing) = run_failing(d, "crash.toml", &["misbehave"]);
    assert_eq!(
        timing["failures_by_reason"].as_object().map(|m| m.values().filter_map(|v| v.as_u64()).sum::<u64>()),
        Some(40)
    );
    // b < -50: the program replies {"error": "b is too negative"} every time.
    std::fs::remove_dir_all(d.join("out")).unwrap();
    let errs = line_with(&model).replace("low = -3.0\nhigh = 3.0", "low = -60.0\nhigh = -55.0");
    std::fs::write(d.join("errs.toml"), errs).unwrap();
    let (_, timing) = run_failing(d, "errs.toml", &["b is too negative"]);
    assert!(assert_one_reason(&timing, 40).contains("b is too negative"), "{timing}");
}
