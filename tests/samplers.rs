//! Every sampler on analytic targets, through the one shared harness (the `pisces-harness`
//! crate, harness/).
//!
//! Problems are the configurations in examples/toy (the same files `pisces run` takes);
//! the exact answers come from `pisces_models::toy::analytic` of the same tables.
//! Seeds are fixed, so every number printed here is reproducible; tolerances and their
//! Monte Carlo derivation are described in the harness crate (harness/src/lib.rs) and at each test.
//! `cargo test --release --test samplers -- --nocapture` prints the reports.

use pisces_harness::{Check, EssMethod, Reference, Report, Setup, Tolerances, check, evidence_check, mc_se};
use pisces_models as _;
use pisces_samplers::evidence::bridge_sampling;

/// The Metropolis sampler table used on the toy problems: 4 chains of 5000 kept draws after
/// 3000 adaptive burn-in iterations (about 20 000 draws, ESS ≈ 2000–5000 in 2-6 dimensions).
const METROPOLIS: &str =
    "sampler={ type = \"metropolis\", chains = 4, iterations = 5000, burn_in = 3000, block = 1000, seed = 3 }";

// ---------------------------------------------------------------- TMCMC, linear-Gaussian

/// TMCMC, 2-D linear-Gaussian posterior, N = 2000: means and covariances within 4 MC se
/// (batch means), ln Z within 0.15 of the exact value.
#[test]
fn tmcmc_linear_gaussian_2d() {
    let s = Setup::example("linear_gaussian_2d", &[]);
    let r = s.run_and_check();
    r.assert_passed();
    let lz = r.get("ln Z");
    println!("tmcmc 2-D: ln Z error {:+.4} ({:+.2} reported se)", lz.error(), lz.z().unwrap());
}

/// The same in 6 dimensions (design from a CSV file).
#[test]
fn tmcmc_linear_gaussian_6d() {
    let s = Setup::example("linear_gaussian_6d", &[]);
    let r = s.run_and_check();
    r.assert_passed();
    let lz = r.get("ln Z");
    println!("tmcmc 6-D: ln Z error {:+.4} ({:+.2} reported se)", lz.error(), lz.z().unwrap());
}

// ----------------------------------------------------------- Metropolis, linear-Gaussian

/// Adaptive Metropolis on the 2-D and 6-D linear-Gaussian posteriors: means and
/// covariances within 4 MC se (Stan multi-chain ESS of each statistic).
#[test]
fn metropolis_linear_gaussian_2d_and_6d() {
    for name in ["linear_gaussian_2d", "linear_gaussian_6d"] {
        let s = Setup::example(name, &[METROPOLIS]);
        let r = s.run_and_check();
        r.assert_passed();
        assert!(r.checks.iter().all(|c| c.name != "ln Z"), "Metropolis makes no evidence estimate");
    }
}

// -------------------------------------------------------------------- bridge sampling

/// The second evidence estimator, bridge sampling from posterior samples, on the 2-D and
/// 6-D linear-Gaussian problems, from TMCMC's and from Metropolis's samples: within 0.15
/// of the exact ln Z (the same budget as TMCMC's own estimate at N = 2000).
#[test]
fn bridge_sampling_linear_gaussian() {
    let mut report = Report::new("bridge sampling", "bridge");
    for name in ["linear_gaussian_2d", "linear_gaussian_6d"] {
        for (label, overrides) in [("tmcmc", vec![]), ("metropolis", vec![METROPOLIS])] {
            let s = Setup::example(name, &overrides);
            let run = s.run();
            let est = bridge_sampling(&s.posterior, &run.posterior, 17)
                .unwrap_or_else(|e| panic!("{name}: bridge sampling on {label} samples failed: {e}"));
            report.checks.push(evidence_check(
                &format!("{name} ({label})"),
                est,
                s.reference.log_evidence.unwrap(),
                0.15,
            ));
        }
    }
    report.assert_passed();
}

// ------------------------------------------------------------------------- bimodal target

/// TMCMC on the two-component mixture: both modes found, each with its exact posterior
/// mass within 0.05; the moments (which depend on the mode weights) within 4 MC se.
#[test]
fn tmcmc_finds_both_modes_with_the_right_weights() {
    let s = Setup::example("mixture", &[]);
    let r = s.run_and_check();
    r.assert_passed();
    let modes = s.reference.modes.as_ref().unwrap();
    assert_eq!(modes.weights.len(), 2);
    for b in 0..2 {
        assert!(r.get(&format!("mode {} weight", b + 1)).estimate > 0.1, "mode {} was lost", b + 1);
    }
}

// ------------------------------------------------------------------------- banana target

/// Banana (a = 1, b = 1.5, c = 1): TMCMC and Metropolis moments.
///
/// Tolerance k = 5 se instead of 4: Var θ₂ = c² + 2a⁴b² is a function of E θ₁⁴, so the
/// statistics (θ₂ − θ̄₂)² have heavy tails (θ₂ ≈ b θ₁²: E g² involves E θ₁⁸ = 105 a⁸) and
/// their sample variance, hence the se itself, converges slowly; random-walk proposals
/// also mix slowly along the curved ridge, so batch-means/ESS estimates of se are
/// themselves less reliable than on Gaussian targets.
#[test]
fn banana_tmcmc_and_metropolis_moments() {
    for overrides in [vec![], vec![METROPOLIS]] {
        let s = Setup::example("banana", &overrides);
        let run = s.run();
        let mut tol = Tolerances::for_sampler(&run);
        tol.k_sigma = 5.0;
        check(&s.label, &run, &s.reference, &tol).assert_passed();
    }
}

// ------------------------------------------------------------------- negative controls

/// The harness must reject wrong answers, or it validates nothing:
/// (a) the exact reference with one mean shifted by 10 MC se fails exactly that check;
/// (b) the posterior of another problem (σ = 0.35 instead of 0.5) fails;
/// (c) a crippled TMCMC (one tempering stage straight to q = 1, N = 200, one Metropolis
///     step per sample: essentially resampled prior draws) fails the moment checks;
/// (d) a crippled Metropolis (20 iterations from the prior, no burn-in) fails.
#[test]
fn negative_controls_fail() {
    let s = Setup::example("linear_gaussian_2d", &[]);
    let run = s.run();
    let tol = Tolerances::for_sampler(&run);
    let good = check("correct reference", &run, &s.reference, &tol);
    good.assert_passed();

    // (a) shift the mean of `b` by 10 se.
    let se = good.get("mean b").se.unwrap();
    let mut shifted: Reference = s.reference.clone();
    shifted.mean[1] += 10.0 * se;
    let bad = check("reference mean b + 10 se", &run, &shifted, &tol);
    bad.assert_failed();
    let failed: Vec<&str> = bad.failures().iter().map(|c| c.name.as_str()).collect();
    assert_eq!(failed, vec!["mean b"], "only the shifted check may fail");

    // (b) the posterior for a different noise level.
    let other = s.reference_with(&["noise.sigma=0.35"]);
    check("reference for sigma = 0.35", &run, &other, &tol).assert_failed();

    // (c) crippled TMCMC, on the 6-D problem.
    let s6 = Setup::example(
        "linear_gaussian_6d",
        &["sampler.samples=200", "sampler.target_cov=1e12", "sampler.kernel=\"paper\"", "sampler.max_chain_length=1"],
    );
    let crippled = s6.run();
    assert_eq!(crippled.steps.len(), 1, "the crippled TMCMC should take a single stage");
    check(&s6.label, &crippled, &s6.reference, &Tolerances::for_sampler(&crippled)).assert_failed();

    // (d) crippled Metropolis.
    let sm = Setup::example(
        "linear_gaussian_6d",
        &["sampler={ type = \"metropolis\", chains = 4, iterations = 20, burn_in = 0, block = 20, seed = 3 }"],
    );
    let crippled = sm.run();
    check(&sm.label, &crippled, &sm.reference, &Tolerances::for_sampler(&crippled)).assert_failed();
}

// --------------------------------------------------- replicated runs: calibration of se

/// 20 TMCMC runs (seeds 1–20) of the 2-D linear-Gaussian problem.
fn twenty_seeds() -> (Setup, Vec<pisces_samplers::RunResult>) {
    let s = Setup::example("linear_gaussian_2d", &[]);
    let runs = (1..=20u64)
        .map(|seed| {
            let mut cfg = s.sampler.clone();
            cfg.set_seed(seed);
            s.run_with(cfg.as_ref())
        })
        .collect();
    (s, runs)
}

/// Over 20 seeds the exact ln Z lies within two reported standard errors of TMCMC's
/// estimate in at least 16 runs. (With a calibrated se the count is Binomial(20, 0.954):
/// P(count < 16) ≈ 0.2 %; a se too small by a factor 2 gives coverage 68 %, and P(count ≥ 16) ≈ 19 %.)
#[test]
fn tmcmc_evidence_se_covers_the_truth() {
    let (s, runs) = twenty_seeds();
    let truth = s.reference.log_evidence.unwrap();
    let checks: Vec<Check> =
        runs.iter().map(|r| evidence_check("ln Z", r.log_evidence.unwrap(), truth, f64::INFINITY)).collect();
    let covered = checks.iter().filter(|c| c.error().abs() <= 2.0 * c.se.unwrap()).count();
    let max_err = checks.iter().map(|c| c.error().abs()).fold(0.0, f64::max);
    let rms_err = (checks.iter().map(|c| c.error().powi(2)).sum::<f64>() / 20.0).sqrt();
    let mean_se = checks.iter().map(|c| c.se.unwrap()).sum::<f64>() / 20.0;
    for (seed, c) in (1..).zip(&checks) {
        println!("seed {seed:2}: ln Z error {:+.4}, se {:.4}, z {:+.2}", c.error(), c.se.unwrap(), c.z().unwrap());
    }
    println!(
        "coverage: truth within 2 se in {covered}/20 runs; max |error| {max_err:.4}, rms error {rms_err:.4}, mean se {mean_se:.4}"
    );
    assert!(covered >= 16, "truth within 2 se in only {covered}/20 runs");
    // The se must not be uselessly large either: the errors' spread matches it.
    assert!(rms_err > 0.5 * mean_se && rms_err < 2.0 * mean_se, "rms error {rms_err} vs mean se {mean_se}");
}

/// The harness's own TMCMC se of the posterior means (batch means, see harness docs) is
/// calibrated: over 20 seeds × 2 means, |error| ≤ 2 se in at least 34 of 40 cases
/// (expected ≈ 38 for a calibrated se; P(< 34) ≈ 0.2 % under Binomial(40, 0.954)).
#[test]
fn tmcmc_mean_standard_errors_are_calibrated() {
    let (s, runs) = twenty_seeds();
    let mut covered = 0;
    let mut z = Vec::new();
    for r in &runs {
        let rep = check("seed", r, &s.reference, &Tolerances::for_sampler(r));
        for name in ["mean a", "mean b"] {
            let c = rep.get(name);
            z.push(c.z().unwrap());
            covered += usize::from(c.error().abs() <= 2.0 * c.se.unwrap());
        }
    }
    let rms_z = (z.iter().map(|v| v * v).sum::<f64>() / z.len() as f64).sqrt();
    println!("batch-means se of TMCMC means: {covered}/40 within 2 se, rms z {rms_z:.2} (1 if calibrated)");
    assert!(covered >= 34, "only {covered}/40 mean errors within 2 se: the harness se is too small");
    // A se much too large would make every moment check toothless.
    assert!(rms_z > 0.4, "rms z = {rms_z}: the harness se is far too conservative");
}

/// Inflation-based se: a stated inflation factor is applied as documented.
#[test]
fn inflation_se_scales_as_stated() {
    let x: Vec<f64> = (0..1000).map(|i| ((i * 7919) % 1000) as f64 / 1000.0).collect();
    let a = mc_se(&x, EssMethod::Inflation(1.0));
    let b = mc_se(&x, EssMethod::Inflation(4.0));
    assert!((b / a - 2.0).abs() < 1e-12);
}

// ------------------------------------------------------------------- model comparison

/// Nested polynomial classes (degrees 1–3; data from a degree-2 polynomial): each class's
/// TMCMC log-evidence within 0.15 of the exact one, and `compare` on those estimates picks
/// degree 2 with the exact posterior model probabilities to within what the 0.15 allows.
#[test]
fn model_comparison_picks_the_true_polynomial_degree() {
    use pisces_samplers::{Candidate, compare};
    let mut report = Report::new("polynomial classes", "tmcmc");
    let mut estimated = Vec::new();
    let mut exact = Vec::new();
    for k in 1..=3 {
        let s = Setup::example(&format!("polynomial_{k}"), &[]);
        let run = s.run();
        let truth = s.reference.log_evidence.unwrap();
        let est = run.log_evidence.unwrap();
        report.checks.push(evidence_check(&format!("ln Z degree {k}"), est, truth, 0.15));
        let name = format!("degree {k}");
        estimated.push(Candidate { name: name.clone(), log_evidence: est, prior_probability: 1.0 });
        let exact_ev = pisces_samplers::LogEvidence { value: truth, std_error: 0.0 };
        exact.push(Candidate { name, log_evidence: exact_ev, prior_probability: 1.0 });
    }
    report.assert_passed();
    let c = compare(&estimated).unwrap();
    let e = compare(&exact).unwrap();
    assert_eq!(c.best, "degree 2");
    assert_eq!(e.best, "degree 2", "the data were made from a degree-2 polynomial");
    for (a, b) in c.rows.iter().zip(&e.rows) {
        println!(
            "{}: posterior probability {:.4} (exact {:.4})",
            a.name, a.posterior_probability, b.posterior_probability
        );
        // ln Z errors ≤ 0.15 each move a log Bayes factor by ≤ 0.3, a probability by ≤ ~0.08
        assert!((a.posterior_probability - b.posterior_probability).abs() < 0.1, "{}", a.name);
    }
}
