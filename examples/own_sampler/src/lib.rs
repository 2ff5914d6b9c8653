//! A sampler written outside Pisces: importance sampling from the prior, resampled to N
//! draws. `[sampler] type = "prior_importance"` in any configuration run by this crate's
//! binary (`my-pisces-sampler`); docs/plugins.md, "Your own sampler", walks through it.
//!
//! Three pieces make a sampler first-class, and none of them is an edit to Pisces:
//! - the sampler itself, [`PriorImportance`]: plain-data state and a step
//!   ([`pisces_samplers::Sampler`]), run by Pisces's driver (checkpoints, resume, observers);
//! - its options, [`PriorImportanceOptions`], registered as a `[sampler]` type
//!   (`#[typetag::serde]` on [`pisces_samplers::SamplerConfig`]);
//! - its records, [`Weights`] and [`ImportanceReport`], with the summary every sampler
//!   reports (progress lines, stage plots) and registered under its name for
//!   `summary.json` read back ([`pisces_samplers::register_records!`]).

use pisces_core::Posterior;
use pisces_samplers::config::{MemoryEstimate, sample_bytes};
use pisces_samplers::driver::{self, Checkpointing, Observer};
use pisces_samplers::{
    LogEvidence, Progress, RunDiagnostics, RunReport, RunResult, RunSummary, SampleSet, Sampler, SamplerConfig,
    SamplerError, StepRecord, StepReport, StepSummary,
};
use rand::RngExt;
use serde::{Deserialize, Serialize};

/// Below this many effective samples the result is flagged unreliable.
const MIN_ESS: f64 = 100.0;

/// `[sampler] type = "prior_importance"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PriorImportanceOptions {
    /// Prior draws M, each one likelihood evaluation.
    pub draws: usize,
    /// Posterior samples N resampled from them.
    pub samples: usize,
    pub seed: u64,
}

impl Default for PriorImportanceOptions {
    fn default() -> Self {
        PriorImportanceOptions { draws: 100_000, samples: 2000, seed: 1 }
    }
}

impl PriorImportanceOptions {
    fn check(&self) -> Result<(), SamplerError> {
        if self.draws < 2 {
            return Err(SamplerError::options("draws", format!("must be at least 2, got {}", self.draws)));
        }
        if self.samples < 2 {
            return Err(SamplerError::options("samples", format!("must be at least 2, got {}", self.samples)));
        }
        Ok(())
    }
}

/// Importance sampling from the prior: weight each of M prior draws by L(θ)^exponent and
/// resample N of them (systematic resampling in draw order, so that copies of a draw are
/// neighbours, as the harness's batch-means standard error needs). With exponent 1 this
/// samples the posterior and ln Z = ln mean L.
#[derive(Debug, Clone)]
pub struct PriorImportance {
    options: PriorImportanceOptions,
    exponent: f64,
}

impl PriorImportance {
    /// The sampler, options checked.
    pub fn new(options: PriorImportanceOptions) -> Result<Self, SamplerError> {
        options.check()?;
        Ok(PriorImportance { options, exponent: 1.0 })
    }

    /// The same with weights L^exponent: a tempered posterior, i.e. a sampler with a bug
    /// for any exponent but 1 (the harness's negative control must catch it).
    pub fn tempered(options: PriorImportanceOptions, exponent: f64) -> Result<Self, SamplerError> {
        Ok(PriorImportance { exponent, ..Self::new(options)? })
    }
}

/// One step does everything; the state is its result.
#[derive(Clone, Serialize, Deserialize)]
pub struct State {
    done: Option<(SampleSet, LogEvidence)>,
}

/// The step's record: the weights' effective sample size, the draws, ln Z.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Weights {
    pub ess: f64,
    pub draws: u64,
    pub log_evidence: f64,
}

/// One step from the prior (exponent 0) to the posterior (1): its ln S is ln Z.
impl StepReport for Weights {
    fn summary(&self) -> StepSummary {
        StepSummary {
            index: 1,
            exponent: Some(1.0),
            acceptance: None,
            ln_s: Some(self.log_evidence),
            evaluations: self.draws,
        }
    }
}

/// The run's record.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ImportanceReport {
    pub ess: f64,
    pub warnings: Vec<String>,
}

impl RunReport for ImportanceReport {
    fn summary(&self) -> RunSummary {
        RunSummary { warnings: self.warnings.clone(), ..Default::default() }
    }
}

pisces_samplers::register_records!("prior_importance", Weights, ImportanceReport);

impl Sampler for PriorImportance {
    type State = State;
    type Diagnostics = Weights;

    fn name(&self) -> &'static str {
        "prior_importance"
    }

    fn init(&self, _: &Posterior, _: &dyn Progress) -> Result<State, SamplerError> {
        Ok(State { done: None })
    }

    fn step(&self, post: &Posterior, _: State, progress: &dyn Progress) -> Result<(State, Weights), SamplerError> {
        let o = &self.options;
        let mut rng = pisces_core::rng::stream(o.seed, 0, 0);
        let thetas: Vec<Vec<f64>> = (0..o.draws).map(|_| post.sample_prior(&mut rng)).collect();
        progress.begin("importance sampling from the prior", o.draws as u64);
        let ln_l = post.ln_likelihood_batch(&thetas, &|| progress.advance(1));
        let top = ln_l.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        if !top.is_finite() {
            return Err(SamplerError::Failed("no prior draw has a finite likelihood".into()));
        }
        let w: Vec<f64> = ln_l.iter().map(|l| (self.exponent * (l - top)).exp()).collect();
        let (m, sum) = (o.draws as f64, w.iter().sum::<f64>());
        let sum2: f64 = w.iter().map(|x| x * x).sum();
        let mean_w = sum / m;
        // se of ln(mean w): the coefficient of variation of w over √M.
        let std_error = ((sum2 / m - mean_w * mean_w).max(0.0) / (m * mean_w * mean_w)).sqrt();
        let log_evidence = LogEvidence { value: self.exponent * top + mean_w.ln(), std_error };
        // Systematic resampling: one uniform offset, then every 1/N of the cumulative weight.
        let u: f64 = rng.random();
        let (mut picked, mut cum, mut i) = (Vec::with_capacity(o.samples), w[0], 0);
        for k in 0..o.samples {
            let target = (k as f64 + u) / o.samples as f64 * sum;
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
        let weights = Weights { ess: sum * sum / sum2, draws: o.draws as u64, log_evidence: log_evidence.value };
        progress.end(&format!("ESS {:.0} of {} prior draws, ln Z {:.4}", weights.ess, o.draws, log_evidence.value));
        Ok((State { done: Some((set, log_evidence)) }, weights))
    }

    fn is_finished(&self, state: &State) -> bool {
        state.done.is_some()
    }

    fn step_samples(&self, state: &State) -> SampleSet {
        state.done.as_ref().map(|(s, _)| s.clone()).unwrap_or_default()
    }

    fn finish(
        &self,
        post: &Posterior,
        state: &State,
        steps: &[Weights],
        _: &[SampleSet],
    ) -> Result<RunResult, SamplerError> {
        let (set, log_evidence) = state.done.clone().ok_or_else(|| SamplerError::Failed("not run".into()))?;
        let ess = steps.last().map_or(0.0, |w| w.ess);
        let mut warnings = Vec::new();
        if ess < MIN_ESS {
            warnings.push(format!(
                "only {ess:.1} effective prior draws: the prior is far wider than the posterior; raise `draws`"
            ));
        }
        Ok(RunResult {
            sampler: self.name().into(),
            names: post.names().to_vec(),
            posterior: set,
            log_evidence: Some(log_evidence),
            steps: steps.iter().map(StepRecord::new).collect(),
            diagnostics: RunDiagnostics::new(&ImportanceReport { ess, warnings }),
            counts: post.counts(),
        })
    }
}

#[typetag::serde(name = "prior_importance")]
impl SamplerConfig for PriorImportanceOptions {
    fn name(&self) -> &'static str {
        "prior_importance"
    }
    fn seed(&self) -> u64 {
        self.seed
    }
    fn set_seed(&mut self, seed: u64) {
        self.seed = seed;
    }
    fn validate(&self) -> Result<(), SamplerError> {
        self.check()
    }
    fn check_checkpoint(&self, cp: &Checkpointing) -> Result<Option<usize>, SamplerError> {
        driver::steps_done(cp, &PriorImportance::new(self.clone())?)
    }
    fn run(
        &self,
        post: &Posterior,
        checkpoint: Option<&Checkpointing>,
        progress: &dyn Progress,
        observer: &mut Observer,
    ) -> Result<RunResult, SamplerError> {
        driver::run(&PriorImportance::new(self.clone())?, post, checkpoint, progress, observer)
    }
    /// The M prior draws and their ln L, then N samples in the usual four copies.
    fn memory_estimate(&self, dim: usize) -> MemoryEstimate {
        let (sample, text) = sample_bytes(dim);
        MemoryEstimate {
            bytes: self.draws as f64 * sample + self.samples as f64 * (4.0 * sample + text),
            fields: format!("`draws` + `samples` = {} + {}", self.draws, self.samples),
        }
    }
    /// At most N distinct draws (fewer when the weights are uneven: copies of one draw).
    fn distinct_draws(&self) -> usize {
        self.samples.min(self.draws)
    }
    fn clone_box(&self) -> Box<dyn SamplerConfig> {
        Box::new(self.clone())
    }
}
