//! `pisces compare` on runs of the polynomial examples (data made from a degree-2
//! polynomial) picks degree 2, with either evidence estimate; prior options; bad input.

mod cli_common;
use cli_common::*;
use std::path::Path;

fn run_polynomials(d: &Path) {
    for k in 1..=3 {
        let cfg = root().join(format!("examples/toy/polynomial_{k}.toml"));
        let o = run_in(d, &["run", cfg.to_str().unwrap(), "--out", &format!("polynomial_{k}"), "--bridge", "-q"]);
        assert_ok(&o);
    }
}

fn rows(v: &serde_json::Value) -> Vec<(String, f64, f64)> {
    v["comparison"]["rows"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| {
            (
                r["name"].as_str().unwrap().to_string(),
                r["prior_probability"].as_f64().unwrap(),
                r["posterior_probability"].as_f64().unwrap(),
            )
        })
        .collect()
}

fn expect_bad(d: &Path, args: &[&str], needle: &str) {
    let o = run_in(d, args);
    assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
    assert!(stderr(&o).contains(needle), "{args:?}: no `{needle}` in {}", stderr(&o));
    assert!(!stderr(&o).contains("panicked"));
}

#[test]
fn compare_picks_the_right_polynomial_degree() {
    let dir = tempdir();
    let d = dir.path();
    run_polynomials(d);
    let runs = ["polynomial_1", "polynomial_2", "polynomial_3"];

    for (method, extra) in [("tmcmc", vec![]), ("bridge", vec!["--evidence", "bridge"])] {
        let mut args = vec!["compare"];
        args.extend(runs);
        args.extend(["--json", "c.json"]);
        args.extend(&extra);
        let o = run_in(d, &args);
        assert_ok(&o);
        let out = stdout(&o);
        assert!(out.contains(&format!("log-evidence estimate used: {method}")), "{out}");
        assert!(out.contains("most probable: polynomial_2"), "{out}");
        let j = read_json(&d.join("c.json"));
        assert_eq!(j["evidence_method"], method);
        assert_eq!(j["comparison"]["best"], "polynomial_2");
        let r = rows(&j);
        assert_eq!(r.iter().map(|x| x.0.as_str()).collect::<Vec<_>>(), runs);
        let total: f64 = r.iter().map(|x| x.2).sum();
        assert!((total - 1.0).abs() < 1e-9, "posterior probabilities sum to {total}");
        assert!(r[1].2 > 0.5 && r[1].2 > r[2].2 && r[2].2 > r[0].2, "{r:?}");
        assert!(r[0].2 < 1e-10, "degree 1 cannot fit a parabola: {r:?}");
        assert!(r.iter().all(|x| (x.1 - 1.0 / 3.0).abs() < 1e-12), "equal priors by default");
        // TMCMC and bridge sampling agree on these runs: no warning.
        assert!(!stderr(&o).contains("disagree"), "{}", stderr(&o));
    }

    // A run whose two estimates disagree (TMCMC's moved 3 below bridge sampling's) is named.
    std::fs::create_dir(d.join("doctored")).unwrap();
    let mut s = read_json(&d.join("polynomial_3/summary.json"));
    let bridge = s["log_evidence"]["bridge"]["value"].as_f64().unwrap();
    s["log_evidence"]["tmcmc"]["value"] = serde_json::json!(bridge - 3.0);
    std::fs::write(d.join("doctored/summary.json"), s.to_string()).unwrap();
    let o = run_in(d, &["compare", runs[1], "doctored"]);
    assert_ok(&o);
    assert!(stderr(&o).contains("warning: doctored (doctored): the log-evidence estimates disagree"), "{}", stderr(&o));
    assert!(!stderr(&o).contains("polynomial_2 ("), "{}", stderr(&o));

    // Prior probabilities, by position or by name.
    let o = run_in(d, &["compare", runs[0], runs[1], runs[2], "--prior-prob", "1,1,2", "--json", "p.json"]);
    assert_ok(&o);
    let p: Vec<f64> = rows(&read_json(&d.join("p.json"))).iter().map(|x| x.1).collect();
    assert_eq!(p, [0.25, 0.25, 0.5]);
    let o = run_in(d, &["compare", runs[0], runs[1], runs[2], "--prior", "polynomial_3=0.5", "--json", "p.json"]);
    assert_ok(&o);
    let r = rows(&read_json(&d.join("p.json")));
    assert_eq!(r.iter().map(|x| x.1).collect::<Vec<_>>(), [0.25, 0.25, 0.5]);
    let o = run_in(d, &["compare", runs[1], runs[2], "--names", "quadratic,cubic"]);
    assert_ok(&o);
    assert!(stdout(&o).contains("most probable: quadratic"), "{}", stdout(&o));

    // Bad input.
    expect_bad(d, &["compare", runs[0], "nonexistent"], "nonexistent");
    expect_bad(d, &["compare", runs[0], runs[1], "--prior-prob", "1,2,3"], "--prior-prob");
    expect_bad(d, &["compare", runs[0], runs[1], "--prior-prob", "1,-2"], "--prior-prob");
    expect_bad(d, &["compare", runs[0], runs[1], "--prior", "cubic=0.5"], "no model named `cubic`");
    expect_bad(d, &["compare", runs[0], runs[1], "--names", "a"], "--names");
    expect_bad(d, &["compare", runs[0], runs[0]], "twice");
    std::fs::create_dir(d.join("unfinished")).unwrap();
    expect_bad(d, &["compare", runs[0], "unfinished"], "unfinished/summary.json");
    std::fs::create_dir(d.join("garbled")).unwrap();
    std::fs::write(d.join("garbled/summary.json"), "{\"format\": 3}").unwrap();
    expect_bad(d, &["compare", runs[0], "garbled"], "garbled/summary.json");
}

#[test]
fn compare_needs_a_common_estimate() {
    let dir = tempdir();
    let d = dir.path();
    copy_data("banana_metropolis.toml", d);
    copy_data("line.toml", d);
    copy_data("line.csv", d);
    assert_ok(&run_in(d, &["run", "banana_metropolis.toml", "--out", "mh", "-q"]));
    assert_ok(&run_in(d, &["run", "line.toml", "--out", "tm", "-q"]));
    expect_bad(d, &["compare", "mh", "tm"], "no log-evidence estimate common to every run");
    expect_bad(d, &["compare", "mh", "tm", "--evidence", "tmcmc"], "mh");
}
