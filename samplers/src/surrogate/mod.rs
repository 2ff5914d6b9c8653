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
//!    final samples drawn without replacement (distinct model parameters once), weights
//!    w = L_exact/L_emulator; ln Z = Σ ln S + ln mean w. `correction = "sized"` (the
//!    default): the runs come in batches until the difference estimator's correction of
//!    every reported quantity is known to `correction_precision`, and the posterior is every
//!    final sample weighted by it, its coefficient β keeping every weight ≥ 0
//!    (`correction.rs`). `fixed`: the
//!    model runs at `correction_samples` final samples, and the posterior is these samples
//!    resampled ∝ w (systematic resampling, in sample order).
//!    If the weights' effective sample size is below `min_correction_ess` of the runs, or
//!    a sized correction needs β < 1 and more than `correction_min` further runs for its
//!    precision, their exact runs join the training set and the last stage is repeated on the
//!    better emulator, at most `max_refinements` times; then a run whose correction still
//!    has fewer than `MIN_CORRECTION_ESS` effective samples fails instead of answering.
//!
//! Random streams: as TMCMC's (the stages run TMCMC's `step` on the emulated target), plus
//! `stream(seed, stage, CORRECTION_STREAM)` for choosing the correction samples and
//! resampling. The emulator is rebuilt from the checkpointed training set and lengths,
//! and every parallel map collects in input order, so the output is bit-identical for any
//! number of threads and across `--resume`.

mod acquisition;
mod correction;
mod design;
mod emulated;
mod emulator;
pub mod gp;
mod options;
mod records;
mod stage;
mod training;

pub use options::{CorrectionMode, SurrogateOptions};
pub use records::{Correction, CorrectionSummary, SurrogateDiagnostics, SurrogateStage, SurrogateState};

use crate::sampler::{Progress, RunDiagnostics, RunResult, SampleSet, Sampler, SamplerError, StepRecord};
use crate::tmcmc::{Tmcmc, TmcmcOptions, TmcmcStage, TmcmcState, evidence_of};
use design::initial_design;
use emulated::Emulated;
use pisces_core::Posterior;
use pisces_core::rng::stream;

pub use pisces_core::rng::CORRECTION_STREAM;
/// A correction with fewer effective samples than this, after every refinement, fails the run.
pub const MIN_CORRECTION_ESS: f64 = 50.0;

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
        let k0 = self.options.initial_runs.unwrap_or((5 * (n_model + 1)).max(10)).min(self.options.max_training_runs);
        let design = initial_design(&prior, n_model, k0);
        let mut st = SurrogateState {
            tmcmc: TmcmcState { scale: o.scale, ..TmcmcState::default() },
            center: design.center,
            scale: design.scale,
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
        progress.begin(&format!("stage 0: initial design, {} exact runs", design.runs.len()), design.runs.len() as u64);
        let (_, failures) = self.train_on(post, &mut st, design.runs, progress);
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
        let target = Emulated::new(post, &emu);
        st.tmcmc = self.tmcmc.init(&target, progress)?;
        st.tmcmc.init_counts = post.counts();
        st.emulator_calls = target.calls();
        Ok(st)
    }

    fn step(
        &self,
        post: &Posterior,
        mut st: SurrogateState,
        progress: &dyn Progress,
    ) -> Result<(SurrogateState, SurrogateStage), SamplerError> {
        let before = post.counts();
        // 1. Refine at the current samples.
        let refined = self.refine(post, &mut st, progress)?;
        // 2. At q = 1 with an emulator that needed nothing: the exact correction.
        if st.tmcmc.q >= 1.0 && !refined.changed {
            return self.correction_step(post, st, &refined, before, progress);
        }
        // 3. One TMCMC stage on the emulated posterior; the samples' weights carry the
        //    emulator's change since they were drawn.
        self.emulated_stage(post, st, refined, before, progress)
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
        if st.train_x.len() >= self.options.max_training_runs {
            warnings.push(format!(
                "the emulator's training used all `surrogate.max_training_runs` = {}: where its error bound stayed \
                 above `surrogate.tolerance`, only the exact correction keeps the answer exact (at more runs, or a \
                 lower ESS); for a model this hard to emulate, plain TMCMC (no [sampler.surrogate]) may cost less",
                self.options.max_training_runs
            ));
        }
        let (posterior, log_evidence, correction) = match &st.correction {
            None => {
                warnings.push(
                    "surrogate.correct = false: posterior and evidence are the emulator's, without the exact correction"
                        .into(),
                );
                (base.posterior.clone(), emu_ev, None)
            }
            Some(c) => {
                let (set, ev, summary) = self.corrected(st, c, post.names(), emu_ev, &mut warnings);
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
