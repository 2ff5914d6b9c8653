//! Surrogate-accelerated TMCMC: the tempering runs on a kriging emulator of the model, the
//! emulator is refined by exact runs where its log-likelihood error matters, and an exact
//! importance correction at the end makes the answer exact in the limit.
//!
//! What is emulated is the expensive part of the likelihood ([`pisces_core::Factored`]):
//! a forward model's outputs as a function of the model parameters only, so noise
//! parameters never cause a model run; for an analytic target, ln L itself. Every
//! output shares one correlation function ([`gp::Kriging`]).
//!
//! A run:
//!
//! 1. **Design.** Draw the N prior samples of TMCMC's stage 0; run the model exactly at a
//!    space-filling (greedy maximin) subset of them; fit the emulator.
//! 2. **Stages.** Before each TMCMC stage, at the current samples: choose the next
//!    exponent q', bound the emulated log-likelihood's error at every sample
//!    (`NoiseModel::ln_likelihood_error` of the predictive sds) and scale it by q'. While the
//!    `quantile` of q'·error exceeds `tolerance`, add `batch` exact runs (greedy: largest
//!    error first, each pick lowering its neighbours' predictive variance), refit, repeat.
//!    Then one TMCMC stage on the emulated posterior. When the emulator changed since the
//!    samples were drawn, their weights carry the change, exp(q·(ln L_new − ln L_old)), so
//!    Σ ln S still telescopes to the evidence of the final emulated posterior (at q = 1 a
//!    changed emulator gives a stage that only re-weights and moves).
//! 3. **Correction.** At q = 1 with an emulator that needs no more runs: run the model at
//!    `correction_samples` final samples drawn without replacement (distinct model
//!    parameters once), weights w = L_exact/L_emulator; ln Z = Σ ln S + ln mean w, and the
//!    posterior is these samples resampled ∝ w (systematic resampling, in sample order).
//!    If the weights' effective sample size is below `min_correction_ess` of the samples,
//!    their exact runs join the training set and the last stage is repeated on the better
//!    emulator, at most `max_refinements` times; then a run whose correction still has
//!    fewer than `MIN_CORRECTION_ESS` effective samples fails instead of answering.
//!
//! Random streams: as TMCMC's (the stages run [`Tmcmc::step_with`]), plus
//! `stream(seed, stage, CORRECTION_STREAM)` for choosing the correction samples and
//! resampling. The emulator is rebuilt from the checkpointed training set and lengths,
//! and every parallel map collects in input order, so the output is bit-identical for any
//! number of threads and across `--resume`.

pub mod gp;

use crate::diagnostics::weight_stats;
use crate::sampler::{
    LogEvidence, Progress, RunDiagnostics, RunResult, SampleSet, Sampler, SamplerError, StepRecord, null_as_nan,
};
use crate::target::Target;
use crate::tmcmc::{Tmcmc, TmcmcDiagnostics, TmcmcOptions, TmcmcStage, TmcmcState, evidence_of, next_exponent_offset};
use gp::{Hyper, Kernel, Kriging};
use pisces_core::batch::par_map;
use pisces_core::rng::stream;
use pisces_core::{EvalCounts, Posterior, Stream};
use rand::RngExt;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicU64, Ordering};

pub use pisces_core::rng::CORRECTION_STREAM;
/// A correction with fewer effective samples than this, after every refinement, fails the run.
pub const MIN_CORRECTION_ESS: f64 = 50.0;
/// Most exact-run batches per stage (a stage that needs more goes on, and the next one refines).
const MAX_BATCHES_PER_STAGE: usize = 25;

/// Options of the emulator (`[sampler.surrogate]` inside a TMCMC `[sampler]` table).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SurrogateOptions {
    /// Exact runs of the initial design (unset: 5·(model parameters + 1), at least 10).
    pub initial_runs: Option<usize>,
    /// Refine until this quantile of q·(ln L error bound) over a stage's samples is at most
    /// `tolerance` (ln L units).
    pub tolerance: f64,
    /// The quantile of the stage's samples at which the error bound is taken.
    pub quantile: f64,
    /// Exact runs per refinement batch (run in parallel).
    pub batch: usize,
    /// Most exact runs used for training over the whole run (design and refinements).
    pub max_training_runs: usize,
    /// Final samples at which the model runs for the exact correction (at most N).
    pub correction_samples: usize,
    /// Least effective sample size of the correction weights, as a fraction of
    /// `correction_samples`, accepted without refining the emulator.
    pub min_correction_ess: f64,
    /// Most refinements after a poor correction before the run accepts or refuses.
    pub max_refinements: usize,
    /// The correlation function: "matern52" or "gaussian".
    pub kernel: Kernel,
    /// Apply the exact correction. `false` reports the emulator's posterior and evidence
    /// uncorrected (approximate, like X-TMCMC): for diagnostics only.
    pub correct: bool,
}

impl Default for SurrogateOptions {
    fn default() -> Self {
        SurrogateOptions {
            initial_runs: None,
            tolerance: 0.1,
            quantile: 0.95,
            batch: 8,
            max_training_runs: 1000,
            correction_samples: 500,
            min_correction_ess: 0.8,
            max_refinements: 3,
            kernel: Kernel::Matern52,
            correct: true,
        }
    }
}

impl SurrogateOptions {
    /// Check ranges; errors name the field.
    pub fn validate(&self) -> Result<(), SamplerError> {
        let f = |name: &str| format!("surrogate.{name}");
        if self.initial_runs.is_some_and(|n| n < 2) {
            return Err(SamplerError::options(f("initial_runs"), "must be at least 2"));
        }
        if !(self.tolerance.is_finite() && self.tolerance > 0.0) {
            return Err(SamplerError::options(
                f("tolerance"),
                format!("must be finite and > 0, got {}", self.tolerance),
            ));
        }
        if !(self.quantile > 0.0 && self.quantile <= 1.0) {
            return Err(SamplerError::options(f("quantile"), format!("must be in (0, 1], got {}", self.quantile)));
        }
        if self.batch < 1 {
            return Err(SamplerError::options(f("batch"), "must be at least 1"));
        }
        if self.max_training_runs < 2 {
            return Err(SamplerError::options(f("max_training_runs"), "must be at least 2"));
        }
        if self.correction_samples < 2 {
            return Err(SamplerError::options(f("correction_samples"), "must be at least 2"));
        }
        if !(self.min_correction_ess > 0.0 && self.min_correction_ess <= 1.0) {
            return Err(SamplerError::options(
                f("min_correction_ess"),
                format!("must be in (0, 1], got {}", self.min_correction_ess),
            ));
        }
        Ok(())
    }
}

/// What the exact correction found.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Correction {
    /// Final-stage sample indices the model ran at (ascending).
    pub indices: Vec<u32>,
    /// Their exact log-likelihoods (−∞ for a failed run).
    pub ln_likelihood: Vec<f64>,
    /// ln w = ln L_exact − ln L_emulator.
    pub ln_w: Vec<f64>,
    /// Distinct model-parameter vectors among them (the exact runs made).
    pub runs: usize,
    /// Kish effective sample size of the weights.
    pub ess: f64,
    /// ln mean w: the correction of ln Z.
    pub ln_mean_w: f64,
    /// Standard error of `ln_mean_w` (delta method: CoV(w)/sqrt(M)).
    pub std_error: f64,
}

/// The state between steps: TMCMC's state on the emulator plus the emulator's training set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SurrogateState {
    pub tmcmc: TmcmcState,
    /// Input normalisation of the model parameters (prior-sample mean and sd).
    pub center: Vec<f64>,
    pub scale: Vec<f64>,
    /// Training inputs (model parameters) and outputs.
    pub train_x: Vec<Vec<f64>>,
    pub train_y: Vec<Vec<f64>>,
    /// Model parameters whose exact run failed (not trained on, never picked again).
    pub failed_x: Vec<Vec<f64>>,
    /// Fitted ln correlation lengths.
    pub hyper: Hyper,
    /// Emulator predictions made.
    pub emulator_calls: u64,
    /// Refinements after a poor correction.
    pub refinements: usize,
    /// What plain TMCMC with the same N and tempering stages would have run.
    pub plain_equivalent: u64,
    /// Tempering stages (q increased).
    pub tempering_stages: usize,
    /// The accepted correction; the run is finished once it is set (or at q = 1 without one
    /// when `correct = false`).
    pub correction: Option<Correction>,
    pub done: bool,
}

/// What one step reports.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SurrogateStage {
    /// TMCMC stage index after the step.
    pub stage: usize,
    /// "tempering" (q increased), "reweight" (q unchanged, emulator refined) or "correction".
    pub kind: String,
    /// Exponent after the step.
    #[serde(deserialize_with = "null_as_nan::number")]
    pub q: f64,
    /// ln S of the stage (ln mean w for a correction).
    #[serde(deserialize_with = "null_as_nan::number")]
    pub ln_s: f64,
    /// Running log-evidence.
    #[serde(deserialize_with = "null_as_nan::number")]
    pub log_evidence: f64,
    /// Acceptance rate of the stage's moves (0 for a correction).
    #[serde(deserialize_with = "null_as_nan::number")]
    pub acceptance: f64,
    /// Exact runs made during the step, and over the run so far.
    pub exact_runs: u64,
    pub exact_runs_total: u64,
    /// Failed exact runs during the step.
    pub exact_failures: u64,
    /// Training-set size after the step.
    pub training_runs: usize,
    /// Emulator predictions during the step.
    pub emulator_calls: u64,
    /// The `quantile` of q'·(ln L error bound) over the stage's samples, before and after
    /// the step's refinement (0 for a correction).
    #[serde(deserialize_with = "null_as_nan::number")]
    pub error_bound_before: f64,
    #[serde(deserialize_with = "null_as_nan::number")]
    pub error_bound: f64,
    /// The TMCMC stage's own record (tempering and reweight steps).
    pub tmcmc: Option<TmcmcStage>,
    /// Correction weights' effective sample size, and as a fraction of their number.
    pub correction_ess: Option<f64>,
    pub correction_ess_fraction: Option<f64>,
    /// Whether the correction was accepted (false: the emulator is refined and the last
    /// stage repeated).
    pub correction_accepted: Option<bool>,
}

/// What a finished surrogate run reports beside its samples and evidence.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SurrogateDiagnostics {
    /// Why the result is degenerate or unreliable.
    pub warnings: Vec<String>,
    /// TMCMC stages (tempering and re-weighting), and those that increased q.
    pub stages: usize,
    pub tempering_stages: usize,
    /// The corrected log-evidence and its standard error.
    #[serde(deserialize_with = "null_as_nan::number")]
    pub log_evidence: f64,
    #[serde(deserialize_with = "null_as_nan::number")]
    pub std_error: f64,
    /// The emulator's own log-evidence (before the correction) and its standard error.
    #[serde(deserialize_with = "null_as_nan::number")]
    pub emulator_log_evidence: f64,
    #[serde(deserialize_with = "null_as_nan::number")]
    pub emulator_std_error: f64,
    /// The accepted exact correction (`null` with `correct = false`).
    pub correction: Option<CorrectionSummary>,
    /// Refinements after a poor correction.
    pub refinements: usize,
    /// Exact model runs and failed ones.
    pub exact_runs: u64,
    pub exact_failures: u64,
    /// Training-set size at the end.
    pub training_runs: usize,
    /// What plain TMCMC with the same N and tempering stages would have run.
    pub plain_tmcmc_runs: u64,
    /// Emulator predictions made.
    pub emulator_calls: u64,
    /// Each step's error bound (`SurrogateStage::error_bound`).
    #[serde(deserialize_with = "null_as_nan::numbers")]
    pub error_bound_per_step: Vec<f64>,
    /// The fitted correlation lengths (normalised inputs).
    #[serde(deserialize_with = "null_as_nan::numbers")]
    pub kernel_lengths: Vec<f64>,
    /// The diagnostics of the TMCMC run on the emulator.
    pub tmcmc: TmcmcDiagnostics,
}

/// The exact correction of a finished surrogate run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CorrectionSummary {
    /// Final-stage samples the model ran at, and the distinct runs among them.
    pub samples: usize,
    pub model_runs: usize,
    /// Effective sample size of the correction weights, and as a fraction of `samples`.
    #[serde(deserialize_with = "null_as_nan::number")]
    pub ess: f64,
    #[serde(deserialize_with = "null_as_nan::number")]
    pub ess_fraction: f64,
    /// ln mean w, the correction of ln Z, and its standard error.
    #[serde(deserialize_with = "null_as_nan::number")]
    pub ln_mean_w: f64,
    #[serde(deserialize_with = "null_as_nan::number")]
    pub std_error: f64,
    /// Distinct samples in the corrected posterior.
    pub distinct_in_posterior: usize,
}

/// The surrogate-accelerated TMCMC sampler.
#[derive(Debug, Clone)]
pub struct SurrogateTmcmc {
    pub tmcmc: Tmcmc,
    pub options: SurrogateOptions,
}

impl SurrogateTmcmc {
    /// From TMCMC options with a `surrogate` table (validated).
    pub fn new(options: TmcmcOptions) -> Result<Self, SamplerError> {
        let s = options
            .surrogate
            .clone()
            .ok_or_else(|| SamplerError::options("surrogate", "no [sampler.surrogate] table"))?;
        s.validate()?;
        Ok(SurrogateTmcmc { tmcmc: Tmcmc::new(options)?, options: s })
    }
}

/// The emulator: kriging over normalised model parameters.
struct Emulator {
    gp: Kriging,
    center: Vec<f64>,
    scale: Vec<f64>,
    n_model: usize,
    n_out: usize,
}

impl Emulator {
    fn new(gp: Kriging, post: &Posterior, st: &SurrogateState) -> Emulator {
        Emulator {
            gp,
            center: st.center.clone(),
            scale: st.scale.clone(),
            n_model: post.n_model(),
            n_out: post.n_outputs(),
        }
    }

    fn norm(&self, m: &[f64]) -> Vec<f64> {
        normalise(m, &self.center, &self.scale)
    }

    fn ln_likelihood(&self, post: &Posterior, theta: &[f64]) -> f64 {
        let (m, rest) = theta.split_at(self.n_model);
        let mut out = vec![0.0; self.n_out];
        self.gp.mean_into(&self.norm(m), &mut out);
        post.ln_likelihood_given(&out, rest)
    }

    /// ln L and its error bound.
    fn ln_likelihood_and_error(&self, post: &Posterior, theta: &[f64]) -> (f64, f64) {
        let (m, rest) = theta.split_at(self.n_model);
        let (mean, sd) = self.gp.predict(&self.norm(m));
        let ll = post.ln_likelihood_given(&mean, rest);
        let err = if ll.is_finite() { post.ln_likelihood_error(&mean, &sd, rest) } else { 0.0 };
        (ll, err)
    }
}

/// The posterior with the emulator in place of the likelihood.
struct Emulated<'a> {
    post: &'a Posterior,
    emu: &'a Emulator,
    calls: AtomicU64,
}

impl Target for Emulated<'_> {
    fn dim(&self) -> usize {
        self.post.dim()
    }
    fn in_support(&self, theta: &[f64]) -> bool {
        self.post.in_support(theta)
    }
    fn ln_prior(&self, theta: &[f64]) -> f64 {
        self.post.ln_prior(theta)
    }
    /// Emulator predictions, in this process (they run no model).
    fn ln_likelihood_batch(&self, thetas: &[Vec<f64>], done: &(dyn Fn() + Sync)) -> Vec<f64> {
        self.calls.fetch_add(thetas.len() as u64, Ordering::Relaxed);
        par_map(thetas.len(), |i| {
            let v = self.emu.ln_likelihood(self.post, &thetas[i]);
            done();
            v
        })
    }
    fn sample_prior(&self, rng: &mut Stream) -> Vec<f64> {
        self.post.sample_prior(rng)
    }
    fn counts(&self) -> EvalCounts {
        EvalCounts { evaluations: self.calls.load(Ordering::Relaxed), failures: 0 }
    }
}

fn key(m: &[f64]) -> Vec<u64> {
    m.iter().map(|v| v.to_bits()).collect()
}

fn quantile(values: &[f64], q: f64) -> f64 {
    if values.is_empty() {
        return 0.0;
    }
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let i = ((q * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1;
    v[i]
}

fn emulator_error(what: &str) -> SamplerError {
    SamplerError::Failed(format!(
        "surrogate: the emulator cannot be fitted ({what}): its correlation matrix is singular even with the largest nugget"
    ))
}

impl SurrogateTmcmc {
    fn build(&self, post: &Posterior, st: &SurrogateState) -> Result<Emulator, SamplerError> {
        let xs: Vec<Vec<f64>> = st.train_x.iter().map(|m| normalise(m, &st.center, &st.scale)).collect();
        let gp = Kriging::with_hyper(self.options.kernel, &xs, &st.train_y, &st.hyper)
            .ok_or_else(|| emulator_error("rebuilding"))?;
        Ok(Emulator::new(gp, post, st))
    }

    /// Refit the lengths (from the previous ones) after the training set grew, and return
    /// the emulator at them (the same bits [`build`](Self::build) gives from the state).
    fn refit(&self, post: &Posterior, st: &mut SurrogateState) -> Result<Emulator, SamplerError> {
        let xs: Vec<Vec<f64>> = st.train_x.iter().map(|m| normalise(m, &st.center, &st.scale)).collect();
        let start = (!st.hyper.is_empty()).then_some(st.hyper.as_slice());
        let (gp, h) =
            Kriging::fit(self.options.kernel, &xs, &st.train_y, start).ok_or_else(|| emulator_error("fitting"))?;
        st.hyper = h;
        Ok(Emulator::new(gp, post, st))
    }

    /// Exact runs at these model parameters (in parallel, in order); successes join the
    /// training set. Returns (runs, failures).
    fn train_on(
        &self,
        post: &Posterior,
        st: &mut SurrogateState,
        xs: Vec<Vec<f64>>,
        progress: &dyn Progress,
    ) -> (u64, u64) {
        let outs = exact_runs(post, &xs, progress);
        let mut failures = 0;
        for (m, o) in xs.into_iter().zip(outs) {
            match o {
                Some(y) => {
                    st.train_x.push(m);
                    st.train_y.push(y);
                }
                None => {
                    failures += 1;
                    st.failed_x.push(m);
                }
            }
        }
        (st.train_x.len() as u64, failures)
    }

    /// Emulated ln L and error bound at every sample (parallel, in order).
    fn predict_all(&self, post: &Posterior, emu: &Emulator, samples: &[Vec<f64>]) -> (Vec<f64>, Vec<f64>) {
        par_map(samples.len(), |i| emu.ln_likelihood_and_error(post, &samples[i])).into_iter().unzip()
    }

    /// Greedy batch: the model parameters with the largest error bound above the tolerance,
    /// each pick shrinking the bounds of correlated candidates by the simple-kriging
    /// variance update.
    fn select(
        &self,
        emu: &Emulator,
        st: &SurrogateState,
        bounds: &[f64],
        n_model: usize,
        room: usize,
    ) -> Vec<Vec<f64>> {
        let tol = self.options.tolerance;
        let known: std::collections::BTreeSet<Vec<u64>> =
            st.train_x.iter().chain(&st.failed_x).map(|m| key(m)).collect();
        let mut best: BTreeMap<Vec<u64>, (usize, f64)> = BTreeMap::new();
        for (i, s) in st.tmcmc.samples.iter().enumerate() {
            if !(bounds[i] > tol) {
                continue;
            }
            let k = key(&s[..n_model]);
            if known.contains(&k) {
                continue;
            }
            let e = best.entry(k).or_insert((i, bounds[i]));
            if bounds[i] > e.1 {
                *e = (i, bounds[i]);
            }
        }
        // Candidates in sample order (deterministic).
        let mut cands: Vec<(usize, f64)> = best.into_values().collect();
        cands.sort_by_key(|c| c.0);
        let normed: Vec<Vec<f64>> = cands.iter().map(|&(i, _)| emu.norm(&st.tmcmc.samples[i][..n_model])).collect();
        let uv: Vec<(f64, Vec<f64>)> = par_map(normed.len(), |i| emu.gp.unit_variance(&normed[i]));
        let mut var: Vec<f64> = uv.iter().map(|u| u.0).collect();
        let mut vs: Vec<Vec<f64>> = uv.into_iter().map(|u| u.1).collect();
        let mut score: Vec<f64> = cands.iter().map(|c| c.1).collect();
        let mut picked = Vec::new();
        let take = self.options.batch.min(room);
        while picked.len() < take {
            let Some((p, &s)) =
                score.iter().enumerate().filter(|(_, s)| s.is_finite()).max_by(|a, b| a.1.total_cmp(b.1))
            else {
                break;
            };
            if !(s > tol) {
                break;
            }
            picked.push(st.tmcmc.samples[cands[p].0][..n_model].to_vec());
            score[p] = f64::NEG_INFINITY;
            let cp = var[p];
            if !(cp > 0.0) {
                continue;
            }
            let vp = vs[p].clone();
            for j in 0..cands.len() {
                if !score[j].is_finite() {
                    continue;
                }
                let cross =
                    emu.gp.corr(&normed[j], &normed[p]) - vs[j].iter().zip(&vp).map(|(a, b)| a * b).sum::<f64>();
                let new = (var[j] - cross * cross / cp).max(0.0);
                score[j] *= if var[j] > 0.0 { (new / var[j]).sqrt() } else { 0.0 };
                var[j] = new;
                vs[j].push(cross / cp.sqrt());
            }
            vs[p].push(cp.sqrt());
        }
        picked
    }

    /// The exact correction at the final samples.
    fn correct(
        &self,
        post: &Posterior,
        st: &SurrogateState,
        progress: &dyn Progress,
    ) -> (Correction, Vec<Vec<f64>>, Vec<Option<Vec<f64>>>) {
        let n = st.tmcmc.samples.len();
        let m = self.options.correction_samples.min(n);
        let n_model = post.n_model();
        let mut rng = stream(self.tmcmc.options.seed, st.tmcmc.stage as u64 + 1, CORRECTION_STREAM);
        // Partial Fisher–Yates: m indices without replacement.
        let mut idx: Vec<u32> = (0..n as u32).collect();
        for i in 0..m {
            let j = i + (rng.random::<f64>() * (n - i) as f64) as usize;
            idx.swap(i, j.min(n - 1));
        }
        let mut indices = idx[..m].to_vec();
        indices.sort_unstable();
        let mut distinct: BTreeMap<Vec<u64>, usize> = BTreeMap::new();
        let mut runs: Vec<Vec<f64>> = Vec::new();
        for &i in &indices {
            let mp = &st.tmcmc.samples[i as usize][..n_model];
            distinct.entry(key(mp)).or_insert_with(|| {
                runs.push(mp.to_vec());
                runs.len() - 1
            });
        }
        progress.begin(
            &format!("stage {}: exact correction, {} model runs", st.tmcmc.stage, runs.len()),
            runs.len() as u64,
        );
        let outs = exact_runs(post, &runs, progress);
        let mut ln_l = Vec::with_capacity(m);
        let mut ln_w = Vec::with_capacity(m);
        for &i in &indices {
            let s = &st.tmcmc.samples[i as usize];
            let r = distinct[&key(&s[..n_model])];
            let exact = match &outs[r] {
                Some(y) => post.ln_likelihood_given(y, &s[n_model..]),
                None => f64::NEG_INFINITY,
            };
            ln_l.push(exact);
            let emu = st.tmcmc.ln_likelihood[i as usize];
            ln_w.push(if exact == f64::NEG_INFINITY { exact } else { exact - emu });
        }
        let ws = weight_stats(&ln_w);
        let se = if ws.cov.is_finite() { ws.cov / (m as f64).sqrt() } else { f64::INFINITY };
        let c = Correction {
            indices,
            ln_likelihood: ln_l,
            ln_w,
            runs: runs.len(),
            ess: ws.ess,
            ln_mean_w: ws.ln_mean,
            std_error: se,
        };
        progress.end(&format!(
            "stage {}: correction over {m} samples ({} runs): ESS {:.1} ({:.0} %), ln mean w {:.4}",
            st.tmcmc.stage,
            c.runs,
            c.ess,
            100.0 * c.ess / m as f64,
            c.ln_mean_w
        ));
        (c, runs, outs)
    }
}

/// Exact model runs at these model parameters, one batch, in order (`None`: failed).
fn exact_runs(post: &Posterior, xs: &[Vec<f64>], progress: &dyn Progress) -> Vec<Option<Vec<f64>>> {
    post.model_outputs_batch(xs, &|| progress.advance(1))
}

fn normalise(m: &[f64], center: &[f64], scale: &[f64]) -> Vec<f64> {
    m.iter().zip(center).zip(scale).map(|((x, c), s)| (x - c) / s).collect()
}

/// Greedy maximin: `k` of the distinct points, starting from the one nearest the mean.
fn maximin(points: &[Vec<f64>], k: usize) -> Vec<usize> {
    let n = points.len();
    if n == 0 {
        return vec![];
    }
    let d = points[0].len();
    let mean: Vec<f64> = (0..d).map(|j| points.iter().map(|p| p[j]).sum::<f64>() / n as f64).collect();
    let d2 = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum::<f64>();
    let first = (0..n).min_by(|&a, &b| d2(&points[a], &mean).total_cmp(&d2(&points[b], &mean))).unwrap_or(0);
    let mut chosen = vec![first];
    let mut near: Vec<f64> = points.iter().map(|p| d2(p, &points[first])).collect();
    while chosen.len() < k.min(n) {
        let (i, dist) =
            near.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1)).map(|(i, v)| (i, *v)).unwrap_or((0, 0.0));
        if !(dist > 0.0) {
            break;
        }
        chosen.push(i);
        for (j, p) in points.iter().enumerate() {
            near[j] = near[j].min(d2(p, &points[i]));
        }
    }
    chosen
}

/// Systematic resampling of `n` draws ∝ exp(ln_w); counts per index.
fn systematic_counts(ln_w: &[f64], n: usize, u: f64) -> Vec<usize> {
    let max = ln_w.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let w: Vec<f64> = ln_w.iter().map(|l| (l - max).exp()).collect();
    let total: f64 = w.iter().sum();
    let mut counts = vec![0usize; w.len()];
    let mut cum = 0.0;
    let mut next = u;
    let mut given = 0;
    for (k, wk) in w.iter().enumerate() {
        cum += wk / total * n as f64;
        while next < cum && given < n {
            counts[k] += 1;
            given += 1;
            next += 1.0;
        }
    }
    // Round-off at the end: give the rest to the last positive weight.
    if given < n
        && let Some(k) = w.iter().rposition(|v| *v > 0.0)
    {
        counts[k] += n - given;
    }
    counts
}

impl Sampler for SurrogateTmcmc {
    type State = SurrogateState;
    type Diagnostics = SurrogateStage;

    fn name(&self) -> &'static str {
        "tmcmc_surrogate"
    }

    fn init(&self, post: &Posterior, progress: &dyn Progress) -> Result<SurrogateState, SamplerError> {
        let o = &self.tmcmc.options;
        let n = o.samples;
        let n_model = post.n_model();
        // The same prior draws as TMCMC's stage 0.
        let mut rng = stream(o.seed, 0, pisces_core::rng::STAGE_STREAM);
        let prior: Vec<Vec<f64>> = (0..n).map(|_| post.sample_prior(&mut rng)).collect();
        let center: Vec<f64> = (0..n_model).map(|j| prior.iter().map(|p| p[j]).sum::<f64>() / n as f64).collect();
        let scale: Vec<f64> = (0..n_model)
            .map(|j| {
                let v = prior.iter().map(|p| (p[j] - center[j]).powi(2)).sum::<f64>() / n as f64;
                if v > 0.0 && v.is_finite() { v.sqrt() } else { 1.0 }
            })
            .collect();
        let mut seen = std::collections::BTreeSet::new();
        let distinct: Vec<Vec<f64>> = prior
            .iter()
            .filter(|p| seen.insert(key(&p[..n_model])))
            .map(|p| normalise(&p[..n_model], &center, &scale))
            .collect();
        let k0 = self.options.initial_runs.unwrap_or((5 * (n_model + 1)).max(10)).min(self.options.max_training_runs);
        let design: Vec<Vec<f64>> = maximin(&distinct, k0)
            .into_iter()
            .map(|i| distinct[i].iter().zip(&center).zip(&scale).map(|((z, c), s)| c + z * s).collect())
            .collect();
        let mut st = SurrogateState {
            tmcmc: TmcmcState {
                stage: 0,
                q: 0.0,
                samples: vec![],
                ln_likelihood: vec![],
                ln_prior: vec![],
                eve: vec![],
                parent: vec![],
                ln_s: vec![],
                influence: vec![],
                var_iid: 0.0,
                var_parent: 0.0,
                init_counts: EvalCounts::default(),
                scale: o.scale,
            },
            center,
            scale,
            train_x: vec![],
            train_y: vec![],
            failed_x: vec![],
            hyper: vec![],
            emulator_calls: 0,
            refinements: 0,
            plain_equivalent: n as u64,
            tempering_stages: 0,
            correction: None,
            done: false,
        };
        progress.begin(&format!("stage 0: initial design, {} exact runs", design.len()), design.len() as u64);
        let (_, failures) = self.train_on(post, &mut st, design, progress);
        progress.end(&format!(
            "stage 0: initial design, {} exact runs, {failures} failed",
            st.train_x.len() + failures as usize
        ));
        if st.train_x.len() < 2 {
            return Err(SamplerError::Failed(format!(
                "surrogate: {} of the initial design's exact runs succeeded; at least 2 are needed (first failure: {})",
                st.train_x.len(),
                post.first_failure().unwrap_or_default()
            )));
        }
        let emu = self.refit(post, &mut st)?;
        let target = Emulated { post, emu: &emu, calls: AtomicU64::new(0) };
        st.tmcmc = self.tmcmc.init_with(&target, progress)?;
        st.tmcmc.init_counts = post.counts();
        st.emulator_calls = target.calls.load(Ordering::Relaxed);
        Ok(st)
    }

    fn step(
        &self,
        post: &Posterior,
        mut st: SurrogateState,
        progress: &dyn Progress,
    ) -> Result<(SurrogateState, SurrogateStage), SamplerError> {
        let so = &self.options;
        let n_model = post.n_model();
        let before = post.counts();
        let mut calls = 0u64;
        let mut emu = self.build(post, &st)?;

        // 1. Refine at the current samples.
        let (mut ln_new, mut err) = self.predict_all(post, &emu, &st.tmcmc.samples);
        calls += ln_new.len() as u64;
        let mut bound_before = None;
        let mut bound;
        let mut batches = 0;
        let mut off;
        loop {
            off = offsets(st.tmcmc.q, &ln_new, &st.tmcmc.ln_likelihood);
            let q_next = next_exponent_offset(&ln_new, Some(&off), st.tmcmc.q, self.tmcmc.options.target_cov)?;
            let bounds: Vec<f64> = err.iter().map(|e| q_next * e).collect();
            bound = quantile(&bounds, so.quantile);
            bound_before.get_or_insert(bound);
            let room = so.max_training_runs.saturating_sub(st.train_x.len());
            if bound <= so.tolerance || room == 0 || batches >= MAX_BATCHES_PER_STAGE {
                break;
            }
            let picks = self.select(&emu, &st, &bounds, n_model, room);
            if picks.is_empty() {
                break;
            }
            progress.begin(
                &format!(
                    "stage {}: refining the emulator (error bound {bound:.3}), {} exact runs",
                    st.tmcmc.stage,
                    picks.len()
                ),
                picks.len() as u64,
            );
            self.train_on(post, &mut st, picks, progress);
            emu = self.refit(post, &mut st)?;
            progress.end(&format!("stage {}: emulator trained on {} runs", st.tmcmc.stage, st.train_x.len()));
            (ln_new, err) = self.predict_all(post, &emu, &st.tmcmc.samples);
            calls += ln_new.len() as u64;
            batches += 1;
        }
        let changed = batches > 0;

        // 2. At q = 1 with an emulator that needed nothing: the exact correction.
        if st.tmcmc.q >= 1.0 && !changed {
            let mut diag = SurrogateStage {
                stage: st.tmcmc.stage,
                kind: "correction".into(),
                q: 1.0,
                ln_s: 0.0,
                log_evidence: st.tmcmc.ln_s.iter().sum(),
                acceptance: 0.0,
                exact_runs: 0,
                exact_runs_total: 0,
                exact_failures: 0,
                training_runs: st.train_x.len(),
                emulator_calls: calls,
                error_bound_before: bound_before.unwrap_or(0.0),
                error_bound: bound,
                tmcmc: None,
                correction_ess: None,
                correction_ess_fraction: None,
                correction_accepted: None,
            };
            if !so.correct {
                st.done = true;
            } else {
                let (c, runs, outs) = self.correct(post, &st, progress);
                let m = c.indices.len() as f64;
                let frac = c.ess / m;
                diag.ln_s = c.ln_mean_w;
                diag.log_evidence += c.ln_mean_w;
                diag.correction_ess = Some(c.ess);
                diag.correction_ess_fraction = Some(frac);
                let accept = frac >= so.min_correction_ess
                    || (st.refinements >= so.max_refinements && c.ess >= MIN_CORRECTION_ESS);
                if accept {
                    st.correction = Some(c);
                    st.done = true;
                } else if st.refinements >= so.max_refinements {
                    return Err(SamplerError::Failed(format!(
                        "surrogate: the emulator does not represent the model here: after {} refinements the exact \
                         correction's effective sample size is {:.1} of {} samples (at least {MIN_CORRECTION_ESS} needed), \
                         so the answer would be unreliable. Lower `surrogate.tolerance`, raise \
                         `surrogate.max_training_runs` or `surrogate.max_refinements`, or run without [sampler.surrogate]",
                        st.refinements,
                        c.ess,
                        c.indices.len()
                    )));
                } else {
                    // Learn from the correction's runs and repeat the last stage.
                    st.refinements += 1;
                    let known: std::collections::BTreeSet<Vec<u64>> = st.train_x.iter().map(|x| key(x)).collect();
                    for (x, o) in runs.into_iter().zip(outs) {
                        match o {
                            Some(y) if !known.contains(&key(&x)) => {
                                st.train_x.push(x);
                                st.train_y.push(y);
                            }
                            Some(_) => {}
                            None => st.failed_x.push(x),
                        }
                    }
                    self.refit(post, &mut st)?;
                }
                diag.correction_accepted = Some(accept);
            }
            let spent = post.counts() - before;
            diag.exact_runs = spent.evaluations;
            diag.exact_failures = spent.failures;
            diag.exact_runs_total = post.counts().evaluations;
            diag.training_runs = st.train_x.len();
            st.emulator_calls += calls;
            return Ok((st, diag));
        }

        // 3. One TMCMC stage on the emulated posterior; the samples' weights carry the
        //    emulator's change since they were drawn.
        let mut tm = std::mem::take(&mut st.tmcmc);
        tm.ln_likelihood = ln_new;
        let target = Emulated { post, emu: &emu, calls: AtomicU64::new(0) };
        let q_before = tm.q;
        let (tm, td) = self.tmcmc.step_with(&target, tm, if changed { Some(&off) } else { None }, progress)?;
        calls += target.calls.load(Ordering::Relaxed);
        st.tmcmc = tm;
        let tempering = td.q > q_before;
        if tempering {
            st.tempering_stages += 1;
            st.plain_equivalent += td.evaluations;
        }
        st.emulator_calls += calls;
        let spent = post.counts() - before;
        progress.end(&format!(
            "stage {}: emulator error bound {:.3} (before refining {:.3}), {} exact runs ({} in all, {} for training), {} emulator calls",
            td.stage,
            bound,
            bound_before.unwrap_or(0.0),
            spent.evaluations,
            post.counts().evaluations,
            st.train_x.len(),
            calls
        ));
        let diag = SurrogateStage {
            stage: td.stage,
            kind: if tempering { "tempering" } else { "reweight" }.into(),
            q: td.q,
            ln_s: td.ln_s,
            log_evidence: td.log_evidence,
            acceptance: td.acceptance,
            exact_runs: spent.evaluations,
            exact_runs_total: post.counts().evaluations,
            exact_failures: spent.failures,
            training_runs: st.train_x.len(),
            emulator_calls: calls,
            error_bound_before: bound_before.unwrap_or(0.0),
            error_bound: bound,
            tmcmc: Some(td),
            correction_ess: None,
            correction_ess_fraction: None,
            correction_accepted: None,
        };
        Ok((st, diag))
    }

    fn is_finished(&self, st: &SurrogateState) -> bool {
        st.done || st.tmcmc.stage >= self.tmcmc.options.max_stages
    }

    fn step_samples(&self, st: &SurrogateState) -> SampleSet {
        self.tmcmc.snapshot(&st.tmcmc)
    }

    fn finish(
        &self,
        post: &Posterior,
        st: &SurrogateState,
        stages: &[SurrogateStage],
        _: &[SampleSet],
    ) -> Result<RunResult, SamplerError> {
        if !st.done {
            return Err(SamplerError::Failed(format!(
                "surrogate TMCMC reached max_stages = {} at q = {:.4e} before its exact correction; raise `max_stages`",
                self.tmcmc.options.max_stages, st.tmcmc.q
            )));
        }
        let tmcmc_stages: Vec<TmcmcStage> = stages.iter().filter_map(|s| s.tmcmc.clone()).collect();
        let mut base = self.tmcmc.finish(post, &st.tmcmc, &tmcmc_stages, &[])?;
        let emu_ev = evidence_of(&st.tmcmc);
        let mut warnings = self.tmcmc.warnings(&st.tmcmc, &tmcmc_stages);
        let (posterior, log_evidence, correction) = match &st.correction {
            None => {
                warnings.push(
                    "surrogate.correct = false: posterior and evidence are the emulator's, without the exact correction"
                        .into(),
                );
                (base.posterior.clone(), emu_ev, None)
            }
            Some(c) => {
                let n = st.tmcmc.samples.len();
                let m = c.indices.len();
                let u: f64 = stream(self.tmcmc.options.seed, st.tmcmc.stage as u64 + 2, CORRECTION_STREAM).random();
                let counts = systematic_counts(&c.ln_w, n, u);
                let mut set = SampleSet::default();
                for (j, &k) in counts.iter().enumerate() {
                    let i = c.indices[j] as usize;
                    for _ in 0..k {
                        set.samples.push(st.tmcmc.samples[i].clone());
                        set.ln_likelihood.push(c.ln_likelihood[j]);
                        set.ln_prior.push(st.tmcmc.ln_prior[i]);
                    }
                }
                if c.ess / (m as f64) < self.options.min_correction_ess {
                    warnings.push(format!(
                        "the exact correction's effective sample size is only {:.1} of {m} ({:.0} %) after {} refinements: \
                         the emulator is inaccurate here, and the corrected posterior rests on few samples",
                        c.ess,
                        100.0 * c.ess / m as f64,
                        st.refinements
                    ));
                }
                let ev = LogEvidence {
                    value: emu_ev.value + c.ln_mean_w,
                    std_error: (emu_ev.std_error.powi(2) + c.std_error.powi(2)).sqrt(),
                };
                let summary = CorrectionSummary {
                    samples: m,
                    model_runs: c.runs,
                    ess: c.ess,
                    ess_fraction: c.ess / m as f64,
                    ln_mean_w: c.ln_mean_w,
                    std_error: c.std_error,
                    distinct_in_posterior: counts.iter().filter(|k| **k > 0).count(),
                };
                (set, ev, Some(summary))
            }
        };
        let exact = post.counts();
        base.diagnostics = RunDiagnostics::new(&SurrogateDiagnostics {
            warnings,
            stages: st.tmcmc.stage,
            tempering_stages: st.tempering_stages,
            log_evidence: log_evidence.value,
            std_error: log_evidence.std_error,
            emulator_log_evidence: emu_ev.value,
            emulator_std_error: emu_ev.std_error,
            correction,
            refinements: st.refinements,
            exact_runs: exact.evaluations,
            exact_failures: exact.failures,
            training_runs: st.train_x.len(),
            plain_tmcmc_runs: st.plain_equivalent,
            emulator_calls: st.emulator_calls,
            error_bound_per_step: stages.iter().map(|s| s.error_bound).collect(),
            kernel_lengths: st.hyper.iter().map(|h| h.exp()).collect(),
            tmcmc: self.tmcmc.diagnostics(&st.tmcmc, &tmcmc_stages),
        });
        base.sampler = self.name().into();
        base.posterior = posterior;
        base.log_evidence = Some(log_evidence);
        base.steps = stages.iter().map(StepRecord::new).collect();
        base.counts = exact;
        Ok(base)
    }
}

/// q·(ln L_new − ln L_old): the log-weight a change of emulator adds at exponent q
/// (0 where both are −∞).
fn offsets(q: f64, new: &[f64], old: &[f64]) -> Vec<f64> {
    new.iter()
        .zip(old)
        .map(|(n, o)| {
            if n == o {
                0.0
            } else if o.is_finite() && n.is_finite() {
                q * (n - o)
            } else if n.is_finite() {
                0.0
            } else {
                f64::NEG_INFINITY
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn systematic_resampling_keeps_proportions() {
        let lw = [0.0, (3.0f64).ln(), f64::NEG_INFINITY, 0.0];
        let c = systematic_counts(&lw, 100, 0.5);
        assert_eq!(c.iter().sum::<usize>(), 100);
        assert_eq!(c, vec![20, 60, 0, 20]);
    }

    #[test]
    fn maximin_spreads_points() {
        let pts: Vec<Vec<f64>> = (0..101).map(|i| vec![i as f64 / 100.0]).collect();
        let mut c = maximin(&pts, 3);
        c.sort();
        assert_eq!(c, vec![0, 50, 100]);
    }

    #[test]
    fn options_validate_names_fields() {
        let e = SurrogateOptions { tolerance: 0.0, ..Default::default() }.validate().unwrap_err();
        assert!(e.to_string().contains("surrogate.tolerance"), "{e}");
        let e = SurrogateOptions { min_correction_ess: 1.5, ..Default::default() }.validate().unwrap_err();
        assert!(e.to_string().contains("surrogate.min_correction_ess"), "{e}");
        assert!(SurrogateOptions::default().validate().is_ok());
    }
}
