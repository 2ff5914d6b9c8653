//! Plug-in models through the `pisces` binary: the C oscillator library end to end (synth,
//! run, parameters recovered), broken libraries and programs refused with exit code 2 and
//! the field named, and an external program whose crashes are counted failed evaluations.

mod cli_common;
use cli_common::*;
use std::path::{Path, PathBuf};
use std::process::Command;

/// Compile a C plug-in (relative to the repository root) into `dir/lib{name}.so`.
fn cc(dir: &Path, src: &str, name: &str, defines: &[&str]) -> PathBuf {
    let out = dir.join(format!("lib{name}.so"));
    let mut c = Command::new("cc");
    c.args(["-O2", "-shared", "-fPIC", "-I"]).arg(root().join("include")).arg(root().join(src));
    for d in defines {
        c.arg(format!("-D{d}"));
    }
    let o = c.arg("-o").arg(&out).arg("-lm").output().expect("the system C compiler `cc` runs");
    assert!(o.status.success(), "cc failed: {}", String::from_utf8_lossy(&o.stderr));
    out
}

const OSCILLATOR: &str = r#"
[model]
type = "plugin"
library = "liboscillator.so"
nominal = [2.0, 0.1]
[model.settings]
t_final = 10.0
n_obs = 20

[noise]
type = "relative"
groups = "all"

[data]
file = "oscillator.json"

[prior.omega]
type = "uniform"
low = 0.5
high = 4.0

[prior.zeta]
type = "uniform"
low = 0.0
high = 0.5

[prior.s]
type = "uniform"
low = 0.0
high = 0.5

[sampler]
type = "tmcmc"
samples = 300
seed = 5
"#;

#[test]
fn c_oscillator_plugin_end_to_end() {
    let dir = tempdir();
    cc(dir.path(), "examples/plugins/oscillator.c", "oscillator", &[]);
    std::fs::write(dir.path().join("osc.toml"), OSCILLATOR).unwrap();
    assert_ok(&run_in(dir.path(), &["synth", "osc.toml", "--noise", "0.02", "--seed", "2", "-q"]));
    let o = run_in(dir.path(), &["run", "osc.toml", "--out", "run", "-q", "--threads", "2"]);
    assert_ok(&o);
    let s = read_json(&dir.path().join("run/summary.json"));
    let mean = |name: &str| {
        s["parameters"].as_array().unwrap().iter().find(|p| p["name"] == name).unwrap()["mean"].as_f64().unwrap()
    };
    assert!((mean("omega") - 2.0).abs() < 0.05, "omega {}", mean("omega"));
    assert!((mean("zeta") - 0.1).abs() < 0.03, "zeta {}", mean("zeta"));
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

/// `tests/data/line.toml` with its `[model]` table replaced by `model`.
fn line_with(model: &str) -> String {
    let text = std::fs::read_to_string(data("line.toml")).unwrap();
    let start = text.find("[model]").unwrap();
    let end = text.find("[noise]").unwrap();
    format!("{}{model}\n{}", &text[..start], &text[end..])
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
    let script = root().join("models/tests/programs/misbehave.py");
    let model = format!(
        "[model]\ntype = \"program\"\ncommand = [\"python3\", \"{}\"]\nnames = [\"a\", \"b\"]\noutputs = 6\ntimeout = 20.0\n",
        script.display()
    );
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
