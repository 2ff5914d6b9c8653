//! Surrogate-accelerated TMCMC (`[sampler.surrogate]`) on analytic targets, through the
//! shared harness (the `pisces-harness` crate): moments within the harness's Monte Carlo tolerances
//! (4 batch-means standard errors), ln Z within 0.15 of the exact value, and at most 4 % of
//! the model evaluations of a plain TMCMC run with the same N (the paper's kernel, the
//! cheapest plain setting) with the default, sized correction, at most 10 % with the fixed one. Also, with either
//! correction: bit-identical output for 1 and 2 threads, byte-identical resume, and a
//! model the emulator cannot represent (a jump), where the exact correction must catch what
//! the uncorrected emulator gets wrong (the negative control).
//!
//! `cargo test --release --test surrogate -- --nocapture` prints the reports and ratios.

use pisces_core::{
    DataLikelihood, Dataset, DatasetMeta, ForwardModel, GaussianNoise, GroupValue, ModelError, OutputLayout, Posterior,
    ProductPrior, Univariate,
};
use pisces_harness::{Reference, Setup, Tolerances, check};
use pisces_models as _;
use pisces_samplers::driver::Checkpointing;
use pisces_samplers::surrogate::SurrogateDiagnostics;
use pisces_samplers::{RunResult, SampleSet, SamplerConfig, SamplerError, Silent, StepRecord};
use std::collections::BTreeMap;

/// The surrogate on top of the default (adaptive) TMCMC kernel, whose moves run on the
/// emulator and so cost no model runs, with every `[sampler.surrogate]` default (the sized
/// correction, `tolerance` = 0.5); naming the correction makes the table.
const SURROGATE: [&str; 1] = ["sampler.surrogate.correction=\"sized\""];

fn cost_of(r: &RunResult) -> pisces_samplers::Cost {
    r.diagnostics.summary.cost.expect("the surrogate sampler reports its cost")
}

/// The same with the fixed correction (`surrogate.correction = "fixed"`, 500 exact runs) and
/// the training tolerance it had (0.1).
const FIXED: [&str; 2] = ["sampler.surrogate.tolerance=0.1", "sampler.surrogate.correction=\"fixed\""];

/// One toy case with the defaults: harness checks, and exact runs ≤ 2 % of plain TMCMC's
/// evaluations (issue 26's goal; the runs are seeded, so the count is the same on every
/// machine). Measured 0.6 %, 0.3 %, 1.9 % and 1.6 % (the sized correction at tolerance 0.1
/// without its coefficient β: 0.7, 0.4, 3.7, 2.2 %; the fixed correction: 5.2, 2.3, 8.3,
/// 7.9 %).
fn toy_case(name: &str) {
    toy_case_with(name, &SURROGATE, 0.02);
}

/// One toy case with these overrides: harness checks, and exact runs at most `max_ratio`
/// of plain TMCMC's evaluations.
fn toy_case_with(name: &str, overrides: &[&str], max_ratio: f64) {
    let s = Setup::example(name, overrides);
    let r = s.run();
    assert_eq!(r.sampler, "tmcmc_surrogate");
    let report = check(&s.label, &r, &s.reference, &Tolerances::for_sampler(&r));
    println!("{report}");
    report.assert_passed();
    let plain = Setup::example(name, &["sampler.kernel=\"paper\""]).run();
    let cost = cost_of(&r);
    let ratio = cost.exact_runs as f64 / plain.counts.evaluations as f64;
    println!(
        "{name}: {} exact runs, plain TMCMC (paper kernel) {} evaluations: {:.1} %; plain TMCMC with the surrogate's \
         settings and stages: {} ({:.1} %)",
        cost.exact_runs,
        plain.counts.evaluations,
        100.0 * ratio,
        cost.plain_tmcmc_runs,
        100.0 * cost.exact_runs as f64 / cost.plain_tmcmc_runs as f64
    );
    assert!(ratio <= max_ratio, "{name}: {} exact runs is {:.1} % of plain TMCMC's", cost.exact_runs, 100.0 * ratio);
    assert_eq!(r.counts.evaluations, cost.exact_runs);
}

#[test]
fn surrogate_linear_gaussian_2d() {
    toy_case("linear_gaussian_2d");
}

#[test]
fn surrogate_linear_gaussian_4d_concentrated() {
    toy_case("linear_gaussian_4d");
}

#[test]
fn surrogate_banana() {
    toy_case("banana");
}

/// Both modes with the right weights (harness: ±0.05 on each mode's mass).
#[test]
fn surrogate_bimodal_mixture() {
    toy_case("mixture");
}

// ------------------------------------------ the fixed correction: the same checks, ≤ 10 %

#[test]
fn fixed_linear_gaussian_2d() {
    toy_case_with("linear_gaussian_2d", &FIXED, 0.10);
}

#[test]
fn fixed_linear_gaussian_4d_concentrated() {
    toy_case_with("linear_gaussian_4d", &FIXED, 0.10);
}

#[test]
fn fixed_banana() {
    toy_case_with("banana", &FIXED, 0.10);
}

#[test]
fn fixed_bimodal_mixture() {
    toy_case_with("mixture", &FIXED, 0.10);
}

/// A training budget that runs out is said in the warnings (the banana needs about 140
/// training runs; 30 run out), and a run within its budget says nothing of it.
#[test]
fn surrogate_says_when_the_training_budget_runs_out() {
    let budget = |r: &RunResult| r.diagnostics.summary.warnings.iter().any(|w| w.contains("max_training_runs"));
    let short = Setup::example("banana", &[&SURROGATE[..], &["sampler.surrogate.max_training_runs=30"]].concat()).run();
    let d: SurrogateDiagnostics = short.diagnostics.detail().expect("a surrogate run");
    assert!(d.training_runs >= 30 && budget(&short), "{:?}", short.diagnostics.summary.warnings);
    let within = Setup::example("linear_gaussian_2d", &SURROGATE).run();
    assert!(!budget(&within), "{:?}", within.diagnostics.summary.warnings);
}

// ------------------------------------------------------------ reproducibility and resume

fn run_in_pool(s: &Setup, threads: usize) -> RunResult {
    rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap().install(|| s.run())
}

/// The same seed gives the same bits for 1 and 2 threads (samples, ln L, ln Z, counts),
/// with either correction.
#[test]
fn surrogate_is_bit_identical_across_thread_counts() {
    for overrides in [&SURROGATE[..], &FIXED[..]] {
        thread_identity(&Setup::example("banana", &[overrides, &["sampler.samples=500"]].concat()));
    }
}

fn thread_identity(s: &Setup) {
    let a = run_in_pool(s, 1);
    let b = run_in_pool(s, 2);
    assert_eq!(a.posterior, b.posterior);
    assert_eq!(a.log_evidence.unwrap().value.to_bits(), b.log_evidence.unwrap().value.to_bits());
    assert_eq!(a.counts, b.counts);
    assert_eq!(a.steps, b.steps);
}

/// A run stopped after two steps and resumed from its checkpoint equals an uninterrupted
/// one, with either correction.
#[test]
fn surrogate_resume_is_identical() {
    for overrides in [&SURROGATE[..], &FIXED[..]] {
        resume_identity(&Setup::example("mixture", &[overrides, &["sampler.samples=500"]].concat()));
    }
}

fn resume_identity(s: &Setup) {
    let whole = s.run();
    let dir = tempfile::tempdir().unwrap();
    let cp = Checkpointing { dir: dir.path().to_path_buf(), fingerprint: "surrogate-test".into(), resume: false };
    let mut stop = |step: usize, _: &SampleSet, _: &StepRecord| {
        if step == 2 { Err(SamplerError::Failed("stop here".into())) } else { Ok(()) }
    };
    let e = s.sampler.run(&s.posterior, Some(&cp), &Silent, &mut stop).unwrap_err();
    assert!(e.to_string().contains("stop here"));
    let cp = Checkpointing { resume: true, ..cp };
    let mut none = |_: usize, _: &SampleSet, _: &StepRecord| Ok(());
    let resumed = s.sampler.run(&s.posterior, Some(&cp), &Silent, &mut none).unwrap();
    assert_eq!(whole.posterior, resumed.posterior);
    assert_eq!(whole.log_evidence, resumed.log_evidence);
    assert_eq!(whole.counts, resumed.counts);
    assert_eq!(whole.steps, resumed.steps);
}

// ------------------------------------------------------- a model the emulator cannot fit

/// g_i(θ) = θ + J·[a < θ < b] for 10 identical outputs: a narrow step up and down inside
/// the posterior's bulk, which a smooth emulator misses or smooths over.
#[derive(Debug)]
struct Jump;

const JUMP: f64 = 1.0;
const STEP: (f64, f64) = (0.25, 0.35);
/// The truth the data are made at (inside the step: the posterior has a hole there).
const THETA0: f64 = 0.3;

fn jump_model(t: f64) -> f64 {
    t + if t > STEP.0 && t < STEP.1 { JUMP } else { 0.0 }
}

impl ForwardModel for Jump {
    fn param_names(&self) -> Vec<String> {
        vec!["theta".into()]
    }
    fn layout(&self) -> OutputLayout {
        OutputLayout { channels: vec!["y".into(); 10] }
    }
    fn evaluate(&self, p: &[f64]) -> Result<Vec<f64>, ModelError> {
        Ok(vec![jump_model(p[0]); 10])
    }
}

const SIGMA: f64 = 0.3;
/// Data y = θ0 + e (the model without the step) with fixed N(0, 0.3²) noise values.
const NOISE: [f64; 10] = [0.21, -0.35, 0.08, 0.44, -0.12, -0.27, 0.05, 0.31, -0.18, 0.02];

fn jump_posterior() -> Posterior {
    let values: Vec<f64> = NOISE.iter().map(|e| jump_model(THETA0) - JUMP + e).collect();
    let data = Dataset::new(values, vec!["y".into(); 10], DatasetMeta::default()).unwrap();
    let noise = GaussianNoise::known(&GroupValue::All(SIGMA), &Default::default(), &data).unwrap();
    let lik = DataLikelihood::new(Box::new(Jump), Box::new(noise), data, std::path::Path::new("jump")).unwrap();
    let mut tables = BTreeMap::new();
    tables.insert("theta".to_string(), Univariate::Uniform { low: -2.0, high: 2.0 });
    let prior = ProductPrior::from_tables(&tables, &["theta".to_string()]).unwrap();
    Posterior::new(Box::new(prior), Box::new(lik)).unwrap()
}

/// The exact reference by quadrature (midpoint rule, 400 000 cells on the prior's [−2, 2]).
fn jump_reference() -> Reference {
    let (lo, hi, n) = (-2.0, 2.0, 400_000);
    let h = (hi - lo) / n as f64;
    let ln_l = |t: f64| -> f64 {
        let g = jump_model(t);
        NOISE
            .iter()
            .map(|e| {
                let z = (jump_model(THETA0) - JUMP + e - g) / SIGMA;
                -0.5 * z * z - (SIGMA * (2.0 * std::f64::consts::PI).sqrt()).ln()
            })
            .sum()
    };
    let pts: Vec<(f64, f64)> = (0..n).map(|i| lo + (i as f64 + 0.5) * h).map(|t| (t, ln_l(t))).collect();
    let max = pts.iter().map(|p| p.1).fold(f64::NEG_INFINITY, f64::max);
    let (mut z, mut m1, mut m2) = (0.0, 0.0, 0.0);
    for (t, l) in &pts {
        let w = (l - max).exp() * h / (hi - lo);
        z += w;
        m1 += w * t;
        m2 += w * t * t;
    }
    let mean = m1 / z;
    Reference {
        names: vec!["theta".into()],
        mean: vec![mean],
        cov: vec![vec![m2 / z - mean * mean]],
        log_evidence: Some(z.ln() + max),
        modes: None,
    }
}

fn jump_sampler(correct: bool, correction: &str) -> Box<dyn SamplerConfig> {
    // The fixed correction with the training tolerance it had (0.1), the sized one with the
    // default (0.5).
    let tolerance = if correction == "fixed" { "tolerance = 0.1\n" } else { "" };
    let text = format!(
        "type = \"tmcmc\"\nsamples = 2000\nseed = 5\n[surrogate]\n{tolerance}max_training_runs = 120\n\
         correct = {correct}\ncorrection = \"{correction}\"\n"
    );
    toml::from_str(&text).unwrap()
}

/// With the correction (either), the run either refuses (a clear error) or its answer
/// passes the harness (ln Z within 4 reported standard errors, a poor correction
/// flagged); without it (the negative control), the emulator's answer fails the harness.
#[test]
fn surrogate_jump_is_caught_by_the_correction() {
    let post = jump_posterior();
    let reference = jump_reference();
    let mut none = |_: usize, _: &SampleSet, _: &StepRecord| Ok(());
    let uncorrected = jump_sampler(false, "fixed").run(&post, None, &Silent, &mut none).unwrap();
    let bad = check("jump, correction off", &uncorrected, &reference, &Tolerances::for_sampler(&uncorrected));
    println!("{bad}");
    bad.assert_failed();
    for correction in ["fixed", "sized"] {
        jump_corrected(&post, &reference, correction);
    }
}

fn jump_corrected(post: &Posterior, reference: &Reference, correction: &str) {
    let mut none = |_: usize, _: &SampleSet, _: &StepRecord| Ok(());
    match jump_sampler(true, correction).run(post, None, &Silent, &mut none) {
        Ok(r) => {
            let d: SurrogateDiagnostics = r.diagnostics.detail().expect("a surrogate run");
            println!("correction: {:?}, refinements {}", d.correction, d.refinements);
            // ln Z within 4 of its reported standard errors (at least the harness's 0.15): a
            // correction with few effective samples must say how uncertain it is, and be right
            // within that (the sized one here: ESS 30 % after three refinements, se 0.5).
            let se = r.log_evidence.unwrap().std_error;
            let tol = Tolerances { log_evidence: (4.0 * se).max(0.15), ..Tolerances::for_sampler(&r) };
            let good = check(&format!("jump, {correction} correction"), &r, reference, &tol);
            println!("{good}");
            good.assert_passed();
            let frac = d.correction.as_ref().expect("a correction").ess_fraction;
            assert!(frac < 0.999, "the correction weights should show the emulator's error, ESS fraction {frac}");
            if frac < 0.8 {
                let w = d.warnings.join("; ");
                assert!(w.contains("effective sample size"), "a poor correction must be flagged: {w}");
            }
        }
        Err(e) => {
            let msg = e.to_string();
            println!("refused: {msg}");
            assert!(msg.contains("does not represent the model"), "{msg}");
        }
    }
}
