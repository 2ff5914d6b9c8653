//! Crate-level TMCMC tests that need their own problem (failures, stage limit); moment and
//! evidence accuracy on analytic targets is checked by the shared harness in
//! tests/samplers.rs. The coverage measurements of docs/evidence.md are the example
//! `explore_tmcmc` (`cargo run --release -p pisces-samplers --example explore_tmcmc`).
use pisces_harness::LinearGaussian;
use pisces_samplers::driver::{self, no_observer};
use pisces_samplers::tmcmc::{Kernel, TmcmcDiagnostics, TmcmcStage};
use pisces_samplers::{Silent, Tmcmc, TmcmcOptions};

fn run(problem: &LinearGaussian, opts: TmcmcOptions) -> pisces_samplers::RunResult {
    let post = problem.posterior();
    driver::run(&Tmcmc::new(opts).unwrap(), &post, None, &Silent, &mut no_observer()).unwrap()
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
    let stages: Vec<TmcmcStage> = r.steps.iter().map(|s| s.detail().expect("a TMCMC stage")).collect();
    let stage_failures: u64 = stages.iter().map(|s| s.failures).sum();
    let d: TmcmcDiagnostics = r.diagnostics.detail().expect("TMCMC diagnostics");
    let prior_failures = d.prior_stage.failures;
    assert!(prior_failures > 0);
    assert_eq!(stage_failures + prior_failures, r.counts.failures);
    for s in stages {
        assert_eq!(s.chains, 500);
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
