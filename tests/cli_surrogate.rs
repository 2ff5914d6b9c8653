//! `pisces run` with `[sampler.surrogate]` end to end: the cost lines of the summary table,
//! `cost` and the per-step records in summary.json, identical files with 1 and 2 threads
//! and after an interrupted run is resumed, and bad surrogate options (exit 2, field named).

mod cli_common;
use cli_common::*;

const SURROGATE: &[&str] =
    &["--set", "sampler.surrogate.tolerance=0.1", "--set", "sampler.surrogate.correction_samples=200"];

fn args<'a>(base: &[&'a str]) -> Vec<&'a str> {
    let mut v = base.to_vec();
    v.extend(SURROGATE);
    v
}

#[test]
fn surrogate_run_reports_its_cost_and_is_reproducible() {
    let dir = tempdir();
    let d = dir.path();
    copy_data("line.toml", d);
    copy_data("line.csv", d);
    let o1 = run_in(d, &args(&["run", "line.toml", "--out", "t1", "--threads", "1"]));
    assert_ok(&o1);
    let out = stdout(&o1);
    assert!(out.contains("log-evidence (tmcmc_surrogate)"), "{out}");
    assert!(out.contains("exact model runs: ") && out.contains("plain TMCMC with the same N and stages: "), "{out}");
    let err = stderr(&o1);
    let s = read_json(&d.join("t1/summary.json"));
    assert_eq!(s["sampler"], "tmcmc_surrogate");
    let exact = s["cost"]["exact_runs"].as_u64().unwrap();
    let plain = s["cost"]["plain_tmcmc_runs"].as_u64().unwrap();
    assert_eq!(s["evaluations"]["evaluations"].as_u64().unwrap(), exact);
    assert!(exact > 0 && exact * 5 < plain, "{exact} exact runs vs {plain}");
    let steps = s["steps"].as_array().unwrap();
    assert_eq!(steps.last().unwrap()["kind"], "correction");
    assert!(steps.iter().all(|st| st["error_bound"].is_number() && st["training_runs"].is_number()));
    // The default, sized correction: at least 48 runs, at most the 200 allowed, all but the
    // emulator's error in the weights (ESS near the runs made), and every final sample kept.
    let c = &s["diagnostics"]["correction"];
    let m = c["samples"].as_u64().unwrap();
    assert!((48..=200).contains(&m), "{c}");
    assert!(c["ess_fraction"].as_f64().unwrap() > 0.9 && c["weighted_all"] == true, "{c}");
    assert!(err.contains(&format!("correction over {m} samples ({m} runs)")), "{err}");

    let o2 = run_in(d, &args(&["run", "line.toml", "--out", "t2", "--threads", "2"]));
    assert_ok(&o2);
    assert_same_results(&d.join("t1"), &d.join("t2"));

    // A run that stops early (max_stages = 1: exit 1, checkpoint kept) cannot be resumed
    // with another configuration (exit 2). Resume itself: tests/surrogate.rs.
    let o3 = run_in(d, &args(&["run", "line.toml", "--out", "t3", "--set", "sampler.max_stages=1"]));
    assert_eq!(o3.status.code(), Some(1), "{}", stderr(&o3));
    let o4 = run_in(d, &args(&["run", "line.toml", "--out", "t3", "--resume"]));
    assert_eq!(o4.status.code(), Some(2), "a changed configuration must be refused: {}", stderr(&o4));
}

#[test]
fn bad_surrogate_options_name_the_field() {
    let dir = tempdir();
    let d = dir.path();
    copy_data("line.toml", d);
    copy_data("line.csv", d);
    for (set, field) in [
        ("sampler.surrogate.batch=0", "surrogate.batch"),
        ("sampler.surrogate.tolerance=-1", "surrogate.tolerance"),
        ("sampler.surrogate.min_correction_ess=2", "surrogate.min_correction_ess"),
        ("sampler.surrogate.kernel=\"cubic\"", "cubic"),
        ("sampler.surrogate.tolerence=0.1", "tolerence"),
    ] {
        let o = run_in(d, &["run", "line.toml", "--out", "bad", "--set", set]);
        assert_eq!(o.status.code(), Some(2), "{set}: {}", stderr(&o));
        assert!(stderr(&o).contains(field), "{set}: {}", stderr(&o));
        assert!(!d.join("bad").exists(), "{set}: bad input must leave no run directory");
    }
}
