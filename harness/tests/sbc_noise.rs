//! Simulation-based calibration (`pisces_harness::sbc`) of TMCMC under the new noise models of
//! docs/likelihoods.md: Poisson counts with exposure, a line with Student-t errors (σ
//! inferred), and a line with AR(1) errors (σ and φ inferred); and the negative control:
//! data made with AR(1) errors (φ = 0.8) fitted as if the errors were independent (the same
//! model with φ = 0), which must fail.
//!
//! R = 200 replicates, L = 99 posterior draws, B = 10 bins, per parameter a chi-square test
//! at α = 0.001 and both coverages within 4 standard errors, as tests/sbc.rs argues: with an
//! exactly calibrated sampler a false alarm has probability ≤ 0.1 % per parameter (8
//! parameters here: ≤ 1 % for the file). The misspecified fit is far from calibrated (the
//! line's coefficients are about 2× too certain under φ = 0.8, the regime where tests/sbc.rs's
//! simulation gave power 1 at R = 200 for a 0.7× too narrow posterior). Seeds are fixed, so
//! the outcome is deterministic. `cargo test --release -p pisces-harness --test sbc_noise -- --nocapture`
//! prints the tables.

use pisces_harness::Tables;
use pisces_harness::sbc::{Calibration, SbcOptions, Simulator, calibrate_sampler};
use pisces_samplers::SamplerConfig;
use std::path::Path;

const R: u64 = 200;
const DRAWS: usize = 99;
const BINS: usize = 10;
const ALPHA: f64 = 1e-3;
const SEED: u64 = 2027;

const SAMPLER: &str = "[sampler]\ntype = \"tmcmc\"\nsamples = 500\nseed = 1\n";

/// A line y = a + b t at 30 points t = i/30 (the data file only gives the channels).
fn line(dir: &Path, noise: &str, priors: &str) -> String {
    let rows: Vec<String> = (0..30).map(|i| format!("[1.0, {:?}]", i as f64 / 30.0)).collect();
    let values: Vec<f64> = (0..30).map(|i| 0.3 + 0.8 * i as f64 / 30.0).collect();
    let channels = vec!["y"; 30];
    std::fs::write(dir.join("line.json"), serde_json::json!({ "values": values, "channels": channels }).to_string())
        .unwrap();
    format!(
        "[model]\ntype = \"linear_gaussian\"\nnames = [\"a\", \"b\"]\ndesign = [{}]\n\n[noise]\n{noise}\n\n\
         [data]\nfile = \"line.json\"\n\n[prior.a]\ntype = \"normal\"\nmean = 0.0\nsd = 1.0\n\n\
         [prior.b]\ntype = \"normal\"\nmean = 0.0\nsd = 1.0\n{priors}\n{SAMPLER}",
        rows.join(", ")
    )
}

fn load(dir: &Path, text: &str) -> (Simulator, Box<dyn SamplerConfig>) {
    let t = Tables::from_toml("problem", text, dir, &[]);
    (Simulator::from_config(&t.problem, &t.ctx).unwrap(), t.sampler.expect("a [sampler] table"))
}

fn calibration(label: &str, sim: &Simulator, sampler: &Box<dyn SamplerConfig>) -> Calibration {
    let c = calibrate_sampler(sim, sampler, SbcOptions { seed: SEED, draws: DRAWS }, R, BINS)
        .unwrap_or_else(|e| panic!("{label}: {e}"));
    println!("{}", c.report(label));
    c
}

/// Why the calibration fails: ranks not uniform at α, or a coverage more than 4 se off.
fn failures(c: &Calibration) -> Vec<String> {
    c.failures(ALPHA, 4.0)
}

#[test]
fn poisson_counts_are_calibrated() {
    let dir = tempfile::tempdir().unwrap();
    let exposure = [1.0, 2.0, 0.5, 3.0, 1.5, 2.5, 1.0, 2.0];
    let rows: Vec<String> = exposure.iter().map(|e| format!("[{e:?}]")).collect();
    let channels = vec!["y"; 8];
    let counts = [3.0, 5.0, 1.0, 7.0, 4.0, 6.0, 2.0, 5.0];
    std::fs::write(
        dir.path().join("counts.json"),
        serde_json::json!({ "values": counts, "channels": channels }).to_string(),
    )
    .unwrap();
    let text = format!(
        "[model]\ntype = \"linear_gaussian\"\nnames = [\"lambda\"]\ndesign = [{}]\n\n[noise]\ntype = \"poisson\"\n\n\
         [data]\nfile = \"counts.json\"\n\n[prior.lambda]\ntype = \"gamma\"\nshape = 2.0\nrate = 1.0\n\n{SAMPLER}",
        rows.join(", ")
    );
    let (sim, sampler) = load(dir.path(), &text);
    let c = calibration("poisson", &sim, &sampler);
    assert!(failures(&c).is_empty(), "poisson: {}", failures(&c).join("; "));
}

#[test]
fn student_t_line_is_calibrated() {
    let dir = tempfile::tempdir().unwrap();
    let text = line(
        dir.path(),
        "type = \"student_t\"\nnu = 3.0",
        "[prior.sigma]\ntype = \"uniform\"\nlow = 0.1\nhigh = 0.6\n",
    );
    let (sim, sampler) = load(dir.path(), &text);
    assert_eq!(sim.names(), ["a", "b", "sigma"]);
    let c = calibration("student-t", &sim, &sampler);
    assert!(failures(&c).is_empty(), "student-t: {}", failures(&c).join("; "));
}

#[test]
fn ar1_line_is_calibrated() {
    let dir = tempfile::tempdir().unwrap();
    let text = line(
        dir.path(),
        "type = \"ar1\"",
        "[prior.sigma]\ntype = \"uniform\"\nlow = 0.1\nhigh = 0.5\n\n[prior.phi]\ntype = \"uniform\"\nlow = -0.9\nhigh = 0.9\n",
    );
    let (sim, sampler) = load(dir.path(), &text);
    assert_eq!(sim.names(), ["a", "b", "sigma", "phi"]);
    let c = calibration("ar1", &sim, &sampler);
    assert!(failures(&c).is_empty(), "ar1: {}", failures(&c).join("; "));
}

/// Data made with AR(1) errors (φ = 0.8) and fitted with φ = 0: the wrong noise model.
#[test]
fn ignoring_the_correlation_is_caught() {
    let dir = tempfile::tempdir().unwrap();
    let sigma = "[prior.sigma]\ntype = \"uniform\"\nlow = 0.1\nhigh = 0.5\n";
    let (sim, sampler) = load(dir.path(), &line(dir.path(), "type = \"ar1\"\nphi = 0.8", sigma));
    let fit: Box<dyn pisces_core::NoiseConfig> = toml::from_str("type = \"ar1\"\nphi = 0.0").unwrap();
    let wrong = sim.fit_with(fit.as_ref(), &pisces_core::BuildContext::new(dir.path())).unwrap();
    let c = calibration("ar1 fitted as iid (negative control)", &wrong, &sampler);
    assert!(!failures(&c).is_empty(), "the misspecified fit passed SBC");
}
