//! How the surrogate sampler's cost grows with the number of model parameters (issue 26;
//! the table in docs/surrogate.md, "How many parameters"). Two families with exact answers
//! computed here, independently of the sampler:
//!
//! - linear-Gaussian, y = X θ + ε: 30 outputs, X with N(0, 1) entries (a fixed xoshiro
//!   stream), σ = 0.8 known, θ_i ~ N(0, 1.5²): the exact posterior and ln Z in closed form
//!   (`analytic_posterior`);
//! - a Rosenbrock chain (the "hybrid Rosenbrock" of Pagani et al. 2022): θ_1 ~ N(0, 0.5²),
//!   θ_j ~ U(−4, 4) for j ≥ 2, outputs g_j = θ_j − θ_{j−1}² observed as 0 with σ = 0.3, so
//!   the posterior is θ_j | θ_{j−1} ~ N(θ_{j−1}², σ²) restricted to the box: curved, and
//!   each coordinate more skewed than the last. Its moments come from 10⁶ direct draws of the
//!   chain (rejecting those outside the box; Monte Carlo error ≤ 0.002 sd, far inside the
//!   harness's tolerances), ln Z = ln P(box) − (d − 1) ln 8 exactly.
//!
//! For d = 2, 4, 6, 8 each runs the surrogate sampler (every `[sampler.surrogate]` default:
//! the sized correction, `tolerance = 0.5`; N = 2000) and plain TMCMC with the paper's kernel (the cheapest plain
//! setting), and the harness checks the surrogate's moments and ln Z. The models cost
//! nothing, so the surrogate's wall time is what the emulator costs (fits, predictions and
//! the TMCMC on them); its predictions are counted.
//!
//! `cargo test --release --test surrogate_dimensions -- --ignored --nocapture` (about 10 min
//! on 2 cores) prints the table.

use pisces_core::{
    DataLikelihood, Dataset, DatasetMeta, ForwardModel, GaussianNoise, GroupValue, ModelError, OutputLayout, Posterior,
    ProductPrior, Univariate,
};
use pisces_harness::{Reference, Tolerances, check};
use pisces_models::toy::linear_gaussian::analytic_posterior;
use pisces_samplers::surrogate::SurrogateDiagnostics;
use pisces_samplers::{SampleSet, SamplerConfig, Silent, StepRecord};
use rand::{RngExt, SeedableRng};
use rand_distr::StandardNormal;
use rand_xoshiro::Xoshiro256PlusPlus;
use std::collections::BTreeMap;

const OUTPUTS: usize = 30;
const SIGMA_LINEAR: f64 = 0.8;
const PRIOR_SD: f64 = 1.5;
const SIGMA_CHAIN: f64 = 0.3;
const FIRST_SD: f64 = 0.5;
const BOX: f64 = 4.0;

#[derive(Debug)]
struct Linear(Vec<Vec<f64>>);

impl ForwardModel for Linear {
    fn param_names(&self) -> Vec<String> {
        names(self.0[0].len())
    }
    fn layout(&self) -> OutputLayout {
        OutputLayout { channels: vec!["y".into(); self.0.len()] }
    }
    fn evaluate(&self, p: &[f64]) -> Result<Vec<f64>, ModelError> {
        Ok(self.0.iter().map(|row| row.iter().zip(p).map(|(x, t)| x * t).sum()).collect())
    }
}

/// g_j = θ_j − θ_{j−1}², j = 2..d.
#[derive(Debug)]
struct Chain(usize);

impl ForwardModel for Chain {
    fn param_names(&self) -> Vec<String> {
        names(self.0)
    }
    fn layout(&self) -> OutputLayout {
        OutputLayout { channels: vec!["y".into(); self.0 - 1] }
    }
    fn evaluate(&self, p: &[f64]) -> Result<Vec<f64>, ModelError> {
        Ok((1..self.0).map(|j| p[j] - p[j - 1] * p[j - 1]).collect())
    }
}

fn names(d: usize) -> Vec<String> {
    (1..=d).map(|i| format!("theta{i}")).collect()
}

fn posterior(model: Box<dyn ForwardModel>, y: Vec<f64>, sigma: f64, priors: &[Univariate]) -> Posterior {
    let n = y.len();
    let data = Dataset::new(y, vec!["y".into(); n], DatasetMeta::default()).unwrap();
    let noise = GaussianNoise::known(&GroupValue::All(sigma), &Default::default(), &data).unwrap();
    let lik = DataLikelihood::new(model, Box::new(noise), data, std::path::Path::new("dimensions")).unwrap();
    let names = names(priors.len());
    let tables: BTreeMap<String, Univariate> = names.iter().cloned().zip(priors.iter().cloned()).collect();
    let prior = ProductPrior::from_tables(&tables, &names).unwrap();
    Posterior::new(Box::new(prior), Box::new(lik)).unwrap()
}

fn linear_problem(d: usize) -> (Posterior, Reference) {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(26 + d as u64);
    let design: Vec<Vec<f64>> =
        (0..OUTPUTS).map(|_| (0..d).map(|_| rng.sample::<f64, _>(StandardNormal)).collect()).collect();
    let truth: Vec<f64> = (0..d).map(|i| [1.0, -0.5, 0.25, 0.0, 0.75, -1.0, 0.5, -0.25][i]).collect();
    let y: Vec<f64> = design
        .iter()
        .map(|row| {
            row.iter().zip(&truth).map(|(x, t)| x * t).sum::<f64>()
                + SIGMA_LINEAR * rng.sample::<f64, _>(StandardNormal)
        })
        .collect();
    let exact =
        analytic_posterior(&design, &vec![SIGMA_LINEAR; OUTPUTS], &y, &vec![0.0; d], &vec![PRIOR_SD; d]).unwrap();
    let priors = vec![Univariate::Normal { mean: 0.0, sd: PRIOR_SD }; d];
    let reference = Reference {
        names: names(d),
        mean: exact.mean,
        cov: exact.cov,
        log_evidence: Some(exact.log_evidence),
        modes: None,
    };
    (posterior(Box::new(Linear(design)), y, SIGMA_LINEAR, &priors), reference)
}

fn chain_problem(d: usize) -> (Posterior, Reference) {
    let mut priors = vec![Univariate::Normal { mean: 0.0, sd: FIRST_SD }];
    priors.extend(vec![Univariate::Uniform { low: -BOX, high: BOX }; d - 1]);
    // Direct draws of the chain; those leaving the box are the mass the prior cuts off.
    let draws = 1_000_000;
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(2026);
    let (mut kept, mut sum, mut sum2) = (0usize, vec![0.0; d], vec![vec![0.0; d]; d]);
    let mut x = vec![0.0; d];
    'draw: for _ in 0..draws {
        x[0] = FIRST_SD * rng.sample::<f64, _>(StandardNormal);
        for j in 1..d {
            x[j] = x[j - 1] * x[j - 1] + SIGMA_CHAIN * rng.sample::<f64, _>(StandardNormal);
            if x[j].abs() > BOX {
                continue 'draw;
            }
        }
        kept += 1;
        for i in 0..d {
            sum[i] += x[i];
            for k in 0..d {
                sum2[i][k] += x[i] * x[k];
            }
        }
    }
    let n = kept as f64;
    let mean: Vec<f64> = sum.iter().map(|s| s / n).collect();
    let cov = (0..d).map(|i| (0..d).map(|k| sum2[i][k] / n - mean[i] * mean[k]).collect()).collect();
    let ln_z = (n / draws as f64).ln() - (d - 1) as f64 * (2.0 * BOX).ln();
    let reference = Reference { names: names(d), mean, cov, log_evidence: Some(ln_z), modes: None };
    (posterior(Box::new(Chain(d)), vec![0.0; d - 1], SIGMA_CHAIN, &priors), reference)
}

fn sampler(text: &str) -> Box<dyn SamplerConfig> {
    toml::from_str(&format!("type = \"tmcmc\"\nsamples = 2000\nseed = 1\n{text}")).unwrap()
}

/// One row of the table; whether the harness passed.
fn row(family: &str, d: usize, post: &Posterior, reference: &Reference) -> bool {
    let mut none = |_: usize, _: &SampleSet, _: &StepRecord| Ok(());
    let t = std::time::Instant::now();
    let r = sampler("[surrogate]\n").run(post, None, &Silent, &mut none).unwrap();
    let wall = t.elapsed().as_secs_f64();
    let plain = sampler("kernel = \"paper\"\n").run(post, None, &Silent, &mut none).unwrap();
    let report = check(&format!("{family} {d}-D"), &r, reference, &Tolerances::for_sampler(&r));
    println!("{report}");
    let d_: SurrogateDiagnostics = r.diagnostics.detail().unwrap();
    let c = d_.correction.as_ref().expect("a correction");
    let exact = d_.exact_runs;
    println!(
        "| {family} | {d} | {} + {} = {exact} | {} | {} | {:.1} % | {wall:.1} s | {:.0} | {:.1} µs | {:.0} % | {:.3} | {} |",
        d_.training_runs,
        c.model_runs,
        d_.refinements,
        plain.counts.evaluations,
        100.0 * exact as f64 / plain.counts.evaluations as f64,
        d_.emulator_calls as f64 / 1000.0,
        1e6 * wall / d_.emulator_calls as f64,
        100.0 * c.ess_fraction,
        r.log_evidence.unwrap().value - reference.log_evidence.unwrap(),
        if report.passed() { "pass" } else { "FAIL" },
    );
    report.passed()
}

#[test]
#[ignore = "minutes of emulator fitting; docs/surrogate.md (How many parameters)"]
fn surrogate_cost_against_dimension() {
    println!(
        "| problem | d | exact runs (training + correction) | refinements | plain TMCMC (paper kernel) | ratio | wall | emulator calls (thousands) | wall per call | correction ESS | ln Z − exact | harness |"
    );
    let mut failed = Vec::new();
    for d in [2, 4, 6, 8] {
        for (family, (post, reference)) in
            [("linear-Gaussian", linear_problem(d)), ("Rosenbrock chain", chain_problem(d))]
        {
            if !row(family, d, &post, &reference) {
                failed.push(format!("{family} {d}-D"));
            }
        }
    }
    assert!(failed.is_empty(), "the harness failed: {}", failed.join(", "));
}
