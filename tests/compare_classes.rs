//! Model classes compared by evidence through the binary (`pisces synth`, `run`,
//! `compare`), as in examples/compare (docs/plugins.md): the class that made the data must
//! win, and, as the negative control, the winner changes when the data come from another
//! class — so a win is the data's doing, not a bias of the comparison.
//!
//! - The swimmer, at a reduced size (T = 1: 20 outputs, 1 % noise instead of the example's
//!   2 % for the same discrimination from half the observations; N = 300 samples per stage,
//!   100 exact correction runs): data from the Brinkman swimmer (α = 1) against a Stokes fluid
//!   (α = 0 fixed; the Brinkmanlet at α = 0, equal to `stokeslet` to 1e-13 and ten times
//!   faster) and the strain-stiffening body; control: data from the stiffening body.
//! - The C oscillator plug-in against the in-tree cubic, on the oscillator's data and on the
//!   cubic's (the shipped configurations and data, unchanged).
//!
//! Threshold: every loser ln B < −3 against the winner ("strong" evidence, Kass & Raftery;
//! with three classes the winner then has P > 0.9). The ln B standard errors are ≤ 0.5
//! here, so a loser within 3 of the winner would be a tie, not a win.

mod cli_common;
use cli_common::*;
use std::path::Path;

/// The best model of a `--json` comparison and `(name, ln B vs best)` of each row.
fn comparison(file: &Path) -> (String, Vec<(String, f64)>) {
    let j = read_json(file);
    let rows = j["comparison"]["rows"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| (r["name"].as_str().unwrap().to_string(), r["log_bayes_factor"].as_f64().unwrap()))
        .collect();
    (j["comparison"]["best"].as_str().unwrap().to_string(), rows)
}

/// `pisces compare RUNS --names NAMES --json FILE` in `d`: `winner` is the best and the
/// others have ln B < −3.
fn assert_wins(d: &Path, runs: &[&str], winner: &str, file: &str) {
    let names = runs.join(",");
    let mut args = vec!["compare"];
    args.extend(runs);
    args.extend(["--names", &names, "--json", file]);
    let o = run_in(d, &args);
    assert_ok(&o);
    println!("{}", stdout(&o));
    let (best, rows) = comparison(&d.join(file));
    assert_eq!(best, winner, "{}", stdout(&o));
    for (name, ln_b) in rows.iter().filter(|r| r.0 != winner) {
        assert!(*ln_b < -3.0, "{name}: ln B = {ln_b} is no clear loss\n{}", stdout(&o));
    }
}

/// The reduced size of the swimmer runs.
const REDUCED: [&str; 6] =
    ["--set", "model.T=1", "--set", "sampler.samples=300", "--set", "sampler.surrogate.correction_samples=100"];

/// `pisces synth` from `examples/compare/CLASS.toml` (reduced) into `d/DATA`.
fn synth(d: &Path, class: &str, data: &str) {
    let cfg = root().join(format!("examples/compare/{class}.toml"));
    let mut args = vec!["synth", cfg.to_str().unwrap(), "--noise", "0.01", "--seed", "11", "-q", "--out", data];
    args.extend(&REDUCED[..2]);
    assert_ok(&run_in(d, &args));
}

/// `pisces run` of `examples/compare/CLASS.toml` (reduced, with `extra` overrides) on
/// `d/DATA`, into `d/OUT`.
fn run_class(d: &Path, class: &str, data: &str, out: &str, extra: &[&str]) {
    let cfg = root().join(format!("examples/compare/{class}.toml"));
    let set_data = format!("data.file=\"{}\"", d.join(data).display());
    let mut args = vec!["run", cfg.to_str().unwrap(), "--out", out, "-q", "--set", &set_data];
    args.extend(REDUCED);
    args.extend(extra);
    assert_ok(&run_in(d, &args));
}

#[test]
fn swimmer_classes_the_true_class_wins() {
    let dir = tempdir();
    let d = dir.path();
    synth(d, "brinkman", "brinkman.json");
    let stokes = ["--set", "model.fluid.type=\"brinkmanlet\"", "--set", "model.fluid.alpha=0"];
    run_class(d, "stokes", "brinkman.json", "stokes", &stokes);
    run_class(d, "brinkman", "brinkman.json", "brinkman", &[]);
    run_class(d, "stiffening", "brinkman.json", "stiffening", &[]);
    assert_wins(d, &["stokes", "brinkman", "stiffening"], "brinkman", "swimmer.json");

    // Negative control: data from the stiffening body; now it must beat the standard one.
    synth(d, "stiffening", "stiffening.json");
    run_class(d, "brinkman", "stiffening.json", "brinkman_k", &[]);
    run_class(d, "stiffening", "stiffening.json", "stiffening_k", &[]);
    assert_wins(d, &["brinkman_k", "stiffening_k"], "stiffening_k", "control.json");
}

#[test]
fn plugin_against_an_in_tree_model() {
    let dir = tempdir();
    let d = dir.path();
    let lib = cc(d, "examples/plugins/oscillator.c", "oscillator", &[]);
    let set_lib = format!("model.library=\"{}\"", lib.display());
    let ex = root().join("examples/compare");
    for (data, prefix) in [("../plugins/oscillator.json", "osc"), ("data/cubic.json", "cubic")] {
        let set_data = format!("data.file=\"{data}\"");
        for (class, extra) in [("plugin", vec!["--set", &set_lib]), ("polynomial", vec![])] {
            let cfg = ex.join(format!("oscillator_{class}.toml"));
            let out = d.join(format!("{prefix}_{class}"));
            let mut args = vec!["run", cfg.to_str().unwrap(), "--out", out.to_str().unwrap(), "-q", "--set", &set_data];
            args.extend(&extra);
            assert_ok(&run_in(&ex, &args));
        }
    }
    assert_wins(d, &["osc_plugin", "osc_polynomial"], "osc_plugin", "osc.json");
    // Negative control: on data made from the cubic the in-tree cubic wins.
    assert_wins(d, &["cubic_plugin", "cubic_polynomial"], "cubic_polynomial", "cubic.json");
}
