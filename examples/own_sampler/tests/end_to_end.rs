//! `my-pisces-sampler` is the whole `pisces` command line plus this crate's
//! `prior_importance` sampler, which gets what the in-tree samplers get: `[sampler] type`,
//! progress, resume, stage plots, `pisces compare` (its own ln Z) and `pisces sbc`, with no
//! edit to Pisces. Statistical checks use the toy's exact answers (pisces-harness) with
//! tolerances of 4 reported standard errors.

// The exact reference reads line.toml, whose `[sampler]` type is registered by the crate.
use my_sampler as _;
use pisces_harness::Setup;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn crate_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn my_pisces(dir: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_my-pisces-sampler")).current_dir(dir).args(args).output().unwrap()
}

fn ok(o: &Output) -> String {
    assert!(
        o.status.success(),
        "{:?}\n{}\n{}",
        o.status,
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))).unwrap()
}

/// ln Z and its reported se from a run directory's summary.json.
fn log_evidence(dir: &Path) -> (f64, f64) {
    let s = json(&dir.join("summary.json"));
    assert_eq!(s["sampler"], "prior_importance", "{s}");
    let e = &s["log_evidence"]["prior_importance"];
    (e["value"].as_f64().unwrap(), e["std_error"].as_f64().unwrap())
}

/// The exact ln Z of line.toml with overrides.
fn exact_log_evidence(overrides: &[&str]) -> f64 {
    let text = std::fs::read_to_string(crate_dir().join("line.toml")).unwrap();
    Setup::from_toml("line", &text, &crate_dir(), overrides).reference.log_evidence.unwrap()
}

#[test]
fn own_sampler_runs_plots_resumes_and_compares() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let cfg = crate_dir().join("line.toml");
    let cfg = cfg.to_str().unwrap();
    // Progress comes from the sampler's own `Progress` calls and its step summary.
    let err = ok(&my_pisces(d, &["run", cfg, "--out", "a", "--threads", "1"]));
    assert!(err.contains("ESS") && err.contains("prior draws"), "{err}");
    let (ln_z, se) = log_evidence(&d.join("a"));
    let exact = exact_log_evidence(&[]);
    assert!(se > 0.0 && se < 0.05, "se {se}");
    assert!((ln_z - exact).abs() < 4.0 * se, "ln Z {ln_z} ± {se}, exact {exact}");

    // Resuming the finished run changes nothing.
    let samples = std::fs::read(d.join("a/samples.csv")).unwrap();
    ok(&my_pisces(d, &["run", cfg, "--out", "a", "--threads", "2", "--resume", "-q"]));
    assert_eq!(std::fs::read(d.join("a/samples.csv")).unwrap(), samples);

    // Stage plots from the common step summary (q and ln S of its one step).
    ok(&my_pisces(d, &["plot", "a"]));
    assert!(d.join("a/plots/stages.png").exists(), "no stage plot");

    // A second model of the same data, compared by the sampler's own ln Z.
    let narrow = "prior.a.sd=0.5";
    ok(&my_pisces(d, &["run", cfg, "--out", "b", "--set", narrow, "-q"]));
    let out = ok(&my_pisces(d, &["compare", "a", "b", "--json", "cmp.json"]));
    let cmp = json(&d.join("cmp.json"));
    assert_eq!(cmp["evidence_method"], "prior_importance", "{out}\n{cmp}");
    let (ln_z_b, se_b) = log_evidence(&d.join("b"));
    let ln_b = ln_z - ln_z_b;
    let exact_b = exact - exact_log_evidence(&[narrow]);
    assert!((ln_b - exact_b).abs() < 4.0 * (se * se + se_b * se_b).sqrt(), "ln B {ln_b}, exact {exact_b}");

    // Options are checked before anything runs: exit code 2, naming the field.
    let o = my_pisces(d, &["run", cfg, "--out", "bad", "--set", "sampler.draws=1", "-q"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("[sampler]") && err.contains("`draws`"), "{err}");
}

/// SBC with the sampler of this binary: R = 40 replicates, L = 19 draws ranked in 5 bins;
/// a correct sampler's chi-square p-values are uniform, so with this fixed seed each
/// parameter's exceeds 0.001 (a sampler of the tempered posterior fails: docs/plugins.md).
#[test]
fn own_sampler_is_calibrated_by_sbc() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let cfg = crate_dir().join("line.toml");
    let args = [
        "sbc",
        cfg.to_str().unwrap(),
        "-r",
        "40",
        "--draws",
        "19",
        "--bins",
        "5",
        "--out",
        "sbc",
        "--set",
        "sampler.draws=20000",
        "--set",
        "sampler.samples=500",
        "-q",
    ];
    ok(&my_pisces(d, &args));
    let file = json(&d.join("sbc/calibration.json"));
    assert_eq!(file["sampler"], "prior_importance", "{file}");
    let c = &file["calibration"];
    assert_eq!(c["replicates"], 40, "{c}");
    for p in c["parameters"].as_array().unwrap() {
        let pv = p["p_value"].as_f64().unwrap();
        assert!(pv > 1e-3, "{}: p = {pv}", p["name"]);
    }
}
