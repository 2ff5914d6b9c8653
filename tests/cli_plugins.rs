//! Plug-in models through the `pisces` binary: the shipped examples (C library, Rust
//! cdylib, Python program) end to end, broken libraries and programs refused with exit code
//! 2 and the field named, and failed evaluations (plug-in status, program crashes) counted.

mod cli_common;
use cli_common::*;
use std::path::Path;
use std::process::Command;

/// Posterior mean of `name` in a run directory's summary.json.
fn mean(run: &Path, name: &str) -> f64 {
    let s = read_json(&run.join("summary.json"));
    let p = s["parameters"].as_array().unwrap().iter().find(|p| p["name"] == name).cloned();
    p.and_then(|p| p["mean"].as_f64()).unwrap_or_else(|| panic!("no `{name}` in {s}"))
}

/// The shipped examples/plugins/oscillator.toml (library built here) and
/// oscillator_program.toml (the Python program) recover ω = 2, ζ = 0.1 from the shipped data,
/// with the same posterior; synth reproduces the shipped data.
#[test]
fn oscillator_examples_as_library_and_as_program() {
    let dir = tempdir();
    let lib = cc(dir.path(), "examples/plugins/oscillator.c", "oscillator", &[]);
    let set_lib = format!("model.library=\"{}\"", lib.display());
    let examples = root().join("examples/plugins");
    let lib_run = dir.path().join("lib");
    let o = run_in(&examples, &["run", "oscillator.toml", "--out", lib_run.to_str().unwrap(), "-q", "--set", &set_lib]);
    assert_ok(&o);
    assert!((mean(&lib_run, "omega") - 2.0).abs() < 0.01, "omega {}", mean(&lib_run, "omega"));
    assert!((mean(&lib_run, "zeta") - 0.1).abs() < 0.005, "zeta {}", mean(&lib_run, "zeta"));
    let prog_run = dir.path().join("prog");
    let o =
        run_in(&examples, &["run", "oscillator_program.toml", "--out", prog_run.to_str().unwrap(), "-q", "-j", "2"]);
    assert_ok(&o);
    // Same model (RK4 in C, closed form in Python: equal to ~1e-10), same seed: same posterior.
    for p in ["omega", "zeta", "s"] {
        let (a, b) = (mean(&lib_run, p), mean(&prog_run, p));
        assert!((a - b).abs() <= 1e-6 * a.abs(), "{p}: {a} vs {b}");
    }
    let data = dir.path().join("osc.json");
    let o = run_in(
        &examples,
        &[
            "synth",
            "oscillator.toml",
            "--noise",
            "0.02",
            "--seed",
            "2",
            "-q",
            "--out",
            data.to_str().unwrap(),
            "--set",
            &set_lib,
        ],
    );
    assert_ok(&o);
    let (a, b) = (read_json(&data), read_json(&examples.join("oscillator.json")));
    assert_eq!(a["values"], b["values"]);
}

/// The shipped examples/plugins/sir.toml with the Rust plug-in built by cargo.
#[test]
fn sir_example_with_the_rust_plugin() {
    let target = root().join("target").join("plugin-examples");
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let o = Command::new(cargo)
        .args(["build", "--release", "--offline", "--manifest-path"])
        .arg(root().join("examples/plugins/sir/Cargo.toml"))
        .arg("--target-dir")
        .arg(&target)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let lib = target.join("release/libpisces_plugin_sir.so");
    let dir = tempdir();
    let run = dir.path().join("sir");
    let set_lib = format!("model.library=\"{}\"", lib.display());
    let examples = root().join("examples/plugins");
    let o = run_in(&examples, &["run", "sir.toml", "--out", run.to_str().unwrap(), "-q", "--set", &set_lib]);
    assert_ok(&o);
    assert!((mean(&run, "beta") - 0.5).abs() < 0.02, "beta {}", mean(&run, "beta"));
    assert!((mean(&run, "gamma") - 0.2).abs() < 0.01, "gamma {}", mean(&run, "gamma"));
}

/// Run `pisces run` on `text` in `dir`; expect exit code 2 and every needle in stderr.
fn expect_bad(dir: &Path, name: &str, text: &str, needles: &[&str]) {
    std::fs::write(dir.join(name), text).unwrap();
    let o = run_in(dir, &["run", name, "--out", &format!("out_{name}"), "-q"]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{name}: expected exit code 2:\n{err}");
    assert!(!err.contains("panicked"), "{name}: {err}");
    for n in needles {
        assert!(err.contains(n), "{name}: `{n}` missing from:\n{err}");
    }
}

#[test]
fn broken_plugins_are_config_errors() {
    let dir = tempdir();
    let d = dir.path();
    copy_data("line.csv", d);
    copy_data("line_short.csv", d);
    let plugin = |lib: &str| format!("[model]\ntype = \"plugin\"\nlibrary = \"{lib}\"\n");
    expect_bad(
        d,
        "missing.toml",
        &line_with(&plugin("libnothing.so")),
        &["missing.toml", "model.library", "no such file"],
    );
    cc(d, "models/tests/plugins/broken.c", "wrong_abi", &["WRONG_ABI"]);
    expect_bad(d, "abi.toml", &line_with(&plugin("libwrong_abi.so")), &["model.library", "ABI version 42"]);
    cc(d, "models/tests/plugins/broken.c", "no_eval", &["NO_EVALUATE"]);
    expect_bad(d, "symbol.toml", &line_with(&plugin("libno_eval.so")), &["model.library", "pisces_evaluate"]);
    cc(d, "models/tests/plugins/broken.c", "reject", &["REJECT_SETTINGS"]);
    let text = line_with(&format!("{}settings = \"x=1\"\n", plugin("libreject.so")));
    expect_bad(d, "settings.toml", &text, &["model.settings", "unknown setting in `x=1`"]);
    cc(d, "models/tests/plugins/broken.c", "good", &[]);
    let text = line_with(&plugin("libgood.so")).replace("\"line.csv\"", "\"line_short.csv\"");
    expect_bad(d, "count.toml", &text, &["line_short.csv", "6 outputs"]);
    let text = line_with(&format!("{}colour = \"blue\"\n", plugin("libgood.so")));
    expect_bad(d, "field.toml", &text, &["colour"]);
    // The well-behaved variant (the line model of the fixture) runs.
    std::fs::write(d.join("good.toml"), line_with(&plugin("libgood.so"))).unwrap();
    assert_ok(&run_in(d, &["run", "good.toml", "--out", "good", "-q", "--set", "sampler.samples=100"]));
}

#[test]
fn failing_plugin_evaluations_are_reported() {
    let dir = tempdir();
    let d = dir.path();
    copy_data("line.csv", d);
    cc(d, "models/tests/plugins/broken.c", "fail", &["FAIL_EVALUATE"]);
    std::fs::write(d.join("fail.toml"), line_with("[model]\ntype = \"plugin\"\nlibrary = \"libfail.so\"\n")).unwrap();
    // The plug-in fails (status 7) for a < 0: half of the prior.
    let o = run_in(d, &["run", "fail.toml", "--out", "fail", "--set", "sampler.samples=100"]);
    assert_ok(&o);
    let err = stderr(&o);
    assert!(err.contains("likelihood evaluations failed"), "{err}");
    assert!(err.contains("status 7") && err.contains("did not converge"), "{err}");
    assert!(read_json(&d.join("fail/summary.json"))["evaluations"]["failures"].as_u64().unwrap() > 0);
}

#[test]
fn external_program_crashes_are_counted_and_the_run_finishes() {
    let dir = tempdir();
    let d = dir.path();
    copy_data("line.csv", d);
    let model = misbehave_model();
    // a < -5 crashes the program: the prior puts 1/8 of its mass there.
    let text = line_with(&model)
        .replace("mean = 0.0\nsd = 2.0", "")
        .replace("[prior.a]\ntype = \"normal\"", "[prior.a]\ntype = \"uniform\"\nlow = -6.0\nhigh = 2.0");
    std::fs::write(d.join("prog.toml"), &text).unwrap();
    let o = run_in(d, &["run", "prog.toml", "--out", "prog", "--set", "sampler.samples=100", "--threads", "2"]);
    assert_ok(&o);
    let err = stderr(&o);
    assert!(err.contains("likelihood evaluations failed") && err.contains("crash"), "{err}");
    let s = read_json(&d.join("prog/summary.json"));
    let failures = s["evaluations"]["failures"].as_u64().unwrap();
    assert!(failures > 0, "{s}");
    // A program that is not executable is a configuration error.
    std::fs::write(d.join("model.sh"), "#!/bin/sh\n").unwrap();
    let text =
        line_with("[model]\ntype = \"program\"\ncommand = [\"./model.sh\"]\nnames = [\"a\", \"b\"]\noutputs = 6\n");
    expect_bad(d, "noexec.toml", &text, &["noexec.toml", "model.command", "not executable"]);
}
