//! Simulation-based calibration (`pisces_harness::sbc`) of TMCMC, Metropolis and the surrogate
//! sampler on the linear-Gaussian toy (examples/toy/linear_gaussian_2d.toml) with its noise
//! σ estimated (prior U(0.2, 1)), so that the replicates draw model and noise parameters;
//! and the negative control: TMCMC's posterior samples shrunk toward their mean by 0.7,
//! which must fail.
//!
//! How R and the threshold were chosen. Each parameter's ranks (among L = 99 draws) are
//! binned into B = 10 bins and tested by chi-square (9 dof); the check passes when every
//! p-value is at least α = 0.001 and both coverages lie within 4 standard errors of 50 % and
//! 90 % (se = sqrt(p(1 − p)/R)). With a sampler that is exactly calibrated, a false alarm
//! has probability ≤ 0.1 % per parameter, about 1 % over the 9 p-values of this file (the
//! 4-se coverage bands add ~6e-5 each). Against the negative control's alternative (a
//! Gaussian posterior 0.7× too narrow: u = Φ(z/0.7)), a simulation of the test (200 trials
//! each, /tmp scratch script, Python) gave power 0.43 at R = 100, 0.91 at R = 200 and 1.00
//! (100/100) at R = 400, while a sampler 10 % too narrow fails only ~5 % of the time at
//! R = 400 — so R = 400 separates a broken sampler from a slightly imperfect one. The
//! seeds are fixed, so the outcome is deterministic; the numbers above say how likely a
//! seed would have been to mislead. All four checks take about 20 s in release.
//!
//! `cargo test --release -p pisces-harness --test sbc -- --nocapture` prints the tables.

use pisces_core::Posterior;
use pisces_harness::Tables;
use pisces_harness::sbc::{Calibration, PosteriorSampler, SbcOptions, Simulator, calibrate_sampler};
use pisces_samplers::driver::Checkpointing;
use pisces_samplers::{RunResult, SamplerConfig, SamplerError};

const R: u64 = 400;
const DRAWS: usize = 99;
const BINS: usize = 10;
const ALPHA: f64 = 1e-3;
const SEED: u64 = 2026;

/// The toy with σ estimated, plus `sets`; its simulator and sampler.
fn problem(sets: &[&str]) -> (Simulator, Box<dyn SamplerConfig>) {
    let path = pisces_harness::examples_dir().join("linear_gaussian_2d.toml");
    let mut all = vec![
        "noise={ type = \"gaussian\" }",
        "prior.sigma={ type = \"uniform\", low = 0.2, high = 1.0 }",
        "sampler.samples=500",
    ];
    all.extend(sets);
    let t = Tables::from_file(&path, &all);
    let sim = Simulator::from_config(&t.problem, &t.ctx).unwrap();
    assert_eq!(sim.names(), ["a", "b", "sigma"]);
    (sim, t.sampler.expect("a [sampler] table"))
}

fn calibration(label: &str, sim: &Simulator, sampler: &dyn PosteriorSampler) -> Calibration {
    let c = calibrate_sampler(sim, sampler, SbcOptions { seed: SEED, draws: DRAWS }, R, BINS)
        .unwrap_or_else(|e| panic!("{label}: {e}"));
    println!("{}", c.report(label));
    c
}

fn assert_calibrated(label: &str, c: &Calibration) {
    let failures = c.failures(ALPHA, 4.0);
    assert!(failures.is_empty(), "{label}: {}", failures.join("; "));
}

#[test]
fn tmcmc_is_calibrated() {
    let (sim, sampler) = problem(&[]);
    assert_calibrated("tmcmc", &calibration("tmcmc", &sim, &sampler));
}

#[test]
fn metropolis_is_calibrated() {
    let (sim, sampler) =
        problem(&["sampler={ type = \"metropolis\", chains = 4, iterations = 2000, burn_in = 1000, seed = 1 }"]);
    assert_calibrated("metropolis", &calibration("metropolis", &sim, &sampler));
}

#[test]
fn surrogate_tmcmc_is_calibrated() {
    // The sized correction (the default) ends with at least `correction_min` distinct
    // samples, which must cover the L = 99 draws.
    let (sim, sampler) = problem(&["sampler.surrogate.tolerance=0.1", "sampler.surrogate.correction_min=100"]);
    assert_calibrated("surrogate", &calibration("surrogate", &sim, &sampler));
}

/// A sampler that is wrong on purpose: its samples shrunk toward their mean by `factor`.
struct Shrunk {
    inner: Box<dyn SamplerConfig>,
    factor: f64,
}

impl PosteriorSampler for Shrunk {
    fn sample(&self, post: &Posterior, seed: u64, cp: Option<&Checkpointing>) -> Result<RunResult, SamplerError> {
        let mut r = self.inner.sample(post, seed, cp)?;
        let n = r.posterior.samples.len() as f64;
        for p in 0..r.names.len() {
            let mean = r.posterior.samples.iter().map(|s| s[p]).sum::<f64>() / n;
            for s in &mut r.posterior.samples {
                s[p] = mean + self.factor * (s[p] - mean);
            }
        }
        Ok(r)
    }

    fn n_samples(&self) -> usize {
        self.inner.n_samples()
    }
}

#[test]
fn shrunk_posteriors_fail_the_negative_control() {
    let (sim, sampler) = problem(&[]);
    let c = calibration("tmcmc shrunk by 0.7", &sim, &Shrunk { inner: sampler, factor: 0.7 });
    for p in &c.parameters {
        let pv = p.p_value.unwrap();
        assert!(pv < ALPHA, "`{}`: the shrunk sampler passed, p = {pv}: {:?}", p.name, p.histogram);
        // Too narrow: the truth falls outside the 90 % interval far more often than 10 %.
        assert!(p.coverage_90 < 0.9 - 4.0 * c.coverage_90_se, "`{}`: 90% coverage {}", p.name, p.coverage_90);
        // The ∪ shape: the outer bins hold more than the 99 % band allows.
        assert!(p.histogram[0] + p.histogram[BINS - 1] > 2 * c.band_99[1], "`{}`: {:?}", p.name, p.histogram);
    }
}
