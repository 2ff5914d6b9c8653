//! Reduced-scale paper experiments (E1 at 1 % and 10 % noise, E3 at 1 %), end to end
//! through the binary: `pisces synth` makes the data from the shipped configuration,
//! `pisces run` samples, and the properties of shared/spec/experiments.md ("What must
//! hold") are asserted on `summary.json`.
//!
//! Scale (to fit CI): E1 with T = 4, E3 with T = 2, observed every Δ_obs = 0.1 (40 and 20
//! observation times, m = 80 and 40 outputs: outputs cost nothing, time steps do),
//! Δt = 2.5e-4 (forward Euler's limit at K_C = 8 is ≈ 6.6e-4, so still a 2.6×
//! margin; data and model use the same Δt), N = 100 samples per TMCMC stage, with two
//! burn-in steps per chain and the proposal scale adapted (`adapt_scale`): with N = 100
//! and the paper's fixed b = 0.2 the few surviving lineages barely move, and a weakly
//! identified α (E3 at T = 2) collapsed onto a spurious narrow peak. Seeds are
//! fixed, so each number below is reproducible; the tolerances are derived from the Monte
//! Carlo error of N = 100 TMCMC samples, whose effective size we take as ≥ 25
//! (resampling duplicates and short chains; the weights' ESS at CoV = 1 is N/2):
//!
//! - α: nominal within 2 posterior sd of the mean (the property itself);
//! - s: the posterior mean within 2 sd of the noise level the data actually carry, the
//!   rms of (D − g(nominal))/β (from `pisces simulate` at the nominal values). With m
//!   outputs that realised level scatters around the nominal γ by γ/sqrt(2m) (E1 1 %:
//!   0.0085 for the seed of the paper configuration's data, 1.9 of those below 0.01), so
//!   "nominal within 2 sd" would test the noise draw rather than the inference;
//! - CoV of s within [0.5, 1.6] × 1/sqrt(2m): the relative MC error of a sd from ESS ≥ 25
//!   is ≤ 1/sqrt(2·25) = 14 %, so ±3.5 MC se around the asymptotic value, which itself
//!   differs from the exact posterior CoV by O(1/m);
//! - |corr(α, s)| ≤ 0.5: a sample correlation of uncorrelated quantities from ESS ≥ 25
//!   has sd ≤ 0.2 (2.5 sd);
//! - CoV(α) at 10 % over CoV(α) at 1 %: ≈ 10 (the posterior is nearly Gaussian, width ∝
//!   σ); allowed [5, 20] (each CoV has ≤ 14 % MC error, and at 10 % noise the likelihood
//!   is less linear in α);
//! - the log-evidence is reported, finite, with a finite positive standard error.

mod cli_common;
use cli_common::*;
use std::path::Path;

const SCALE: [&str; 5] =
    ["model.dt=2.5e-4", "model.dt_obs=0.1", "sampler.samples=100", "sampler.adapt_scale=true", "sampler.burn_in=2"];

/// Make data with `synth` and run; returns the run's summary.json.
fn experiment(dir: &Path, config: &str, noise: &str, seed: &str, t: &str) -> (serde_json::Value, f64) {
    let cfg = root().join("examples/paper").join(config);
    let cfg = cfg.to_str().unwrap();
    let data = dir.join(format!("{config}.data.json"));
    let t_set = format!("model.T={t}");
    let mut sets: Vec<String> = SCALE.iter().map(|s| s.to_string()).collect();
    sets.push(t_set);
    let mut args: Vec<String> =
        vec!["synth".into(), cfg.into(), "--noise".into(), noise.into(), "--seed".into(), seed.into()];
    args.extend(["--out".into(), data.to_str().unwrap().into(), "-q".into()]);
    for s in &sets {
        args.extend(["--set".into(), s.clone()]);
    }
    let a: Vec<&str> = args.iter().map(String::as_str).collect();
    assert_ok(&run_in(dir, &a));

    let out = dir.join(format!("{config}.run"));
    // the realised relative noise of the data: rms of (D − g(nominal)) / β
    let sim = dir.join(format!("{config}.sim"));
    let mut args: Vec<String> = vec!["simulate".into(), cfg.into(), "--out".into(), sim.to_str().unwrap().into()];
    for s in &sets {
        args.extend(["--set".into(), s.clone()]);
    }
    let a: Vec<&str> = args.iter().map(String::as_str).collect();
    assert_ok(&run_in(dir, &a));
    let clean = read_json(&sim.join("observations.json"));
    let noisy = read_json(&data);
    let betas: Vec<f64> = noisy["meta"]["beta"].as_object().unwrap().values().map(|b| b.as_f64().unwrap()).collect();
    assert_eq!(betas.len(), 1, "one noise group");
    let (d_vals, g_vals) = (noisy["values"].as_array().unwrap(), clean["values"].as_array().unwrap());
    let ss: f64 =
        d_vals.iter().zip(g_vals).map(|(d, g)| ((d.as_f64().unwrap() - g.as_f64().unwrap()) / betas[0]).powi(2)).sum();
    let realised = (ss / d_vals.len() as f64).sqrt();

    let data_set = format!("data.file=\"{}\"", data.display());
    let mut args: Vec<String> =
        vec!["run".into(), cfg.into(), "--out".into(), out.to_str().unwrap().into(), "-q".into()];
    for s in sets.iter().chain(std::iter::once(&data_set)) {
        args.extend(["--set".into(), s.clone()]);
    }
    let a: Vec<&str> = args.iter().map(String::as_str).collect();
    let o = run_in(dir, &a);
    assert_ok(&o);
    println!("{config} (noise {noise}, T = {t}, realised noise {realised:.5}):\n{}", stdout(&o));
    (read_json(&out.join("summary.json")), realised)
}

struct Param {
    mean: f64,
    sd: f64,
    cov: f64,
}

fn param(s: &serde_json::Value, name: &str) -> Param {
    let p =
        s["parameters"].as_array().unwrap().iter().find(|p| p["name"] == name).unwrap_or_else(|| panic!("no {name}"));
    let f = |k: &str| p[k].as_f64().unwrap();
    Param { mean: f("mean"), sd: f("sd"), cov: f("cov_percent") / 100.0 }
}

fn correlation(s: &serde_json::Value, a: &str, b: &str) -> f64 {
    let names: Vec<&str> = s["correlation"]["names"].as_array().unwrap().iter().map(|v| v.as_str().unwrap()).collect();
    let i = names.iter().position(|n| *n == a).unwrap();
    let j = names.iter().position(|n| *n == b).unwrap();
    s["correlation"]["matrix"][i][j].as_f64().unwrap()
}

/// The common checks; returns CoV(α).
fn check((s, realised): &(serde_json::Value, f64), label: &str, m: usize) -> f64 {
    let alpha = param(s, "alpha");
    let sp = param(s, "s");
    assert!(
        (alpha.mean - 1.0).abs() <= 2.0 * alpha.sd,
        "{label}: α = {} ± {} misses the nominal 1",
        alpha.mean,
        alpha.sd
    );
    assert!(
        (sp.mean - realised).abs() <= 2.0 * sp.sd,
        "{label}: s = {} ± {} misses the realised noise {realised}",
        sp.mean,
        sp.sd
    );
    let expected = 1.0 / (2.0 * m as f64).sqrt();
    assert!(
        (0.5 * expected..=1.6 * expected).contains(&sp.cov),
        "{label}: CoV(s) = {:.3}, expected about {expected:.3}",
        sp.cov
    );
    let r = correlation(s, "alpha", "s");
    assert!(r.abs() <= 0.5, "{label}: corr(α, s) = {r:.3}");
    let lz = &s["log_evidence"]["tmcmc"];
    let (v, se) = (lz["value"].as_f64().unwrap(), lz["std_error"].as_f64().unwrap());
    assert!(v.is_finite() && se.is_finite() && se > 0.0, "{label}: log-evidence {v} ± {se}");
    println!(
        "{label}: CoV(α) {:.4} %, CoV(s) {:.2} % (1/sqrt(2m) = {:.2} %), corr(α, s) {r:+.3}, ln Z {v:.3} ± {se:.3}",
        100.0 * alpha.cov,
        100.0 * sp.cov,
        100.0 * expected
    );
    alpha.cov
}

/// E1 (one swimmer, head-centre velocities) at 1 % and 10 % noise.
#[test]
fn e1_reduced_recovers_alpha_and_noise() {
    let d = tempdir();
    let s1 = experiment(d.path(), "e1_01.toml", "0.01", "101", "4");
    let c1 = check(&s1, "E1 1 %", 80);
    let s10 = experiment(d.path(), "e1_10.toml", "0.1", "110", "4");
    let c10 = check(&s10, "E1 10 %", 80);
    let ratio = c10 / c1;
    println!("E1: CoV(α) ratio 10 % / 1 % = {ratio:.2} (≈ 10 expected)");
    assert!((5.0..=20.0).contains(&ratio), "CoV(α) ratio {ratio:.2}, expected about 10");
}

/// E3 (two swimmers at d = 2, tail-end and head-centre distances) at 1 % noise.
#[test]
fn e3_reduced_recovers_alpha_and_noise() {
    let d = tempdir();
    let s = experiment(d.path(), "e3_01.toml", "0.01", "201", "2");
    check(&s, "E3 1 %", 40);
}
