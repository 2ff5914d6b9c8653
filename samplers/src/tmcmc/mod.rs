//! Transitional Markov chain Monte Carlo (Ching & Chen 2007), with the log-evidence and
//! a standard error for it.
//!
//! Stage 0 holds N prior samples and their log-likelihoods. Stage j → j+1:
//!
//! 1. choose q_{j+1} > q_j so that the plausibility weights w_k = L_k^{q_{j+1} − q_j}
//!    have the target coefficient of variation (bisection on the increment; capped at
//!    q = 1; a failed evaluation, ln L = −∞, has weight 0);
//! 2. S_j = mean w (log-sum-exp); ln Z = Σ_j ln S_j (with the adaptive kernel, S_j is
//!    instead the optimal bridge between f_j and f_{j+1} once the stage's samples are
//!    mutated: it uses the new samples as well as the old, for about 10 % less spread of
//!    ln Z at no extra evaluation; docs/evidence.md);
//! 3. proposal covariance b²·Σ_j, Σ_j the weighted sample covariance (jittered if it is
//!    not positive definite);
//! 4. resample N indices ∝ w (multinomial) giving counts n_k; from each distinct sample
//!    run a random-walk Metropolis chain of length n_k (split into pieces of at most
//!    `max_chain_length`) targeting f_{j+1} ∝ prior × L^{q_{j+1}}; every chain state is a
//!    sample of stage j+1. Proposals outside the prior support are rejected unevaluated.
//!
//! The default (`kernel = "adaptive"`) instead mutates every resampled copy on its own,
//! with independent proposals from a Gaussian fitted to the weighted samples (plus, on a
//! stage whose first sweep accepts few of them, look-ahead components and a gentler
//! exponent: a funnel's neck; see [`TmcmcOptions::lookahead_acceptance`]) and random-walk
//! steps, for as many sweeps as it takes to decorrelate.
//!
//! The run stops when q = 1: the samples of that stage are the posterior. Reaching
//! `max_stages` first is an error (`finish` fails; the observer has seen every stage).
//!
//! With `adapt_scale`, b follows the acceptance rate from stage to stage
//! (ln b ← ln b + 2(acceptance − `target_acceptance`)); off by default, as in the paper.
//! With the paper's b = 0.2 and no burn-in the chains barely mix beyond two or three
//! dimensions; `docs/evidence.md` measures this and recommends settings.
//!
//! Random streams: stage j+1's resampling uses `stream(seed, j+1, STAGE_STREAM)` and its
//! chain c uses `stream(seed, j+1, c)` (chains are numbered in the order of their starting
//! sample); the prior draws of stage 0 use `stream(seed, 0, STAGE_STREAM)`. Results are
//! therefore the same for any number of threads.
//!
//! # Standard error of the log-evidence
//!
//! ln Ẑ = Σ_j ln Ŝ_j. To first order, ln Ẑ − ln Z ≈ Σ_j Σ_i d_{j,i} with
//! d_{j,i} = (w_{j,i}/w̄_j − 1)/N the centred, normalised weight of sample i at stage j.
//! The d's are correlated within a stage (chain states and resampling duplicates share a
//! parent) and across stages (a sample's descendants inherit its position, because the
//! short chains move little). Samples with different stage-0 ancestors ("Eve" indices,
//! Lee & Whiteley 2018) descend through different, conditionally independent chains, so
//! we treat each Eve lineage e as one cluster and sum its terms over all stages:
//! U_e = Σ_j Σ_{i: E(i) = e} d_{j,i}. The cluster-robust (sandwich) variance is
//!
//! var(ln Ẑ) ≈ N/(N−1) · Σ_e U_e²,
//!
//! the same clustering idea as Chan & Lai (2013), but built from the per-stage terms
//! rather than the final weights, so multinomial resampling noise only enters where it
//! matters (through the weights of later stages) and the estimate is never negative.
//! In the limit of chains that do not move it reduces to the importance-sampling variance
//! of (1/N) Σ L_e over the prior draws; with perfectly mixing chains, to the sum of
//! per-stage variances Σ_j CoV_j²/N. For a bridged stage the d's are the linearised
//! terms of its estimating equation, mean_old a − mean_new b = 0 with
//! a = 1/(s₁ + s₂ e^{c−ω}), b = 1/(s₁ e^{ω−c} + s₂), ω = Δq·ln L, c = ln Ŝ_j:
//! d = (a_i − ā)/(N J) for the old samples and −(b_k − b̄)/(N J) for the new,
//! J = mean a(1 − s₁a) + mean b(1 − s₂b); a new sample counts in its start's lineage.
//! The naive per-stage sum (`std_error_iid`) and a per-stage clustering by parent
//! (`std_error_parent`) are reported beside it in the run's diagnostics. See
//! `docs/evidence.md` for the derivation and measured coverage.

mod config;
mod evidence;
mod mutation;
mod options;
mod records;
mod resample;
mod schedule;
mod stage;

pub use evidence::evidence_of;
pub use options::{Kernel, TmcmcOptions};
pub use records::{MIN_LINEAGES, TmcmcDiagnostics, TmcmcStage, TmcmcState};
pub use resample::multinomial_counts;
pub use schedule::{next_exponent, next_exponent_offset};

use crate::sampler::{Progress, RunDiagnostics, RunResult, SampleSet, Sampler, SamplerError, StepRecord};
use crate::target::Target;
use pisces_core::rng::{STAGE_STREAM, stream};

/// The TMCMC sampler.
#[derive(Debug, Clone)]
pub struct Tmcmc {
    pub options: TmcmcOptions,
}

impl Tmcmc {
    /// A sampler with these options (validated).
    pub fn new(options: TmcmcOptions) -> Result<Self, SamplerError> {
        options.validate()?;
        Ok(Tmcmc { options })
    }

    /// The whole-run diagnostics of a state and its stages.
    pub fn diagnostics(&self, st: &TmcmcState, stages: &[TmcmcStage]) -> TmcmcDiagnostics {
        let ev = evidence_of(st);
        let acceptance: Vec<f64> = stages.iter().map(|s| s.acceptance).collect();
        TmcmcDiagnostics {
            warnings: self.warnings(st, stages),
            stages: st.stage,
            log_evidence: ev.value,
            std_error: ev.std_error,
            std_error_iid: st.var_iid.sqrt(),
            std_error_parent: st.var_parent.sqrt(),
            std_error_method: "Eve-lineage cluster variance of the linearised per-stage weights (docs/evidence.md)"
                .into(),
            eve_lineages: stages.last().map_or(st.samples.len(), |s| s.eve_lineages),
            prior_stage: st.init_counts,
            acceptance_mean: if stages.is_empty() { 0.0 } else { crate::linalg::mean(&acceptance) },
        }
    }

    /// The samples of a state (the stage's population).
    pub fn snapshot(&self, st: &TmcmcState) -> SampleSet {
        SampleSet {
            samples: st.samples.clone(),
            ln_likelihood: st.ln_likelihood.clone(),
            ln_prior: st.ln_prior.clone(),
        }
    }

    /// Warnings about a finished run: few surviving lineages, a stage that barely moved.
    pub fn warnings(&self, st: &TmcmcState, stages: &[TmcmcStage]) -> Vec<String> {
        let lineages = stages.last().map_or(st.samples.len(), |s| s.eve_lineages);
        let mut warnings: Vec<String> = vec![];
        if lineages < MIN_LINEAGES {
            warnings.push(format!(
                "only {lineages} stage-0 lineages survive: the log-evidence standard error rests on few clusters and is likely too small; raise `samples` (with kernel = \"paper\": also `burn_in`, or `adapt_scale = true`)"
            ));
        }
        if let Some(s) = stages.iter().find(|s| s.acceptance < 0.05) {
            warnings.push(format!("stage {}: acceptance rate {:.3} is very low", s.stage, s.acceptance));
        }
        warnings
    }
}

/// TMCMC samples any target: the posterior, or an emulated one (the surrogate's stages).
impl<T: Target + ?Sized> Sampler<T> for Tmcmc {
    type State = TmcmcState;
    type Diagnostics = TmcmcStage;

    fn name(&self) -> &'static str {
        "tmcmc"
    }

    /// Stage 0: prior samples and their likelihoods.
    fn init(&self, post: &T, progress: &dyn Progress) -> Result<TmcmcState, SamplerError> {
        let n = self.options.samples;
        let before = post.counts();
        let mut rng = stream(self.options.seed, 0, STAGE_STREAM);
        let samples: Vec<Vec<f64>> = (0..n).map(|_| post.sample_prior(&mut rng)).collect();
        let ln_prior: Vec<f64> = samples.iter().map(|s| post.ln_prior(s)).collect();
        progress.begin("stage 0: prior samples", n as u64);
        let ln_likelihood = post.ln_likelihood_batch(&samples, &|| progress.advance(1));
        let init_counts = post.counts() - before;
        progress.end(&format!("stage 0: {n} prior samples, {} failed evaluations", init_counts.failures));
        Ok(TmcmcState {
            stage: 0,
            q: 0.0,
            samples,
            ln_likelihood,
            ln_prior,
            eve: (0..n as u32).collect(),
            parent: (0..n as u32).collect(),
            ln_s: vec![],
            influence: vec![0.0; n],
            var_iid: 0.0,
            var_parent: 0.0,
            init_counts,
            scale: if self.options.kernel == Kernel::Adaptive { 1.0 } else { self.options.scale },
            reweight: None,
        })
    }

    fn step(
        &self,
        post: &T,
        st: TmcmcState,
        progress: &dyn Progress,
    ) -> Result<(TmcmcState, TmcmcStage), SamplerError> {
        self.stage(post, st, progress)
    }

    fn is_finished(&self, st: &TmcmcState) -> bool {
        st.q >= 1.0 || st.stage >= self.options.max_stages
    }

    fn step_samples(&self, st: &TmcmcState) -> SampleSet {
        self.snapshot(st)
    }

    fn finish(
        &self,
        post: &T,
        st: &TmcmcState,
        stages: &[TmcmcStage],
        _: &[SampleSet],
    ) -> Result<RunResult, SamplerError> {
        if st.q < 1.0 {
            return Err(SamplerError::Failed(format!(
                "TMCMC reached max_stages = {} at q = {:.4e} < 1: the samples are not from the posterior; \
                 raise `max_stages` or `target_cov`",
                self.options.max_stages, st.q
            )));
        }
        Ok(RunResult {
            sampler: Sampler::<T>::name(self).into(),
            names: post.names().to_vec(),
            posterior: self.snapshot(st),
            log_evidence: Some(evidence_of(st)),
            steps: stages.iter().map(StepRecord::new).collect(),
            diagnostics: RunDiagnostics::new(&self.diagnostics(st, stages)),
            counts: post.counts(),
        })
    }
}
