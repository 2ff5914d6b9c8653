//! Log-likelihood plug-ins and programs (`[target] type = "plugin"` / `"program"`) through the
//! `pisces` binary: the shipped banana examples (C library, Python program) give the in-tree
//! `[target] type = "banana"`'s samples.csv byte for byte, and a twist one ulp off does not;
//! broken libraries and programs are exit code 2 naming the file and field; failed evaluations
//! are counted; the surrogate sampler emulates ln L itself; the code is announced, fingerprinted
//! and a resume after it changed refused.

mod cli_common;
use cli_common::*;
use pisces_core::{BuildContext, ProblemConfig};
use pisces_models as _;
use std::path::{Path, PathBuf};
use std::process::Output;

fn examples() -> PathBuf {
    root().join("examples/plugins")
}

/// examples/plugins/banana_lnl.c built as its header comment says (no FMA contraction).
fn banana_lib(dir: &Path) -> PathBuf {
    cc_with(dir, "examples/plugins/banana_lnl.c", "banana_lnl", &["-ffp-contract=off".to_string()])
}

fn set_lib(lib: &Path) -> String {
    format!("target.library=\"{}\"", lib.display())
}

/// `pisces run CONFIG --out OUT -q ARGS…`, CONFIG relative to the repository root.
fn run(config: &str, out: &Path, extra: &[&str]) -> Output {
    let mut args = vec!["run", config, "--out", out.to_str().unwrap(), "-q"];
    args.extend(extra);
    run_in(&root(), &args)
}

fn samples(run: &Path) -> Vec<u8> {
    std::fs::read(run.join("samples.csv")).unwrap()
}

fn summary(run: &Path) -> serde_json::Value {
    read_json(&run.join("summary.json"))
}

fn failures(run: &Path) -> u64 {
    summary(run)["evaluations"]["failures"].as_u64().unwrap()
}

fn mean(run: &Path, name: &str) -> f64 {
    let s = summary(run);
    let p = s["parameters"].as_array().unwrap().iter().find(|p| p["name"] == name).cloned();
    p.and_then(|p| p["mean"].as_f64()).unwrap_or_else(|| panic!("no `{name}` in {s}"))
}

/// The in-tree banana (examples/toy/banana.toml) and the C plug-in with the same seed: the
/// same samples.csv and ln Z, bit for bit; with the twist b one ulp off, other samples.
#[test]
fn plugin_target_gives_the_in_tree_banana_samples() {
    let dir = tempdir();
    let d = dir.path();
    let lib = banana_lib(d);
    assert_ok(&run("examples/toy/banana.toml", &d.join("toy"), &[]));
    let o = run("examples/plugins/banana_plugin.toml", &d.join("plugin"), &["--set", &set_lib(&lib)]);
    assert_ok(&o);
    let err = stderr(&o);
    let abs = std::path::absolute(&lib).unwrap();
    assert!(err.contains(&format!("pisces: loading log-likelihood plug-in library {}", abs.display())), "{err}");
    assert!(samples(&d.join("toy")) == samples(&d.join("plugin")), "the plug-in's samples.csv differs");
    let z = |r: &str| summary(&d.join(r))["log_evidence"]["tmcmc"]["value"].as_f64().unwrap();
    assert_eq!(z("toy").to_bits(), z("plugin").to_bits());
    assert_eq!(failures(&d.join("plugin")), 0);
    let config = std::fs::read_to_string(d.join("plugin/config.toml")).unwrap();
    assert!(config.contains("# code: library ") && config.contains("libbanana_lnl.so"), "{config}");
    // The negative control: the comparison sees a one-ulp change of b.
    let off = ["--set", &set_lib(&lib), "--set", "target.settings.b=1.5000000000000002"];
    assert_ok(&run("examples/plugins/banana_plugin.toml", &d.join("off"), &off));
    assert!(samples(&d.join("toy")) != samples(&d.join("off")), "a different ln L gave the same samples");
}

/// The Python program likewise (Python floats are IEEE doubles, math.log is the C library's,
/// JSON carries shortest round-trip decimals both ways: bit for bit), with 2 threads.
#[test]
fn program_target_gives_the_in_tree_banana_samples() {
    let dir = tempdir();
    let d = dir.path();
    let fewer = ["--set", "sampler.samples=500", "-j", "2"];
    assert_ok(&run("examples/toy/banana.toml", &d.join("toy"), &fewer));
    let o = run("examples/plugins/banana_program.toml", &d.join("program"), &fewer);
    assert_ok(&o);
    let err = stderr(&o);
    assert!(err.contains("pisces: running log-likelihood program: python3 banana_lnl.py 1.0 1.5 1.0"), "{err}");
    assert!(samples(&d.join("toy")) == samples(&d.join("program")), "the program's samples.csv differs");
    assert_eq!(failures(&d.join("program")), 0);
    let config = std::fs::read_to_string(d.join("program/config.toml")).unwrap();
    assert!(config.contains("# code: argument ") && config.contains(" banana_lnl.py"), "{config}");
    let mut off = fewer.to_vec();
    off.extend(["--set", "target.command=[\"python3\", \"banana_lnl.py\", \"1.0\", \"1.5000000000000002\", \"1.0\"]"]);
    assert_ok(&run("examples/plugins/banana_program.toml", &d.join("off"), &off));
    assert!(samples(&d.join("toy")) != samples(&d.join("off")), "a different ln L gave the same samples");
}

/// Without a model/noise split the emulated quantity is ln L itself: one value, of all the
/// parameters, equal to the plug-in's ln L; the surrogate run is the in-tree banana's.
#[test]
fn surrogate_sampler_emulates_the_plugin_ln_likelihood() {
    let dir = tempdir();
    let d = dir.path();
    let lib = banana_lib(d);
    let text = std::fs::read_to_string(examples().join("banana_plugin.toml")).unwrap();
    let mut table: toml::Table = toml::from_str(&text).unwrap();
    table["target"]["library"] = toml::Value::String(lib.display().to_string());
    table.remove("sampler");
    let problem: ProblemConfig = toml::Value::Table(table).try_into().unwrap();
    let post = problem.build(&BuildContext::new(examples())).unwrap().posterior;
    assert_eq!((post.n_model(), post.n_outputs()), (2, 1));
    let theta = [0.7, -0.3];
    assert_eq!(post.model_outputs(&theta), Some(vec![post.ln_likelihood(&theta)]));

    let surrogate = ["--set", "sampler.surrogate.tolerance=0.1", "--set", "sampler.surrogate.correction_samples=200"];
    let mut args = surrogate.to_vec();
    let set = set_lib(&lib);
    args.extend(["--set", &set]);
    assert_ok(&run("examples/plugins/banana_plugin.toml", &d.join("plugin"), &args));
    assert_ok(&run("examples/toy/banana.toml", &d.join("toy"), &surrogate));
    let s = summary(&d.join("plugin"));
    assert_eq!(s["sampler"], "tmcmc_surrogate");
    let exact = s["cost"]["exact_runs"].as_u64().unwrap();
    let plain = s["cost"]["plain_tmcmc_runs"].as_u64().unwrap();
    assert!(exact > 0 && exact * 5 < plain, "{exact} exact runs vs {plain}");
    assert!(samples(&d.join("toy")) == samples(&d.join("plugin")), "the surrogate runs differ");
    // Exact: ln Z = −6.396930, E x = E y = 0, Var y = 5.49972 (docs/toy-models.md).
    let ln_z = s["log_evidence"]["tmcmc_surrogate"]["value"].as_f64().unwrap();
    assert!((ln_z + 6.39693).abs() < 0.3, "ln Z {ln_z}");
    let (mx, my) = (mean(&d.join("plugin"), "x"), mean(&d.join("plugin"), "y"));
    assert!(mx.abs() < 0.15 && my.abs() < 0.4, "means {mx}, {my}");
}

/// Run `pisces run NAME` on `text` in `dir`; expect exit code 2, no run directory and every
/// needle in stderr.
fn expect_bad(dir: &Path, name: &str, text: &str, needles: &[&str]) {
    std::fs::write(dir.join(name), text).unwrap();
    let out = format!("out_{name}");
    let args = ["run", name, "--out", &out, "-q"];
    assert_refused(&run_in(dir, &args), &args, needles);
    assert!(!dir.join(&out).exists(), "{name}: bad input must leave no run directory");
}

/// examples/plugins/banana_plugin.toml with its `[target]` table replaced by `target`.
fn with_target(target: &str) -> String {
    let text = std::fs::read_to_string(examples().join("banana_plugin.toml")).unwrap();
    let (start, end) = (text.find("[target]").unwrap(), text.find("[prior.x]").unwrap());
    format!("{}{target}\n{}", &text[..start], &text[end..]).replace("samples = 2000", "samples = 300")
}

fn plugin(lib: &str) -> String {
    format!("[target]\ntype = \"plugin\"\nlibrary = \"{lib}\"\n")
}

fn program(command: &str) -> String {
    format!("[target]\ntype = \"program\"\ncommand = {command}\nnames = [\"x\", \"y\"]\n")
}

#[test]
fn broken_plugins_and_programs_are_config_errors() {
    let dir = tempdir();
    let d = dir.path();
    let fixture = "models/tests/plugins/broken_lnl.c";
    expect_bad(
        d,
        "missing.toml",
        &with_target(&plugin("libnothing.so")),
        &["missing.toml", "target.library", "no such file"],
    );
    std::fs::write(d.join("libtext.so"), "not a library").unwrap();
    expect_bad(d, "text.toml", &with_target(&plugin("libtext.so")), &["target.library", "cannot load"]);
    cc(d, fixture, "wrong_abi", &["WRONG_ABI"]);
    let needles = ["abi.toml", "target.library", "ABI version 42", "version 1", "include/pisces_likelihood.h"];
    expect_bad(d, "abi.toml", &with_target(&plugin("libwrong_abi.so")), &needles);
    cc(d, fixture, "no_lnl", &["NO_LN_LIKELIHOOD"]);
    expect_bad(d, "symbol.toml", &with_target(&plugin("libno_lnl.so")), &["target.library", "`pisces_ln_likelihood`"]);
    cc(d, fixture, "reject", &["REJECT_SETTINGS"]);
    let text = with_target(&format!("{}settings = \"x=1\"\n", plugin("libreject.so")));
    expect_bad(d, "settings.toml", &text, &["target.settings", "unknown setting in `x=1`"]);
    cc(d, fixture, "good", &[]);
    expect_bad(d, "field.toml", &with_target(&format!("{}colour = 1\n", plugin("libgood.so"))), &["colour"]);
    // A model plug-in where a log-likelihood plug-in belongs, and the reverse: named as such.
    cc(d, "models/tests/plugins/broken.c", "model", &[]);
    expect_bad(d, "model.toml", &with_target(&plugin("libmodel.so")), &["target.library", "a model plug-in"]);
    let as_model = line_with("[model]\ntype = \"plugin\"\nlibrary = \"libgood.so\"\n");
    copy_data("line.csv", d);
    expect_bad(d, "as_model.toml", &as_model, &["model.library", "a log-likelihood plug-in", "[target]"]);

    std::fs::write(d.join("lnl.sh"), "#!/bin/sh\n").unwrap();
    let needles = ["noexec.toml", "target.command", "not executable"];
    expect_bad(d, "noexec.toml", &with_target(&program("[\"./lnl.sh\"]")), &needles);
    let needles = ["exits.toml", "target.command", "before its first request"];
    expect_bad(d, "exits.toml", &with_target(&program("[\"python3\", \"missing.py\"]")), &needles);
    let no_names = with_target(&program("[\"python3\", \"x.py\"]").replace("[\"x\", \"y\"]", "[]"));
    expect_bad(d, "names.toml", &no_names, &["target.names", "at least one parameter"]);
    let slow = with_target(&format!("{}timeout = 0.0\n", program("[\"python3\", \"x.py\"]")));
    expect_bad(d, "timeout.toml", &slow, &["target.timeout"]);
    // The well-behaved fixture runs.
    std::fs::write(d.join("good.toml"), with_target(&plugin("libgood.so"))).unwrap();
    assert_ok(&run_in(d, &["run", "good.toml", "--out", "good", "-q"]));
}

/// A log-likelihood program for the failure tests: ln L of a standard normal, but an error
/// reply for x < 0, `null` (−∞: a zero likelihood, no failure) for y > 30, an exit for x > 5.9.
const FAILING: &str = r#"import json, sys
for line in sys.stdin:
    request = json.loads(line)
    x, y = request["params"]
    if x > 5.9:
        sys.exit(3)
    reply = {"id": request.get("id")}
    if x < 0.0:
        reply["error"] = "solver did not converge"
    elif y > 30.0:
        reply["ln_likelihood"] = None
    else:
        reply["ln_likelihood"] = -0.5 * (x * x + y * y)
    sys.stdout.write(json.dumps(reply) + "\n")
    sys.stdout.flush()
"#;

/// Each reply of the failing program, counted by reason; the process is restarted after a
/// crash and kept after an error reply.
#[test]
fn program_target_replies_and_failures_by_reason() {
    use pisces_core::Likelihood;
    use pisces_models::plugin::{ProgramMode, ProgramTarget, ProgramTargetConfig};
    let dir = tempdir();
    let d = dir.path();
    std::fs::write(d.join("failing.py"), FAILING).unwrap();
    let c = ProgramTargetConfig {
        command: vec!["python3".into(), "failing.py".into()],
        names: vec!["x".into(), "y".into()],
        mode: ProgramMode::Persistent,
        timeout: 20.0,
    };
    let t = ProgramTarget::new(&c, &BuildContext::new(d)).unwrap();
    assert_eq!(t.ln_likelihood(&[1.0, 2.0]).unwrap(), -2.5);
    assert_eq!(t.ln_likelihood(&[1.0, 31.0]).unwrap(), f64::NEG_INFINITY);
    assert_eq!(t.failures().total(), 0);
    let e = t.ln_likelihood(&[-1.0, 0.0]).unwrap_err().to_string();
    assert!(e.contains("reported an error: solver did not converge"), "{e}");
    let e = t.ln_likelihood(&[6.0, 0.0]).unwrap_err().to_string();
    assert!(e.contains("exited") && e.contains("restarted"), "{e}");
    assert_eq!(t.ln_likelihood(&[0.0, 1.0]).unwrap(), -0.5);
    let f = t.failures();
    assert_eq!((f.reported, f.crash, f.total()), (1, 1, 2), "{f}");
}

/// Failed evaluations (a plug-in status, a NaN, a program's error reply or crash) are
/// counted and the run finishes, on the half of the prior where ln L exists.
#[test]
fn failing_evaluations_are_counted_not_fatal() {
    let dir = tempdir();
    let d = dir.path();
    let fixture = "models/tests/plugins/broken_lnl.c";
    for (define, needle) in
        [("FAIL_EVALUATE", "status 7: solver did not converge"), ("NAN_VALUE", "log-likelihood is NaN")]
    {
        cc(d, fixture, define, &[define]);
        let name = format!("{define}.toml");
        std::fs::write(d.join(&name), with_target(&plugin(&format!("lib{define}.so")))).unwrap();
        let o = run_in(d, &["run", &name, "--out", define]);
        assert_ok(&o);
        let err = stderr(&o);
        assert!(err.contains("likelihood evaluations failed") && err.contains(needle), "{define}: {err}");
        assert!(failures(&d.join(define)) > 0, "{define}");
        assert!(mean(&d.join(define), "x") > 0.3, "{define}: the failed half must carry no mass");
    }
    std::fs::write(d.join("failing.py"), FAILING).unwrap();
    std::fs::write(d.join("prog.toml"), with_target(&program("[\"python3\", \"failing.py\"]"))).unwrap();
    let o = run_in(d, &["run", "prog.toml", "--out", "prog", "-j", "2"]);
    assert_ok(&o);
    let err = stderr(&o);
    assert!(err.contains("likelihood evaluations failed") && err.contains("reported an error"), "{err}");
    assert!(failures(&d.join("prog")) > 0);
    assert!(mean(&d.join("prog"), "x") > 0.3);
}

/// A resume after the plug-in library changed is refused, naming the library.
#[test]
fn resume_with_a_changed_likelihood_library_is_refused() {
    let dir = tempdir();
    let d = dir.path();
    cc(d, "models/tests/plugins/broken_lnl.c", "lnl", &[]);
    std::fs::write(d.join("lnl.toml"), with_target(&plugin("liblnl.so"))).unwrap();
    let o = run_in(d, &["run", "lnl.toml", "--out", "cut", "-q", "--set", "sampler.max_stages=1"]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    cc(d, "models/tests/plugins/broken_lnl.c", "lnl", &["NAN_VALUE"]);
    let args = ["run", "lnl.toml", "--out", "cut", "-q", "--set", "sampler.max_stages=1", "--resume"];
    assert_refused(&run_in(d, &args), &args, &["--resume", "the library liblnl.so changed"]);
}
