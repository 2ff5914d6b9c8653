//! `my-pisces` is the whole `pisces` command line plus this crate's `logistic` model:
//! synthetic data, a run that recovers the nominal values, in-tree models still there,
//! and bad input still exit code 2.

use std::path::Path;
use std::process::{Command, Output};

fn my_pisces(dir: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_my-pisces")).current_dir(dir).args(args).output().unwrap()
}

fn ok(o: &Output) {
    assert!(
        o.status.success(),
        "{:?}\n{}\n{}",
        o.status,
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
}

#[test]
fn own_model_runs_through_the_pisces_command_line() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("logistic.toml");
    std::fs::copy(Path::new(env!("CARGO_MANIFEST_DIR")).join("logistic.toml"), &cfg).unwrap();
    ok(&my_pisces(dir.path(), &["synth", "logistic.toml", "--noise", "0.02", "--seed", "3", "-q"]));
    assert!(dir.path().join("logistic.json").exists());
    let o = my_pisces(dir.path(), &["run", "logistic.toml", "--out", "run", "--quiet", "--threads", "1"]);
    ok(&o);
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("run/summary.json")).unwrap()).unwrap();
    let params = s["parameters"].as_array().unwrap();
    let mean = |name: &str| {
        params.iter().find(|p| p["name"] == name).and_then(|p| p["mean"].as_f64()).unwrap_or_else(|| panic!("{s}"))
    };
    assert!((mean("r") - 0.8).abs() < 0.1, "r: {}", mean("r"));
    assert!((mean("K") - 50.0).abs() < 5.0, "K: {}", mean("K"));

    // A typo in the own model's table is still bad input naming the field (exit code 2).
    let text = std::fs::read_to_string(&cfg).unwrap().replace("y0 = 1.0", "y0 = -1.0");
    std::fs::write(dir.path().join("bad.toml"), text).unwrap();
    let o = my_pisces(dir.path(), &["run", "bad.toml", "--out", "bad", "--quiet"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("model.y0"), "{err}");
}

#[test]
fn in_tree_model_types_are_still_registered() {
    let o = my_pisces(Path::new("."), &["--help"]);
    ok(&o);
    assert!(String::from_utf8_lossy(&o.stdout).contains("synth"));
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("lin.toml"),
        "[model]\ntype = \"linear_gaussian\"\nnames = [\"a\"]\ndesign = [[1.0], [1.0]]\nnominal = [1.0]\n\
         [noise]\ntype = \"gaussian_known\"\nsigma = 0.1\n[data]\nfile = \"lin.json\"\n",
    )
    .unwrap();
    ok(&my_pisces(dir.path(), &["synth", "lin.toml", "--noise", "0.1", "-q"]));
}

/// The crate's own noise model: data made with Laplace errors (b = 2) by `synth`, and a
/// run with `[noise] type = "laplace"` that recovers b and the growth parameters. With a flat
/// prior and the curve known, b's posterior is inverse-gamma(n − 1, S), S = Σ|residual| of the
/// realised errors: mean S/(n − 2), sd mean/√(n − 3); the fitted curve changes S a little,
/// so the check allows 2 posterior sd around S/(n − 2) (this seed has one 6b error: S/n = 2.7).
#[test]
fn own_noise_model_runs_through_the_pisces_command_line() {
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("logistic.toml"))
        .unwrap()
        .replace("type = \"relative\"\ngroups = \"all\"", "type = \"laplace\"")
        .replace(
            "[prior.s]\ntype = \"uniform\"\nlow = 0.0\nhigh = 0.5",
            "[prior.b]\ntype = \"uniform\"\nlow = 0.0\nhigh = 10.0",
        );
    assert!(text.contains("laplace") && text.contains("prior.b"), "{text}");
    std::fs::write(dir.path().join("laplace.toml"), text).unwrap();
    let o = my_pisces(
        dir.path(),
        &["synth", "laplace.toml", "--noise-param", "b=2", "--seed", "5", "-q", "--out", "logistic.json"],
    );
    ok(&o);
    ok(&my_pisces(dir.path(), &["run", "laplace.toml", "--out", "run", "--quiet", "--threads", "1"]));
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("run/summary.json")).unwrap()).unwrap();
    let mean = |name: &str| {
        s["parameters"].as_array().unwrap().iter().find(|p| p["name"] == name).and_then(|p| p["mean"].as_f64()).unwrap()
    };
    let clean = ["synth", "laplace.toml", "--noise-param", "b=1e-12", "--seed", "5", "-q", "--out", "clean.json"];
    ok(&my_pisces(dir.path(), &clean));
    let values = |f: &str| -> Vec<f64> {
        let d: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.path().join(f)).unwrap()).unwrap();
        d["values"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect()
    };
    let (noisy, truth) = (values("logistic.json"), values("clean.json"));
    let n = noisy.len() as f64;
    let sum: f64 = noisy.iter().zip(&truth).map(|(d, g)| (d - g).abs()).sum();
    let (expect, sd) = (sum / (n - 2.0), sum / (n - 2.0) / (n - 3.0).sqrt());
    assert!((mean("b") - expect).abs() < 2.0 * sd, "b: {} vs {expect} ± {sd}", mean("b"));
    assert!((mean("K") - 50.0).abs() < 5.0, "K: {}", mean("K"));
    // A bad known scale is bad input naming the field.
    let bad = std::fs::read_to_string(dir.path().join("laplace.toml"))
        .unwrap()
        .replace("type = \"laplace\"", "type = \"laplace\"\nb = -1.0");
    std::fs::write(dir.path().join("bad.toml"), bad).unwrap();
    let o = my_pisces(dir.path(), &["run", "bad.toml", "--out", "bad", "--quiet"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("noise.b"), "{err}");
}
