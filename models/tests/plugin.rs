//! Shared-library plug-ins (`type = "plugin"`): the C oscillator built with the system `cc`,
//! the Rust SIR cdylib built with cargo, and broken libraries that must be refused with an
//! error naming the configuration field.

use pisces_core::{BuildContext, ForwardModel, ModelConfig, ModelError};
use pisces_models::plugin::{PluginConfig, PluginModel, Settings};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf()
}

fn build_dir() -> &'static Path {
    static DIR: OnceLock<tempfile::TempDir> = OnceLock::new();
    DIR.get_or_init(|| tempfile::Builder::new().prefix("pisces-plugin-").tempdir().unwrap()).path()
}

/// Compile `src` (relative to the repository root) into `lib{name}.so` with `defines`.
fn cc(src: &str, name: &str, defines: &[&str]) -> PathBuf {
    let out = build_dir().join(format!("lib{name}.so"));
    let mut c = Command::new("cc");
    c.args(["-O2", "-shared", "-fPIC", "-I"]).arg(root().join("include")).arg(root().join(src));
    for d in defines {
        c.arg(format!("-D{d}"));
    }
    let o = c.arg("-o").arg(&out).arg("-lm").output().expect("the system C compiler `cc` runs");
    assert!(o.status.success(), "cc failed: {}", String::from_utf8_lossy(&o.stderr));
    out
}

fn oscillator() -> &'static Path {
    static LIB: OnceLock<PathBuf> = OnceLock::new();
    LIB.get_or_init(|| cc("examples/plugins/oscillator.c", "oscillator", &[]))
}

/// Build the Rust SIR example with cargo (its own crate, no dependencies).
fn sir() -> &'static Path {
    static LIB: OnceLock<PathBuf> = OnceLock::new();
    LIB.get_or_init(|| {
        let target = root().join("target").join("plugin-examples");
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let o = Command::new(cargo)
            .args(["build", "--release", "--offline", "--manifest-path"])
            .arg(root().join("examples/plugins/sir/Cargo.toml"))
            .arg("--target-dir")
            .arg(&target)
            .output()
            .expect("cargo runs");
        assert!(o.status.success(), "building the SIR plug-in failed: {}", String::from_utf8_lossy(&o.stderr));
        target.join("release").join("libpisces_plugin_sir.so")
    })
}

fn settings(text: &str) -> Settings {
    Settings::Table(text.parse::<toml::Table>().unwrap())
}

fn config(lib: &Path, s: Settings) -> PluginConfig {
    PluginConfig { library: lib.to_path_buf(), settings: s, serial: false, nominal: None }
}

fn load(c: &PluginConfig) -> Result<PluginModel, ModelError> {
    PluginModel::load(c, &BuildContext::default())
}

/// Closed-form damped oscillator, x(0) = 1, x'(0) = 0, under-damped.
fn oscillator_exact(omega: f64, zeta: f64, t: f64) -> f64 {
    let wd = omega * (1.0 - zeta * zeta).sqrt();
    (-zeta * omega * t).exp() * ((wd * t).cos() + zeta * omega / wd * (wd * t).sin())
}

#[test]
fn c_oscillator_matches_the_closed_form_from_many_threads() {
    let m = load(&config(oscillator(), settings("t_final = 10.0\nn_obs = 40"))).unwrap();
    assert_eq!(m.param_names(), vec!["omega", "zeta"]);
    assert_eq!(m.layout().channels, vec!["x".to_string(); 40]);
    let out = m.evaluate(&[2.0, 0.1]).unwrap();
    for (k, x) in out.iter().enumerate() {
        let t = (k + 1) as f64 * 0.25;
        assert!((x - oscillator_exact(2.0, 0.1, t)).abs() < 1e-8, "t = {t}: {x}");
    }
    // Several threads at once: each gets its own state; results are the same.
    let params: Vec<[f64; 2]> = (0..16).map(|i| [1.0 + 0.2 * i as f64, 0.05 * (i % 5) as f64]).collect();
    let serial: Vec<Vec<f64>> = params.iter().map(|p| m.evaluate(p).unwrap()).collect();
    std::thread::scope(|s| {
        let hs: Vec<_> = (0..4)
            .map(|t| {
                let (m, params) = (&m, &params);
                s.spawn(move || {
                    (0..16).filter(|i| i % 4 == t).map(|i| (i, m.evaluate(&params[i]).unwrap())).collect::<Vec<_>>()
                })
            })
            .collect();
        for h in hs {
            for (i, v) in h.join().unwrap() {
                assert_eq!(v, serial[i]);
            }
        }
    });
    // A non-zero status is a failed evaluation carrying the plug-in's message.
    match m.evaluate(&[-1.0, 0.1]) {
        Err(ModelError::Evaluation(msg)) => {
            assert!(msg.contains("status 1") && msg.contains("omega must be > 0"), "{msg}")
        }
        other => panic!("expected an evaluation error, got {other:?}"),
    }
    assert!(matches!(m.evaluate(&[1.0]), Err(ModelError::Dimension { expected: 2, got: 1 })));
    // serial = true gives the same numbers.
    let mut c = config(oscillator(), settings("t_final = 10.0\nn_obs = 40"));
    c.serial = true;
    assert_eq!(load(&c).unwrap().evaluate(&[2.0, 0.1]).unwrap(), out);
}

#[test]
fn c_oscillator_settings_are_checked() {
    let e = load(&config(oscillator(), settings("n_obs = 0"))).unwrap_err();
    assert!(
        matches!(&e, ModelError::Config { field, reason } if field == "settings" && reason.contains("n_obs")),
        "{e}"
    );
    // A plain string is passed as it is.
    let m = load(&config(oscillator(), Settings::Text("{\"n_obs\": 5, \"t_final\": 1}".into()))).unwrap();
    assert_eq!(m.layout().len(), 5);
}

#[test]
fn rust_sir_plugin_reproduces_the_final_size_and_peak() {
    let m = load(&config(sir(), settings("population = 10000\ninitial_infected = 1\ndays = 200\nevery = 1"))).unwrap();
    assert_eq!(m.param_names(), vec!["beta", "gamma"]);
    assert_eq!(m.layout().len(), 200);
    assert_eq!(m.layout().distinct(), vec!["infected"]);
    // R0 = 4: the peak infected fraction is 1 − (1 + ln R0)/R0 (S0 ≈ 1).
    let (beta, gamma) = (0.4, 0.1);
    let out = m.evaluate(&[beta, gamma]).unwrap();
    let peak = out.iter().cloned().fold(0.0, f64::max);
    let r0: f64 = beta / gamma;
    let expect = 1.0 - (1.0 + r0.ln()) / r0;
    assert!((peak - expect).abs() < 5e-3, "peak {peak}, expected {expect}");
    assert!(out[199] < 1e-3, "the epidemic is over by day 200: {}", out[199]);
    // R0 < 1: the infection only declines.
    let out = m.evaluate(&[0.05, 0.1]).unwrap();
    assert!(out.windows(2).all(|w| w[1] < w[0]));
    match m.evaluate(&[-0.1, 0.1]) {
        Err(ModelError::Evaluation(msg)) => assert!(msg.contains("beta must be >= 0"), "{msg}"),
        other => panic!("expected an evaluation error, got {other:?}"),
    }
}

#[test]
fn rust_plugin_panics_stop_at_the_boundary() {
    let m = load(&config(sir(), settings("panic = 1"))).unwrap();
    match m.evaluate(&[0.3, 0.1]) {
        Err(ModelError::Evaluation(msg)) => assert!(msg.contains("panicked") && msg.contains("status 2"), "{msg}"),
        other => panic!("expected an evaluation error, got {other:?}"),
    }
    // The model still works after a caught panic (another configuration of it).
    let ok = load(&config(sir(), settings("days = 10"))).unwrap();
    assert_eq!(ok.evaluate(&[0.3, 0.1]).unwrap().len(), 5);
}

fn expect_config(c: &PluginConfig, field: &str, needle: &str) {
    match load(c) {
        Err(ModelError::Config { field: f, reason }) => {
            assert_eq!(f, field, "{reason}");
            assert!(reason.contains(needle), "`{needle}` not in: {reason}");
        }
        other => panic!("expected a config error on `{field}`, got {other:?}"),
    }
}

#[test]
fn broken_plugins_are_refused_naming_the_field() {
    let none = Settings::default();
    expect_config(&config(Path::new("/nonexistent/libnothing.so"), none.clone()), "library", "no such file");
    let not_a_lib = build_dir().join("not_a_library.so");
    std::fs::write(&not_a_lib, b"hello").unwrap();
    expect_config(&config(&not_a_lib, none.clone()), "library", "cannot load");
    let lib = cc("models/tests/plugins/broken.c", "wrong_abi", &["WRONG_ABI"]);
    expect_config(&config(&lib, none.clone()), "library", "ABI version 42");
    let lib = cc("models/tests/plugins/broken.c", "no_evaluate", &["NO_EVALUATE"]);
    expect_config(&config(&lib, none.clone()), "library", "missing symbol `pisces_evaluate`");
    let lib = cc("models/tests/plugins/broken.c", "reject", &["REJECT_SETTINGS"]);
    expect_config(&config(&lib, Settings::Text("colour=blue".into())), "settings", "unknown setting in `colour=blue`");
    let lib = cc("models/tests/plugins/broken.c", "null_channel", &["NULL_CHANNEL"]);
    expect_config(&config(&lib, none.clone()), "library", "channel of output 0 is NULL");
    let lib = cc("models/tests/plugins/broken.c", "good", &[]);
    let mut c = config(&lib, none.clone());
    c.nominal = Some(vec![1.0]);
    expect_config(&c, "nominal", "2 parameters");
    let lib = cc("models/tests/plugins/broken.c", "fail", &["FAIL_EVALUATE"]);
    let m = load(&config(&lib, none)).unwrap();
    assert_eq!(m.evaluate(&[1.0, 2.0]).unwrap(), vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
    match m.evaluate(&[-1.0, 2.0]) {
        Err(ModelError::Evaluation(msg)) => assert!(msg.contains("status 7") && msg.contains("did not converge")),
        other => panic!("expected an evaluation error, got {other:?}"),
    }
}

#[test]
fn plugin_config_from_toml_resolves_the_library_against_the_config() {
    let lib = cc("models/tests/plugins/broken.c", "relative", &[]);
    let text = "type = \"plugin\"\nlibrary = \"librelative.so\"\nnominal = [1.0, 2.0]\n[settings]\nanything = 1\n";
    let c: Box<dyn ModelConfig> = toml::from_str(text).unwrap();
    let ctx = BuildContext::new(lib.parent().unwrap());
    let m = c.build(&ctx).unwrap();
    assert_eq!(m.nominal(), Some(vec![1.0, 2.0]));
    assert_eq!(m.evaluate(&[1.0, 2.0]).unwrap(), vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
    let bad: Result<Box<dyn ModelConfig>, _> = toml::from_str("type = \"plugin\"\nlibary = \"x.so\"\n");
    assert!(bad.unwrap_err().to_string().contains("libary"));
}
