//! A user's own sampler, tested like ours (docs/toy-models.md, "Testing your own sampler").
//!
//! `PriorImportance` stands for a sampler written outside Pisces: it implements
//! `pisces_samplers::Sampler`, runs through the same driver, and the harness checks it on
//! the shipped toy problems — moments within 4 Monte Carlo standard errors (batch means),
//! ln Z within 0.15, mode weights within 0.05 — and, as the negative control, rejects the
//! same sampler with a bug.

use pisces_core::Posterior;
use pisces_harness::{Setup, Tolerances, check};
use pisces_samplers::{LogEvidence, Progress, RunDiagnostics, RunResult, SampleSet, Sampler, SamplerError, StepRecord};
use rand::RngExt;
use serde::{Deserialize, Serialize};

/// Importance sampling from the prior: draw `draws` prior samples, weight each by L(θ)^exponent,
/// and resample `samples` of them (systematic resampling in draw order, so copies of one
/// draw are neighbours, as the harness's batch-means standard error needs). With
/// `exponent = 1` this is the posterior and ln Z = ln mean L; any other exponent is a bug
/// (it samples a tempered posterior), which the harness must catch.
struct PriorImportance {
    draws: usize,
    samples: usize,
    exponent: f64,
    seed: u64,
}

/// One step does everything; the state is its result.
#[derive(Clone, Serialize, Deserialize)]
struct State {
    done: Option<(SampleSet, LogEvidence)>,
}

/// The step's diagnostics: the weights' effective sample size.
#[derive(Clone, Serialize, Deserialize)]
struct Ess {
    ess: f64,
}

/// A sampler of one's own records its diagnostics as `StepRecord::Other` (written to
/// `summary.json` as they serialise).
impl From<Ess> for StepRecord {
    fn from(e: Ess) -> Self {
        StepRecord::Other(serde_json::json!({ "ess": e.ess }))
    }
}

impl Sampler for PriorImportance {
    type State = State;
    type Diagnostics = Ess;

    fn name(&self) -> &'static str {
        "prior_importance"
    }

    fn init(&self, _: &Posterior, _: &dyn Progress) -> Result<State, SamplerError> {
        Ok(State { done: None })
    }

    fn step(&self, post: &Posterior, _: State, _: &dyn Progress) -> Result<(State, Ess), SamplerError> {
        let mut rng = pisces_core::rng::stream(self.seed, 0, 0);
        let thetas: Vec<Vec<f64>> = (0..self.draws).map(|_| post.sample_prior(&mut rng)).collect();
        let ln_l = post.ln_likelihood_batch(&thetas, &|| {});
        let top = ln_l.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        if !top.is_finite() {
            return Err(SamplerError::Failed("no prior draw has a finite likelihood".into()));
        }
        let w: Vec<f64> = ln_l.iter().map(|l| (self.exponent * (l - top)).exp()).collect();
        let (m, sum) = (self.draws as f64, w.iter().sum::<f64>());
        let sum2: f64 = w.iter().map(|x| x * x).sum();
        let mean_w = sum / m;
        // se of ln(mean w): the coefficient of variation of w over √M.
        let std_error = ((sum2 / m - mean_w * mean_w).max(0.0) / (m * mean_w * mean_w)).sqrt();
        let log_evidence = LogEvidence { value: self.exponent * top + mean_w.ln(), std_error };
        // Systematic resampling: one uniform offset, then every 1/N of the cumulative weight.
        let u: f64 = rng.random();
        let (mut picked, mut cum, mut i) = (Vec::with_capacity(self.samples), w[0], 0);
        for k in 0..self.samples {
            let target = (k as f64 + u) / self.samples as f64 * sum;
            while cum < target && i + 1 < w.len() {
                i += 1;
                cum += w[i];
            }
            picked.push(i);
        }
        let set = SampleSet {
            samples: picked.iter().map(|&i| thetas[i].clone()).collect(),
            ln_likelihood: picked.iter().map(|&i| ln_l[i]).collect(),
            ln_prior: picked.iter().map(|&i| post.ln_prior(&thetas[i])).collect(),
        };
        Ok((State { done: Some((set, log_evidence)) }, Ess { ess: sum * sum / sum2 }))
    }

    fn is_finished(&self, state: &State) -> bool {
        state.done.is_some()
    }

    fn step_samples(&self, state: &State) -> SampleSet {
        state.done.as_ref().map(|(s, _)| s.clone()).unwrap_or_default()
    }

    fn finish(&self, post: &Posterior, state: &State, ess: &[Ess], _: &[SampleSet]) -> Result<RunResult, SamplerError> {
        let (set, log_evidence) = state.done.clone().ok_or_else(|| SamplerError::Failed("not run".into()))?;
        Ok(RunResult {
            sampler: self.name().into(),
            names: post.names().to_vec(),
            posterior: set,
            log_evidence: Some(log_evidence),
            steps: ess.iter().cloned().map(StepRecord::from).collect(),
            diagnostics: RunDiagnostics::Other(serde_json::json!({ "ess": ess.last().map(|e| e.ess) })),
            counts: post.counts(),
            cost: None,
        })
    }
}

fn sampler(exponent: f64) -> PriorImportance {
    PriorImportance { draws: 200_000, samples: 2000, exponent, seed: 1 }
}

/// The correct sampler passes on the 2-D linear-Gaussian posterior (means, covariances,
/// ln Z) and on the bimodal mixture (also each mode's mass).
#[test]
fn user_sampler_passes_the_harness() {
    for problem in ["linear_gaussian_2d", "mixture"] {
        let s = Setup::example(problem, &[]);
        let run = s.run_sampler(&sampler(1.0));
        check(&s.label, &run, &s.reference, &Tolerances::for_sampler(&run)).assert_passed();
    }
}

/// Negative control: the same sampler with a bug (weights L^0.5, a posterior twice as wide
/// in variance) fails on the same problem, in its variances and its ln Z.
#[test]
fn user_sampler_with_a_bug_fails_the_harness() {
    let s = Setup::example("linear_gaussian_2d", &[]);
    let run = s.run_sampler(&sampler(0.5));
    let report = check(&s.label, &run, &s.reference, &Tolerances::for_sampler(&run));
    report.assert_failed();
    for name in ["var a", "var b", "ln Z"] {
        assert!(!report.get(name).passed(), "{name} should fail:\n{report}");
    }
}
