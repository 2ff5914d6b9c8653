//! Crate-level TMCMC tests that need their own problem (failures, stage limit, the
//! coverage measurements of docs/evidence.md); moment and evidence accuracy on analytic
//! targets is checked by the shared harness in tests/samplers.rs.
mod common;

use common::{LinearGaussian, moments};
use pisces_samplers::driver::{self, no_observer};
use pisces_samplers::tmcmc::Kernel;
use pisces_samplers::{Silent, Tmcmc, TmcmcOptions};

fn run(problem: &LinearGaussian, opts: TmcmcOptions) -> pisces_samplers::RunResult {
    let post = problem.posterior();
    driver::run(&Tmcmc::new(opts).unwrap(), &post, None, &Silent, &mut no_observer()).unwrap()
}

/// Exploration: spread of ln Z over seeds against the reported standard errors.
#[test]
#[ignore]
fn explore_coverage() {
    let reps: u64 = std::env::var("REPS").ok().and_then(|v| v.parse().ok()).unwrap_or(20);
    let env = |k: &str, d: f64| std::env::var(k).ok().and_then(|v| v.parse::<f64>().ok()).unwrap_or(d);
    let base = TmcmcOptions {
        kernel: if env("PAPER", 1.0) > 0.0 { Kernel::Paper } else { Kernel::Adaptive },
        burn_in: env("BURN", 0.0) as usize,
        scale: env("SCALE", 0.2),
        adapt_scale: env("ADAPT", 0.0) > 0.0,
        target_acceptance: env("TACC", 0.5),
        target_cov: env("COV", 1.0),
        samples: env("N", 2000.0) as usize,
        max_chain_length: if env("MCL", 0.0) > 0.0 { Some(env("MCL", 0.0) as usize) } else { None },
        ..Default::default()
    };
    for (d, m) in [(2usize, env("M2", 10.0) as usize), (6, env("M6", 20.0) as usize)] {
        let p = LinearGaussian::new(d, m, env("SIGMA", 0.5), 3);
        let truth = p.ln_evidence();
        let mut errs = vec![];
        let mut ses = vec![];
        let mut rows = vec![];
        let mut accs = vec![];
        let mut mom = vec![];
        let mut evals = 0;
        for seed in 0..reps {
            let r = run(&p, TmcmcOptions { seed, ..base.clone() });
            let (am, ac) = p.posterior_moments();
            let (sm, sc) = moments(&r.posterior.samples);
            let worst_m = (0..d).map(|k| ((sm[k] - am[k]) / ac[k][k].sqrt()).abs()).fold(0.0, f64::max);
            let worst_v = (0..d).map(|k| (sc[k][k] / ac[k][k] - 1.0).abs()).fold(0.0, f64::max);
            mom.push((worst_m, worst_v));
            evals = r.counts.evaluations;
            let ev = r.log_evidence.unwrap();
            errs.push(ev.value - truth);
            ses.push(ev.std_error);
            let dg = &r.diagnostics;
            accs.push(dg["acceptance_mean"].as_f64().unwrap());
            rows.push((
                dg["std_error_iid"].as_f64().unwrap(),
                dg["std_error_parent"].as_f64().unwrap(),
                dg["stages"].as_u64().unwrap(),
                dg["eve_lineages"].as_u64().unwrap(),
            ));
        }
        let n = reps as f64;
        let mean_err = errs.iter().sum::<f64>() / n;
        let sd_err = (errs.iter().map(|e| (e - mean_err).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
        let rms_se = (ses.iter().map(|s| s * s).sum::<f64>() / n).sqrt();
        let cover = errs.iter().zip(&ses).filter(|(e, s)| e.abs() <= 2.0 * **s).count();
        let rms_iid = (rows.iter().map(|r| r.0 * r.0).sum::<f64>() / n).sqrt();
        let rms_par = (rows.iter().map(|r| r.1 * r.1).sum::<f64>() / n).sqrt();
        let cover_iid = errs.iter().zip(&rows).filter(|(e, r)| e.abs() <= 2.0 * r.0).count();
        let cover_par = errs.iter().zip(&rows).filter(|(e, r)| e.abs() <= 2.0 * r.1).count();
        let max_abs = errs.iter().fold(0.0f64, |a, e| a.max(e.abs()));
        println!(
            "d={d}: truth {truth:.4} mean err {mean_err:.4} sd err {sd_err:.4} max|err| {max_abs:.4} | eve se {rms_se:.4} cover {cover}/{reps} | iid se {rms_iid:.4} cover {cover_iid} | parent se {rms_par:.4} cover {cover_par} | stages {} lineages {} acc {:.3}",
            rows[0].2,
            rows[0].3,
            accs.iter().sum::<f64>() / n
        );
        println!(
            "   worst |mean err|/sd: max {:.3}, worst |var ratio - 1|: max {:.3}; evals {}",
            mom.iter().map(|m| m.0).fold(0.0, f64::max),
            mom.iter().map(|m| m.1).fold(0.0, f64::max),
            evals
        );
    }
}

/// Options that mix well enough for evidence work in several dimensions (see docs/evidence.md).
fn evidence_grade(seed: u64) -> TmcmcOptions {
    TmcmcOptions {
        seed,
        kernel: Kernel::Paper,
        burn_in: 20,
        adapt_scale: true,
        target_acceptance: 0.4,
        scale: 0.5,
        ..Default::default()
    }
}

fn coverage(p: &LinearGaussian, opts: impl Fn(u64) -> TmcmcOptions) -> (usize, f64) {
    let truth = p.ln_evidence();
    let mut covered = 0;
    let mut worst = 0.0f64;
    for seed in 0..20 {
        let ev = run(p, opts(seed)).log_evidence.unwrap();
        covered += usize::from((ev.value - truth).abs() <= 2.0 * ev.std_error);
        worst = worst.max((ev.value - truth).abs());
    }
    (covered, worst)
}

/// The reported standard error covers: over 20 seeds the analytic ln Z lies within 2
/// reported s.e. at least 16 times (measured: 19/20 in 2-D with default options, 18/20
/// in 6-D with evidence-grade options; fewer than 16 would have probability < 0.3 % for
/// an exact 95 % interval).
#[test]
#[cfg_attr(debug_assertions, ignore = "40 runs: slow without optimisation; run with --release")]
fn tmcmc_evidence_standard_error_covers() {
    let p2 = LinearGaussian::new(2, 10, 0.5, 3);
    let (c2, w2) = coverage(&p2, |seed| TmcmcOptions { seed, ..Default::default() });
    assert!(c2 >= 16, "2-D: {c2}/20 (worst error {w2})");
    let p6 = LinearGaussian::new(6, 6, 1.0, 3);
    let (c6, w6) = coverage(&p6, evidence_grade);
    assert!(c6 >= 16, "6-D: {c6}/20 (worst error {w6})");
}

/// Failed evaluations (θ₀ > 0.8) have weight 0, are counted per stage, and never reach
/// the posterior; BASIS-style chains of length 1 give N chains per stage.
#[test]
fn tmcmc_failures_and_chain_length_limit() {
    let p = LinearGaussian { fail_above: Some(0.8), ..LinearGaussian::new(2, 6, 0.5, 1) };
    let r = run(
        &p,
        TmcmcOptions { samples: 500, kernel: Kernel::Paper, max_chain_length: Some(1), seed: 2, ..Default::default() },
    );
    assert!(r.counts.failures > 0);
    assert!(r.posterior.ln_likelihood.iter().all(|v| v.is_finite()));
    assert!(r.posterior.samples.iter().all(|s| s[0] <= 0.8));
    let stage_failures: u64 = r.steps.iter().map(|s| s["failures"].as_u64().unwrap()).sum();
    let prior_failures = r.diagnostics["prior_stage"]["failures"].as_u64().unwrap();
    assert!(prior_failures > 0);
    assert_eq!(stage_failures + prior_failures, r.counts.failures);
    for s in &r.steps {
        assert_eq!(s["chains"].as_u64(), Some(500));
    }
}

/// `max_stages` reached before q = 1 is an error naming the option.
#[test]
fn tmcmc_max_stages_is_an_error() {
    let p = LinearGaussian::new(2, 10, 0.5, 3);
    let post = p.posterior();
    let e = driver::run(
        &Tmcmc::new(TmcmcOptions { samples: 200, max_stages: 1, ..Default::default() }).unwrap(),
        &post,
        None,
        &Silent,
        &mut no_observer(),
    )
    .unwrap_err();
    assert!(e.to_string().contains("max_stages"), "{e}");
}

#[test]
#[ignore]
fn explore_stages() {
    let p = LinearGaussian::new(6, 20, 0.5, 3);
    let r = run(&p, TmcmcOptions { seed: 1, ..Default::default() });
    for s in &r.steps {
        println!("{}", s);
    }
    let (m, c) = p.posterior_moments();
    let (sm, sc) = moments(&r.posterior.samples);
    for k in 0..6 {
        println!("{k}: mean {:.4} vs {:.4}; sd {:.4} vs {:.4}", sm[k], m[k], sc[k][k].sqrt(), c[k][k].sqrt());
    }
}
