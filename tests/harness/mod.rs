//! The shared sampler harness: every sampler is validated the same way, on problems whose
//! answer is known exactly.
//!
//! 1. [`Setup::example`] / [`Setup::from_toml`]: a run configuration (a problem plus a
//!    `[sampler]` table, the format `pisces run` reads) becomes a built
//!    [`Posterior`], a [`SamplerConfig`] and the exact [`Reference`]
//!    (`pisces_models::toy::analytic` of the same problem tables). `--set`-style overrides
//!    (`"sampler.samples=500"`) are applied first.
//! 2. [`Setup::run`] runs the sampler through `SamplerConfig::run` (the driver).
//! 3. [`check`] compares the run with a reference and returns a [`Report`]: one [`Check`]
//!    per posterior mean, covariance entry, log-evidence and mode weight, each with its
//!    observed error, its Monte Carlo standard error and its tolerance.
//!
//! # Tolerances
//!
//! Moments: for a statistic g (θᵢ for a mean, (θᵢ − θ̄ᵢ)(θⱼ − θ̄ⱼ) for a covariance entry)
//! the Monte Carlo standard error of its sample average is se = sqrt(Var̂(g) / ESS_g) and
//! the tolerance is `k_sigma`·se (k = 4 by default: under a correct sampler and an exact
//! se, |error| > 4 se has probability 6e-5 per check). ESS_g comes from [`EssMethod`]:
//!
//! - Metropolis: Stan's multi-chain ESS of g over the split chains (the run's samples are
//!   its chains, concatenated in order; `diagnostics.chains` gives their number);
//! - TMCMC: batch means over the sample order. TMCMC emits each stage's chains in the
//!   order of their starting sample, so by induction every genealogical subtree (every
//!   stage-0 "Eve" lineage in particular) is a contiguous block of the final samples. The
//!   correlation between samples (chain states, resampling duplicates, shared ancestors)
//!   is therefore between neighbours in this order, and batch means over large contiguous
//!   batches capture it. We take the larger se of 20 and 40 batches. The batch-means se is
//!   itself uncertain (19 degrees of freedom: ±16 % relative), which k = 4 absorbs;
//!   `tmcmc_mean_standard_errors_are_calibrated` in tests/samplers.rs measures the
//!   coverage of this se over 20 seeds;
//! - `Inflation(f)`: ESS = N / f, a stated inflation factor.
//!
//! Log-evidence: an absolute tolerance (0.15 at N = 2000 for TMCMC by default); the
//! observed error is also given in units of the reported standard error.
//! Mode weights: the fraction of samples in each bin of [`ModeWeights`] against the exact
//! mass, absolute tolerance 0.05 (the binomial se at N = 2000 is ≤ 0.011, so 0.05 allows a
//! variance inflation up to ~20 for the mode-weight estimate, which TMCMC's weights set
//! early in the run, on few lineages).

#![allow(dead_code)]

use pisces_core::config::apply_overrides;
use pisces_core::{BuildContext, Posterior, ProblemConfig};
use pisces_models::toy::{self, Analytic, ModeWeights};
use pisces_samplers::diagnostics::{ess, split_chains};
use pisces_samplers::linalg::{mean, mean_var};
use pisces_samplers::{LogEvidence, RunResult, SamplerConfig, Silent};
use std::fmt;
use std::path::{Path, PathBuf};

/// The directory of the toy example configurations.
pub fn examples_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("examples").join("toy")
}

/// The exact answer a run is compared with.
#[derive(Debug, Clone, PartialEq)]
pub struct Reference {
    pub names: Vec<String>,
    pub mean: Vec<f64>,
    pub cov: Vec<Vec<f64>>,
    pub log_evidence: Option<f64>,
    pub modes: Option<ModeWeights>,
}

impl From<Analytic> for Reference {
    fn from(a: Analytic) -> Self {
        Reference { names: a.names, mean: a.mean, cov: a.cov, log_evidence: Some(a.log_evidence), modes: a.modes }
    }
}

/// A problem ready to sample: the posterior, the sampler, the exact reference.
#[derive(Debug)]
pub struct Setup {
    pub label: String,
    /// The configuration after overrides (problem and `[sampler]`).
    pub table: toml::Table,
    pub ctx: BuildContext,
    pub posterior: Posterior,
    pub sampler: SamplerConfig,
    pub reference: Reference,
}

impl Setup {
    /// A configuration given as TOML text; relative paths resolve against `base_dir`.
    pub fn from_toml(label: &str, text: &str, base_dir: &Path, overrides: &[&str]) -> Setup {
        let mut table: toml::Table = text.parse().unwrap_or_else(|e| panic!("{label}: not valid TOML: {e}"));
        let sets: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
        apply_overrides(&mut table, &sets).unwrap_or_else(|e| panic!("{label}: overrides: {e}"));
        let ctx = BuildContext::new(base_dir);
        let mut problem_table = table.clone();
        let sampler_value = problem_table.remove("sampler").unwrap_or_else(|| panic!("{label}: no [sampler] table"));
        let sampler: SamplerConfig = sampler_value.try_into().unwrap_or_else(|e| panic!("{label}: [sampler]: {e}"));
        sampler.validate().unwrap_or_else(|e| panic!("{label}: [sampler]: {e}"));
        let problem: ProblemConfig = toml::Value::Table(problem_table.clone())
            .try_into()
            .unwrap_or_else(|e| panic!("{label}: problem tables: {e}"));
        let posterior =
            problem.build(&ctx).unwrap_or_else(|e| panic!("{label}: building the posterior: {e}")).posterior;
        let reference: Reference =
            toy::analytic(&problem_table, &ctx).unwrap_or_else(|e| panic!("{label}: analytic reference: {e}")).into();
        assert_eq!(reference.names, posterior.names(), "{label}: reference and posterior parameters differ");
        Setup { label: label.to_string(), table, ctx, posterior, sampler, reference }
    }

    /// `examples/toy/NAME.toml` with overrides.
    pub fn example(name: &str, overrides: &[&str]) -> Setup {
        let path = examples_dir().join(format!("{name}.toml"));
        let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let label = if overrides.is_empty() { name.to_string() } else { format!("{name} [{}]", overrides.join(", ")) };
        Setup::from_toml(&label, &text, &examples_dir(), overrides)
    }

    /// The exact reference of this configuration with further overrides (e.g. the
    /// posterior for another σ, as a wrong reference for a negative control).
    pub fn reference_with(&self, overrides: &[&str]) -> Reference {
        let mut t = self.table.clone();
        t.remove("sampler");
        let sets: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
        apply_overrides(&mut t, &sets).unwrap();
        toy::analytic(&t, &self.ctx).unwrap().into()
    }

    /// Run the sampler (through the driver; no checkpoint, silent).
    pub fn run(&self) -> RunResult {
        self.run_with(&self.sampler)
    }

    /// Run another sampler configuration on this posterior.
    pub fn run_with(&self, sampler: &SamplerConfig) -> RunResult {
        let mut observer = |_: usize, _: &pisces_samplers::SampleSet, _: &pisces_samplers::StepRecord| Ok(());
        sampler
            .run(&self.posterior, None, &Silent, &mut observer)
            .unwrap_or_else(|e| panic!("{}: {} failed: {e}", self.label, sampler.name()))
    }

    /// Run and check against the reference with the default tolerances for the sampler.
    pub fn run_and_check(&self) -> Report {
        let result = self.run();
        check(&self.label, &result, &self.reference, &Tolerances::for_sampler(&result))
    }
}

/// How the effective sample size of a statistic is estimated.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum EssMethod {
    /// The samples are this many equal-length chains, concatenated: Stan's multi-chain ESS.
    Chains(usize),
    /// Batch means over the sample order, the larger se of these batch counts.
    BatchMeans(usize, usize),
    /// ESS = N / inflation.
    Inflation(f64),
}

/// What a check allows.
#[derive(Debug, Clone, PartialEq)]
pub struct Tolerances {
    /// Moments: |error| ≤ k_sigma · se.
    pub k_sigma: f64,
    pub ess: EssMethod,
    /// Absolute tolerance on the log-evidence (checked when the run and the reference have one).
    pub log_evidence: f64,
    /// Absolute tolerance on each mode weight.
    pub mode_weight: f64,
    /// Largest allowed |R̂ − 1| (samplers that report split R-hat).
    pub rhat: f64,
}

impl Tolerances {
    /// The defaults for a run: Stan ESS over Metropolis chains, batch means for TMCMC.
    pub fn for_sampler(result: &RunResult) -> Tolerances {
        let ess = match result.sampler.as_str() {
            "metropolis" => {
                EssMethod::Chains(result.diagnostics.chains().expect("metropolis reports `chains`"))
            }
            _ => EssMethod::BatchMeans(20, 40),
        };
        Tolerances { k_sigma: 4.0, ess, log_evidence: 0.15, mode_weight: 0.05, rhat: 0.05 }
    }
}

/// One comparison of an estimate with the exact value.
#[derive(Debug, Clone, PartialEq)]
pub struct Check {
    pub name: String,
    pub estimate: f64,
    pub exact: f64,
    /// Monte Carlo (or reported) standard error of the estimate, if known.
    pub se: Option<f64>,
    pub tolerance: f64,
}

impl Check {
    /// estimate − exact.
    pub fn error(&self) -> f64 {
        self.estimate - self.exact
    }
    /// The error in standard errors.
    pub fn z(&self) -> Option<f64> {
        self.se.filter(|s| *s > 0.0).map(|s| self.error() / s)
    }
    /// |error| ≤ tolerance; a NaN estimate or a non-finite tolerance (an se that could not
    /// be estimated) fails, so no check passes by default.
    pub fn passed(&self) -> bool {
        self.tolerance.is_finite() && self.error().abs() <= self.tolerance
    }
}

/// The checks of one run.
#[derive(Debug, Clone)]
pub struct Report {
    pub label: String,
    pub sampler: String,
    pub samples: usize,
    pub checks: Vec<Check>,
}

impl Report {
    pub fn passed(&self) -> bool {
        !self.checks.is_empty() && self.checks.iter().all(Check::passed)
    }
    pub fn failures(&self) -> Vec<&Check> {
        self.checks.iter().filter(|c| !c.passed()).collect()
    }
    /// The check of this name.
    pub fn get(&self, name: &str) -> &Check {
        self.checks.iter().find(|c| c.name == name).unwrap_or_else(|| panic!("{}: no check `{name}`", self.label))
    }
    /// Print the report and panic unless every check passed.
    pub fn assert_passed(&self) {
        println!("{self}");
        assert!(self.passed(), "{}: {} check(s) failed:\n{self}", self.label, self.failures().len());
    }
    /// Print the report and panic if it passed (negative controls).
    pub fn assert_failed(&self) {
        println!("{self}");
        assert!(
            !self.passed(),
            "{}: a negative control passed, so the harness cannot detect this error:\n{self}",
            self.label
        );
    }
}

impl fmt::Display for Report {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "== {} ({}, {} samples): {}",
            self.label,
            self.sampler,
            self.samples,
            if self.passed() { "PASS" } else { "FAIL" }
        )?;
        writeln!(
            f,
            "   {:<22} {:>12} {:>12} {:>11} {:>10} {:>10} {:>7}",
            "check", "estimate", "exact", "error", "se", "tolerance", "z"
        )?;
        for c in &self.checks {
            writeln!(
                f,
                "   {:<22} {:>12.5} {:>12.5} {:>11.2e} {:>10} {:>10.2e} {:>7} {}",
                c.name,
                c.estimate,
                c.exact,
                c.error(),
                c.se.map_or("-".into(), |s| format!("{s:.2e}")),
                c.tolerance,
                c.z().map_or("-".into(), |z| format!("{z:+.2}")),
                if c.passed() { "ok" } else { "FAIL" }
            )?;
        }
        Ok(())
    }
}

/// Standard error of the batch means estimate with `b` batches (the tail of
/// N mod b samples is dropped from the batching, not from the mean).
fn batch_means_se(x: &[f64], b: usize) -> f64 {
    let size = x.len() / b;
    let means: Vec<f64> = (0..b).map(|i| mean(&x[i * size..(i + 1) * size])).collect();
    (mean_var(&means).1 / b as f64).sqrt()
}

/// Monte Carlo standard error of the sample average of the series `g`.
pub fn mc_se(g: &[f64], method: EssMethod) -> f64 {
    let n = g.len();
    let iid = (mean_var(g).1 / n as f64).sqrt();
    match method {
        EssMethod::Inflation(f) => iid * f.sqrt(),
        // Never claim more precision than independent draws would give.
        EssMethod::BatchMeans(a, b) => batch_means_se(g, a).max(batch_means_se(g, b)).max(iid),
        EssMethod::Chains(c) => {
            let len = n / c;
            let chains: Vec<&[f64]> = (0..c).map(|i| &g[i * len..(i + 1) * len]).collect();
            let e = ess(&split_chains(&chains));
            if e.is_finite() && e > 0.0 { (mean_var(g).1 / e.min(n as f64)).sqrt() } else { f64::INFINITY }
        }
    }
}

/// Compare a run with the reference: means, covariance entries (upper triangle),
/// log-evidence (if both have one) and mode weights (if the reference has them).
pub fn check(label: &str, result: &RunResult, reference: &Reference, tol: &Tolerances) -> Report {
    let xs = &result.posterior.samples;
    let n = xs.len();
    let d = reference.mean.len();
    assert_eq!(result.names, reference.names, "{label}: run and reference parameters differ");
    assert!(n >= 40, "{label}: only {n} samples");
    let mut checks = Vec::new();
    let col = |i: usize| -> Vec<f64> { xs.iter().map(|x| x[i]).collect() };
    let means: Vec<f64> = (0..d).map(|i| mean(&col(i))).collect();
    for i in 0..d {
        let g = col(i);
        let se = mc_se(&g, tol.ess);
        checks.push(Check {
            name: format!("mean {}", reference.names[i]),
            estimate: means[i],
            exact: reference.mean[i],
            se: Some(se),
            tolerance: tol.k_sigma * se,
        });
    }
    for i in 0..d {
        for j in i..d {
            let g: Vec<f64> = xs.iter().map(|x| (x[i] - means[i]) * (x[j] - means[j])).collect();
            let se = mc_se(&g, tol.ess);
            let name = if i == j {
                format!("var {}", reference.names[i])
            } else {
                format!("cov {},{}", reference.names[i], reference.names[j])
            };
            checks.push(Check {
                name,
                estimate: mean(&g),
                exact: reference.cov[i][j],
                se: Some(se),
                tolerance: tol.k_sigma * se,
            });
        }
    }
    // A sampler that reports split R-hat must also say it converged: a moment check with an
    // ESS-based se alone passes an unconverged run, whose se is huge.
    if let Some(rhat) = result.diagnostics.max_rhat() {
        checks.push(Check {
            name: "max split R-hat".into(),
            estimate: rhat,
            exact: 1.0,
            se: None,
            tolerance: tol.rhat,
        });
    }
    if let (Some(est), Some(exact)) = (result.log_evidence, reference.log_evidence) {
        checks.push(evidence_check("ln Z", est, exact, tol.log_evidence));
    }
    if let Some(modes) = &reference.modes {
        let bins: Vec<usize> = xs.iter().map(|x| modes.bin(x[modes.axis])).collect();
        for (b, &w) in modes.weights.iter().enumerate() {
            let g: Vec<f64> = bins.iter().map(|&k| if k == b { 1.0 } else { 0.0 }).collect();
            let se = mc_se(&g, tol.ess);
            checks.push(Check {
                name: format!("mode {} weight", b + 1),
                estimate: mean(&g),
                exact: w,
                se: Some(se),
                tolerance: tol.mode_weight,
            });
        }
    }
    Report { label: label.to_string(), sampler: result.sampler.clone(), samples: n, checks }
}

/// A log-evidence estimate against the exact value, with an absolute tolerance.
pub fn evidence_check(name: &str, est: LogEvidence, exact: f64, tolerance: f64) -> Check {
    Check { name: name.to_string(), estimate: est.value, exact, se: Some(est.std_error), tolerance }
}
