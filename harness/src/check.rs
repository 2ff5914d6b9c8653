//! Comparing a run with an exact reference: Monte-Carlo-error tolerances (crate docs).

use crate::Reference;
use pisces_samplers::diagnostics::{ess, split_chains};
use pisces_samplers::linalg::{mean, mean_var};
use pisces_samplers::{LogEvidence, RunResult};
use std::fmt;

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
    /// The defaults with this ESS method: 4 se on moments, 0.15 on ln Z, 0.05 on mode
    /// weights and on |R̂ − 1|.
    pub fn new(ess: EssMethod) -> Tolerances {
        Tolerances { k_sigma: 4.0, ess, log_evidence: 0.15, mode_weight: 0.05, rhat: 0.05 }
    }

    /// The defaults for a run: Stan ESS over Metropolis chains, batch means (20 and 40
    /// batches) for TMCMC and any other sampler.
    pub fn for_sampler(result: &RunResult) -> Tolerances {
        Tolerances::new(match metropolis_chains(result) {
            Some(chains) => EssMethod::Chains(chains),
            None => EssMethod::BatchMeans(20, 40),
        })
    }
}

/// The number of chains a Metropolis run's samples are made of (`None` for other samplers).
fn metropolis_chains(result: &RunResult) -> Option<usize> {
    result.diagnostics.summary.chains
}

/// The run's largest split R-hat, for samplers that report one.
fn max_rhat(result: &RunResult) -> Option<f64> {
    result.diagnostics.summary.max_rhat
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
    /// An empty report, to which checks are pushed (e.g. [`evidence_check`]s of several runs).
    pub fn new(label: &str, sampler: &str) -> Report {
        Report { label: label.to_string(), sampler: sampler.to_string(), samples: 0, checks: Vec::new() }
    }
    /// Every check passed (and there is at least one).
    pub fn passed(&self) -> bool {
        !self.checks.is_empty() && self.checks.iter().all(Check::passed)
    }
    /// The checks that failed.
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
    if let Some(rhat) = max_rhat(result) {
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
