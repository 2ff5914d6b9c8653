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

use crate::diagnostics::weight_stats;
use crate::linalg::{Cholesky, mean, weighted_mean_cov};
use crate::mh;
use crate::mh::OPTIMAL_RW_SCALE;
use crate::mixture::Mixture;
use crate::sampler::{
    LogEvidence, Progress, RunDiagnostics, RunResult, SampleSet, Sampler, SamplerError, StepRecord, null_as_nan,
};
use crate::surrogate::SurrogateOptions;
use crate::target::Target;
use pisces_core::rng::{STAGE_STREAM, Stream, stream};
use pisces_core::{EvalCounts, Posterior};
use rand::RngExt;
use serde::{Deserialize, Serialize};

/// The TMCMC mutation kernel.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Kernel {
    /// Independent-proposal + random-walk Metropolis per resampled copy, adaptive number
    /// of sweeps (the default).
    #[default]
    Adaptive,
    /// Ching & Chen's chains of random-walk steps (the paper's settings).
    Paper,
}

/// Options of the `tmcmc` sampler (`[sampler] type = "tmcmc"`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TmcmcOptions {
    /// Samples per stage (N); the paper uses 2000.
    pub samples: usize,
    /// Target coefficient of variation of the plausibility weights when choosing the next
    /// exponent (1.0 as in Ching & Chen; smaller means more, gentler stages).
    pub target_cov: f64,
    /// Scale b of the proposal covariance b²·Σ (Σ the weighted sample covariance); 0.2 as
    /// in Ching & Chen.
    pub scale: f64,
    /// Adapt b from stage to stage towards `target_acceptance`
    /// (ln b ← ln b + 2·(acceptance − target)), starting from `scale`. Off: b = `scale`
    /// throughout, as in Ching & Chen.
    pub adapt_scale: bool,
    /// Acceptance rate that `adapt_scale` steers towards.
    pub target_acceptance: f64,
    /// Extra Metropolis steps at the start of each chain before its states are kept.
    pub burn_in: usize,
    /// Longest chain: a sample chosen more often starts several chains (1 gives BASIS-like
    /// one-step chains). Unset: no limit.
    pub max_chain_length: Option<usize>,
    /// Most tempering stages; a run that has not reached q = 1 after this many stages
    /// fails (its per-stage samples are still written).
    pub max_stages: usize,
    /// Seed of every random stream of the run.
    pub seed: u64,
    /// The mutation: `"adaptive"` (the default: every resampled copy moves on its own,
    /// mixing independent proposals from a Gaussian fitted to the weighted samples with a
    /// random walk, for as many sweeps as it takes to decorrelate) or `"paper"` (Ching &
    /// Chen's chains of random-walk steps with scale `scale`, as in the paper).
    pub kernel: Kernel,
    /// Adaptive kernel: stop a stage's sweeps once every parameter's correlation between
    /// the chains' start and current positions is at most this.
    pub decorrelation: f64,
    /// Adaptive kernel: most sweeps (Metropolis steps per resampled copy) per stage.
    pub max_steps: usize,
    /// Adaptive kernel: probability that a step proposes from the fitted Gaussian (else a
    /// random-walk step with covariance (2.38²/d)·Σ, its scale adapted between stages).
    pub independent_fraction: f64,
    /// Adaptive kernel: the independent proposals are N(μ, f·Σ), μ and Σ the weighted
    /// mean and covariance of the samples at the next exponent, f this factor (1: the
    /// fitted Gaussian itself; docs/evidence.md measures why wider is worse). Not written
    /// into a run's effective configuration when 1.21, the fixed value before it was an
    /// option, so that run directories made then keep their fingerprint: resume those with
    /// `--set sampler.independent_inflation=1.21`.
    #[serde(skip_serializing_if = "is_legacy_inflation")]
    pub independent_inflation: f64,
    /// Adaptive kernel: a stage whose first sweep accepts fewer than this fraction of its
    /// independent proposals is far from Gaussian (a funnel, where a noise level sets the
    /// spread of the other parameters); it starts over with its exponent chosen for
    /// 0.7·`target_cov`, sweeps to 0.8·`decorrelation`, and proposals that mix the fitted
    /// Gaussian with Gaussians fitted to the samples re-weighted to exponents ahead
    /// (docs/evidence.md, "Funnels"). 0: off,
    /// the behaviour before this option existed; not written into a run's effective
    /// configuration when 0, so that run directories made before keep their fingerprint:
    /// resume those with `--set sampler.lookahead_acceptance=0`.
    #[serde(skip_serializing_if = "is_legacy_lookahead")]
    pub lookahead_acceptance: f64,
    /// Run the stages on an emulator of the model, refined by exact runs, with an exact
    /// correction at the end (`[sampler.surrogate]`; unset: plain TMCMC).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub surrogate: Option<SurrogateOptions>,
}

impl Default for TmcmcOptions {
    fn default() -> Self {
        TmcmcOptions {
            samples: 2000,
            target_cov: 1.0,
            scale: 0.2,
            adapt_scale: false,
            target_acceptance: 0.4,
            burn_in: 0,
            max_chain_length: None,
            max_stages: 100,
            seed: 1,
            kernel: Kernel::Adaptive,
            decorrelation: 0.25,
            max_steps: 20,
            independent_fraction: 0.9,
            independent_inflation: 1.0,
            lookahead_acceptance: 0.8,
            surrogate: None,
        }
    }
}

impl TmcmcOptions {
    /// Check ranges; errors name the field.
    pub fn validate(&self) -> Result<(), SamplerError> {
        if self.samples < 2 {
            return Err(SamplerError::options("samples", format!("must be at least 2, got {}", self.samples)));
        }
        if self.samples > u32::MAX as usize {
            return Err(SamplerError::options("samples", "too large"));
        }
        if !(self.target_cov.is_finite() && self.target_cov > 0.0) {
            return Err(SamplerError::options(
                "target_cov",
                format!("must be finite and > 0, got {}", self.target_cov),
            ));
        }
        if !(self.scale.is_finite() && self.scale > 0.0) {
            return Err(SamplerError::options("scale", format!("must be finite and > 0, got {}", self.scale)));
        }
        if !(self.target_acceptance > 0.0 && self.target_acceptance < 1.0) {
            return Err(SamplerError::options(
                "target_acceptance",
                format!("must be in (0, 1), got {}", self.target_acceptance),
            ));
        }
        if self.max_chain_length == Some(0) {
            return Err(SamplerError::options("max_chain_length", "must be at least 1 (leave it out for no limit)"));
        }
        if self.max_stages < 1 {
            return Err(SamplerError::options("max_stages", "must be at least 1"));
        }
        if !(self.decorrelation > 0.0 && self.decorrelation < 1.0) {
            return Err(SamplerError::options(
                "decorrelation",
                format!("must be in (0, 1), got {}", self.decorrelation),
            ));
        }
        if self.max_steps < 1 {
            return Err(SamplerError::options("max_steps", "must be at least 1"));
        }
        if !(self.independent_fraction >= 0.0 && self.independent_fraction <= 1.0) {
            return Err(SamplerError::options(
                "independent_fraction",
                format!("must be in [0, 1], got {}", self.independent_fraction),
            ));
        }
        if !(self.independent_inflation.is_finite()
            && self.independent_inflation > 0.0
            && self.independent_inflation <= 100.0)
        {
            return Err(SamplerError::options(
                "independent_inflation",
                format!("must be in (0, 100], got {}", self.independent_inflation),
            ));
        }
        if !(self.lookahead_acceptance >= 0.0 && self.lookahead_acceptance < 1.0) {
            return Err(SamplerError::options(
                "lookahead_acceptance",
                format!("must be in [0, 1) (0: off), got {}", self.lookahead_acceptance),
            ));
        }
        if self.kernel == Kernel::Adaptive && (self.burn_in > 0 || self.max_chain_length.is_some() || self.adapt_scale)
        {
            return Err(SamplerError::options(
                "kernel",
                "`burn_in`, `max_chain_length` and `adapt_scale` belong to kernel = \"paper\"; the adaptive kernel \
                 chooses its steps itself (`decorrelation`, `max_steps`)",
            ));
        }
        if let Some(s) = &self.surrogate {
            s.validate()?;
        }
        Ok(())
    }
}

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

    /// Stage 0 on any target (the sampler's `init`).
    pub fn init_with<T: Target>(&self, post: &T, progress: &dyn Progress) -> Result<TmcmcState, SamplerError> {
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
        })
    }

    /// One stage on any target (the sampler's `step`). `offset`, if given, adds a log-weight
    /// per current sample: q_j·(ln L_new − ln L_old) when the target's likelihood changed
    /// since the samples were drawn (their `ln_likelihood` must already be ln L_new).
    pub fn step_with<T: Target>(
        &self,
        post: &T,
        mut st: TmcmcState,
        offset: Option<&[f64]>,
        progress: &dyn Progress,
    ) -> Result<(TmcmcState, TmcmcStage), SamplerError> {
        let o = &self.options;
        let n = st.samples.len();
        let d = post.dim();
        let before = post.counts();
        let next_stage = st.stage + 1;
        // The adaptive kernel's first sweep may show a stage far from Gaussian (its
        // independent proposals accepted less than `lookahead_acceptance`): then the stage
        // starts over with gentler tempering and look-ahead proposal components.
        let mut lookahead = false;
        let (q_next, ln_w, ws, rel, chains, distinct, outs, mix, jitter, b) = loop {
            let target_cov = if lookahead { o.target_cov * LOOKAHEAD_COV } else { o.target_cov };
            let q_next = next_exponent_offset(&st.ln_likelihood, offset, st.q, target_cov)?;
            let dq = q_next - st.q;
            let ln_w: Vec<f64> = st
                .ln_likelihood
                .iter()
                .enumerate()
                .map(|(k, &l)| match offset {
                    _ if l == f64::NEG_INFINITY => l,
                    Some(off) => off[k] + dq * l,
                    None => dq * l,
                })
                .collect();
            let ws = weight_stats(&ln_w);
            // Normalised weights w/w̄.
            let rel: Vec<f64> = ln_w.iter().map(|&l| (l - ws.ln_mean).exp()).collect();

            // Proposal covariance from the weighted samples Σ.
            let (mean, cov_w) = weighted_mean_cov(&st.samples, &rel);
            let b = st.scale;
            let scale = st.samples.iter().flatten().fold(0.0f64, |a, v| a.max(v.abs()));
            let scaled = |f: f64| -> Vec<f64> { cov_w.iter().map(|v| v * f).collect() };

            // Resampling and chain starts.
            let mut rng = stream(o.seed, next_stage as u64, STAGE_STREAM);
            let counts = multinomial_counts(&rel, n, &mut rng);
            let distinct = counts.iter().filter(|c| **c > 0).count();
            let max_len = match o.kernel {
                Kernel::Paper => o.max_chain_length.unwrap_or(usize::MAX),
                Kernel::Adaptive => 1,
            };
            let mut chains: Vec<(usize, usize)> = Vec::with_capacity(distinct);
            for (k, &c) in counts.iter().enumerate() {
                let mut left = c;
                while left > 0 {
                    let len = left.min(max_len);
                    chains.push((k, len));
                    left -= len;
                }
            }
            let gentle = if lookahead { ", look-ahead proposals" } else { "" };
            progress.begin(&format!("stage {next_stage}, q = {q_next:.4e}{gentle}"), n as u64);
            match o.kernel {
                Kernel::Paper => {
                    let chol = Cholesky::new_regularised(&scaled(b * b), d, scale);
                    let outs = run_chains(post, &chol, q_next, &st, &chains, o, next_stage as u64, progress);
                    let mix =
                        Mixing { steps: 1 + o.burn_in, correlation: f64::NAN, acc_ind: f64::NAN, acc_rw: f64::NAN };
                    break (q_next, ln_w, ws, rel, chains, distinct, outs, mix, chol.jitter, b);
                }
                Kernel::Adaptive => {
                    let ind = Cholesky::new_regularised(&scaled(o.independent_inflation), d, scale);
                    let rw = Cholesky::new_regularised(
                        &scaled(b * b * OPTIMAL_RW_SCALE * OPTIMAL_RW_SCALE / d as f64),
                        d,
                        scale,
                    );
                    let jitter = ind.jitter.max(rw.jitter);
                    let mut proposal = Mixture::single(mean, ind);
                    if lookahead {
                        proposal.add_lookahead(
                            &st.samples,
                            &ln_w,
                            &st.ln_likelihood,
                            dq,
                            o.independent_inflation,
                            scale,
                        );
                    }
                    let starts: Vec<usize> = chains.iter().map(|c| c.0).collect();
                    let give_up_below = (!lookahead && o.lookahead_acceptance > 0.0).then_some(o.lookahead_acceptance);
                    let stage = next_stage as u64;
                    let decorrelation =
                        if lookahead { o.decorrelation * LOOKAHEAD_DECORRELATION } else { o.decorrelation };
                    match mutate_adaptive(
                        post,
                        o,
                        (&proposal, &rw),
                        (q_next, decorrelation),
                        &st,
                        &starts,
                        stage,
                        give_up_below,
                        progress,
                    ) {
                        Ok((outs, mix)) => break (q_next, ln_w, ws, rel, chains, distinct, outs, mix, jitter, b),
                        Err(acc) => {
                            progress.end(&format!(
                                "stage {next_stage}: {acc:.2} of the independent proposals accepted (< {}): \
                                 starting over with gentler tempering and look-ahead proposals",
                                o.lookahead_acceptance
                            ));
                            lookahead = true;
                        }
                    }
                }
            }
        };
        let mut samples = Vec::with_capacity(n);
        let mut ln_likelihood = Vec::with_capacity(n);
        let mut ln_prior = Vec::with_capacity(n);
        let mut eve = Vec::with_capacity(n);
        let mut parent = Vec::with_capacity(n);
        let (mut acc, mut prop, mut outside) = (0u64, 0u64, 0u64);
        for (out, &(k, _)) in outs.into_iter().zip(&chains) {
            acc += out.accepted;
            prop += out.proposed;
            outside += out.outside;
            for _ in 0..out.samples.len() {
                eve.push(st.eve[k]);
                parent.push(k as u32);
            }
            samples.extend(out.samples);
            ln_likelihood.extend(out.ln_l);
            ln_prior.extend(out.ln_p);
        }
        // ln S_j and its error terms d (module docs): the bridge between the stages with the
        // adaptive kernel, the paper's importance weights with its kernel or after the
        // likelihood changed (`offset`: the old likelihood of the new samples is unknown).
        let bridge = (o.kernel == Kernel::Adaptive && offset.is_none())
            .then(|| stage_bridge(&ln_w, &ln_likelihood, q_next - st.q))
            .flatten();
        let ln_s = bridge.as_ref().map_or(ws.ln_mean, |b| b.ln_s);
        let mut parent_sum = vec![0.0; st.influence.len().max(n)];
        let mut add = |e: u32, p: u32, di: f64| {
            st.influence[e as usize] += di;
            st.var_iid += di * di;
            parent_sum[p as usize] += di;
        };
        match &bridge {
            Some(b) => {
                for i in 0..n {
                    add(st.eve[i], st.parent[i], b.d_old[i]);
                }
                for k in 0..n {
                    add(eve[k], st.parent[parent[k] as usize], b.d_new[k]);
                }
            }
            None => {
                for i in 0..n {
                    add(st.eve[i], st.parent[i], (rel[i] - 1.0) / n as f64);
                }
            }
        }
        st.var_parent += parent_sum.iter().map(|v| v * v).sum::<f64>();
        let spent = post.counts() - before;
        let mut lineages = eve.clone();
        lineages.sort_unstable();
        lineages.dedup();
        st.ln_s.push(ln_s);
        let log_evidence: f64 = st.ln_s.iter().sum();
        let diag = TmcmcStage {
            stage: next_stage,
            q_previous: st.q,
            q: q_next,
            ln_s,
            log_evidence,
            weight_cov: ws.cov,
            weight_ess: ws.ess,
            distinct,
            chains: chains.len(),
            acceptance: if prop > 0 { acc as f64 / prop as f64 } else { 0.0 },
            scale: b,
            out_of_support: outside,
            proposal_jitter: jitter,
            eve_lineages: lineages.len(),
            evaluations: spent.evaluations,
            failures: spent.failures,
            steps: mix.steps,
            correlation: mix.correlation,
            acceptance_independent: mix.acc_ind,
            acceptance_walk: mix.acc_rw,
        };
        progress.end(&format!(
            "stage {next_stage}: q = {q_next:.4e}, acceptance {:.3}, {distinct} distinct, ln Z so far {log_evidence:.4}",
            diag.acceptance
        ));
        let next_scale = match o.kernel {
            Kernel::Paper if o.adapt_scale => {
                (b * (2.0 * (diag.acceptance - o.target_acceptance)).exp()).clamp(1e-3, 10.0)
            }
            Kernel::Paper => b,
            Kernel::Adaptive if mix.acc_rw.is_finite() => {
                (b * (2.0 * (mix.acc_rw - WALK_ACCEPTANCE)).exp()).clamp(1e-3, 10.0)
            }
            Kernel::Adaptive => b,
        };
        let st = TmcmcState {
            stage: next_stage,
            scale: next_scale,
            q: q_next,
            samples,
            ln_likelihood,
            ln_prior,
            eve,
            parent,
            ..st
        };
        Ok((st, diag))
    }
}

/// The state between stages: plain data, the checkpoint.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TmcmcState {
    /// Index j of the current stage (0 = prior samples).
    pub stage: usize,
    /// Its exponent q_j.
    pub q: f64,
    pub samples: Vec<Vec<f64>>,
    pub ln_likelihood: Vec<f64>,
    pub ln_prior: Vec<f64>,
    /// Stage-0 ancestor of each sample.
    pub eve: Vec<u32>,
    /// Previous-stage sample each sample's chain started from.
    pub parent: Vec<u32>,
    /// ln S_j of every completed stage.
    pub ln_s: Vec<f64>,
    /// Σ_j Σ_{i: E(i)=e} d_{j,i} for each Eve index e (see the module docs).
    pub influence: Vec<f64>,
    /// Σ_j Σ_i d_{j,i}²: the variance as if all samples were independent.
    pub var_iid: f64,
    /// Σ_j Σ_parents (Σ_{i in parent} d_{j,i})²: clustered by parent, stage by stage.
    pub var_parent: f64,
    /// Evaluations of stage 0 (the prior samples).
    pub init_counts: EvalCounts,
    /// Proposal scale b for the next stage.
    pub scale: f64,
}

/// What one stage reports.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TmcmcStage {
    /// Index of the stage produced (1, 2, …).
    pub stage: usize,
    /// Exponent of the previous stage.
    #[serde(deserialize_with = "null_as_nan::number")]
    pub q_previous: f64,
    /// Exponent of this stage.
    #[serde(deserialize_with = "null_as_nan::number")]
    pub q: f64,
    /// ln S_j = ln(Z_j/Z_{j−1}) estimated at this stage (mean weight, or the bridge: module docs).
    #[serde(deserialize_with = "null_as_nan::number")]
    pub ln_s: f64,
    /// Running log-evidence Σ ln S.
    #[serde(deserialize_with = "null_as_nan::number")]
    pub log_evidence: f64,
    /// Coefficient of variation the weights reached.
    #[serde(deserialize_with = "null_as_nan::number")]
    pub weight_cov: f64,
    /// Kish effective sample size of the weights.
    #[serde(deserialize_with = "null_as_nan::number")]
    pub weight_ess: f64,
    /// Distinct samples chosen by the resampling.
    pub distinct: usize,
    /// Chains run (distinct samples, more if chains were split).
    pub chains: usize,
    /// Accepted / proposed Metropolis moves.
    #[serde(deserialize_with = "null_as_nan::number")]
    pub acceptance: f64,
    /// Proposal scale b used in this stage.
    #[serde(deserialize_with = "null_as_nan::number")]
    pub scale: f64,
    /// Proposals outside the prior support (rejected without evaluation).
    pub out_of_support: u64,
    /// Jitter added to the proposal covariance's diagonal (0 if it was positive definite).
    #[serde(deserialize_with = "null_as_nan::number")]
    pub proposal_jitter: f64,
    /// Distinct stage-0 ancestors among this stage's samples.
    pub eve_lineages: usize,
    /// Likelihood evaluations during the stage.
    pub evaluations: u64,
    /// Failed evaluations during the stage.
    pub failures: u64,
    /// Metropolis steps per resampled copy (adaptive kernel: sweeps until decorrelated).
    pub steps: usize,
    /// Adaptive kernel: largest start-to-end correlation of a parameter after the sweeps.
    #[serde(deserialize_with = "null_as_nan::number")]
    pub correlation: f64,
    /// Adaptive kernel: acceptance of the independent and of the random-walk proposals.
    #[serde(deserialize_with = "null_as_nan::number")]
    pub acceptance_independent: f64,
    #[serde(deserialize_with = "null_as_nan::number")]
    pub acceptance_walk: f64,
}

/// What a finished TMCMC run reports beside its samples and evidence.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TmcmcDiagnostics {
    /// Why the result is degenerate or unreliable (few lineages, a stage that barely moved).
    pub warnings: Vec<String>,
    /// Stages run.
    pub stages: usize,
    /// The log-evidence and its standard error (as `RunResult::log_evidence`).
    #[serde(deserialize_with = "null_as_nan::number")]
    pub log_evidence: f64,
    #[serde(deserialize_with = "null_as_nan::number")]
    pub std_error: f64,
    /// The standard error's parts: as if the samples were independent, and from the
    /// variance between parents.
    #[serde(deserialize_with = "null_as_nan::number")]
    pub std_error_iid: f64,
    #[serde(deserialize_with = "null_as_nan::number")]
    pub std_error_parent: f64,
    /// How `std_error` is estimated, in words.
    pub std_error_method: String,
    /// Distinct stage-0 ancestors among the final samples.
    pub eve_lineages: usize,
    /// Evaluations of the prior stage (stage 0).
    pub prior_stage: EvalCounts,
    /// Mean acceptance rate over the stages.
    #[serde(deserialize_with = "null_as_nan::number")]
    pub acceptance_mean: f64,
}

/// Fewer surviving stage-0 lineages than this make the evidence standard error unreliable
/// (a warning in the run's diagnostics).
pub const MIN_LINEAGES: usize = 30;

/// Choose the next exponent: the largest q' ∈ (q, 1] with CoV(L^{q'−q}) ≤ `target_cov`
/// (bisection on the increment after bracketing by halving; the CoV is non-decreasing in
/// the increment). Samples with ln L = −∞ get weight 0; if they alone already push the
/// CoV above the target (more than a fraction target²/(1+target²) failed), the CoV is
/// taken over the finite samples only. Returns 1 when the whole remaining step fits.
pub fn next_exponent(ln_l: &[f64], q: f64, target_cov: f64) -> Result<f64, SamplerError> {
    next_exponent_offset(ln_l, None, q, target_cov)
}

/// [`next_exponent`] for weights exp(offset_k + (q' − q)·ln L_k): the offsets carry a
/// change of target at fixed q (the surrogate's emulator refined between stages). If the
/// offsets alone exceed the target CoV, returns q (a stage that only re-weights and moves).
pub fn next_exponent_offset(
    ln_l: &[f64],
    offset: Option<&[f64]>,
    q: f64,
    target_cov: f64,
) -> Result<f64, SamplerError> {
    if let Some(off) = offset {
        return next_exponent_shifted(ln_l, off, q, target_cov);
    }
    if ln_l.contains(&f64::INFINITY) {
        return Err(SamplerError::Failed("a log-likelihood is +inf".into()));
    }
    let max = ln_l.iter().copied().filter(|v| v.is_finite()).fold(f64::NEG_INFINITY, f64::max);
    if !max.is_finite() {
        return Err(SamplerError::Failed(
            "every sample has zero likelihood (all evaluations failed or gave ln L = -inf)".into(),
        ));
    }
    let n_finite = ln_l.iter().filter(|v| v.is_finite()).count();
    let p0 = 1.0 - n_finite as f64 / ln_l.len() as f64;
    let finite_only = p0 > 0.0 && (p0 / (1.0 - p0)).sqrt() >= target_cov;
    let cov = |dq: f64| -> f64 {
        let (mut s1, mut s2, mut n) = (0.0, 0.0, 0.0);
        for &l in ln_l {
            if l.is_finite() {
                let w = (dq * (l - max)).exp();
                s1 += w;
                s2 += w * w;
                n += 1.0;
            } else if !finite_only {
                n += 1.0;
            }
        }
        let m = s1 / n;
        (s2 / n - m * m).max(0.0).sqrt() / m
    };
    let room = 1.0 - q;
    if room <= 0.0 || cov(room) <= target_cov {
        return Ok(1.0);
    }
    // Bracket: halve until the CoV is at or below the target.
    let mut hi = room;
    let mut lo;
    loop {
        lo = 0.5 * hi;
        if lo == 0.0 {
            return Err(SamplerError::Failed("cannot find a tempering increment (likelihoods overflow)".into()));
        }
        if cov(lo) <= target_cov {
            break;
        }
        hi = lo;
    }
    Ok(q + bisect(&cov, lo, hi, target_cov)).map(|next| if next >= 1.0 { 1.0 } else { next })
}

/// The largest increment in [lo, hi] with cov ≤ target (cov non-decreasing, cov(lo) ≤ target).
fn bisect(cov: &dyn Fn(f64) -> f64, mut lo: f64, mut hi: f64, target_cov: f64) -> f64 {
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if mid <= lo || mid >= hi {
            break;
        }
        if cov(mid) > target_cov { hi = mid } else { lo = mid }
    }
    lo
}

fn next_exponent_shifted(ln_l: &[f64], off: &[f64], q: f64, target_cov: f64) -> Result<f64, SamplerError> {
    if ln_l.contains(&f64::INFINITY) || off.iter().any(|v| v.is_nan() || *v == f64::INFINITY) {
        return Err(SamplerError::Failed("a log-likelihood is +inf or NaN".into()));
    }
    if !ln_l.iter().any(|v| v.is_finite()) {
        return Err(SamplerError::Failed(
            "every sample has zero likelihood (all evaluations failed or gave ln L = -inf)".into(),
        ));
    }
    // Weights of failed samples (ln L = −∞) are 0 and counted, as in `next_exponent`.
    let cov = |dq: f64| -> f64 {
        let lw = |k: usize| if ln_l[k].is_finite() { off[k] + dq * ln_l[k] } else { f64::NEG_INFINITY };
        let max = (0..ln_l.len()).map(lw).fold(f64::NEG_INFINITY, f64::max);
        let (mut s1, mut s2) = (0.0, 0.0);
        for k in 0..ln_l.len() {
            let w = (lw(k) - max).exp();
            s1 += w;
            s2 += w * w;
        }
        let n = ln_l.len() as f64;
        let m = s1 / n;
        (s2 / n - m * m).max(0.0).sqrt() / m
    };
    let room = 1.0 - q;
    if room <= 0.0 || cov(room) <= target_cov {
        return Ok(1.0);
    }
    if cov(0.0) > target_cov {
        return Ok(q);
    }
    let (lo, hi) = (0.0, room);
    Ok(q + bisect(&cov, lo, hi, target_cov)).map(|next| if next >= 1.0 { 1.0 } else { next })
}

/// A stage's bridged ln S_j with its linearised error terms (module docs) for the old and
/// the mutated samples.
struct StageBridge {
    ln_s: f64,
    d_old: Vec<f64>,
    d_new: Vec<f64>,
}

/// One stage's ln S_j by the optimal bridge between f_j and f_{j+1} (Meng & Wong 1996;
/// Bennett's acceptance ratio), from both sides: the old samples with their log-weights
/// `w_old` = Δq·ln L (−∞ for a failed evaluation) and the mutated samples with `ln_l_new`,
/// twice the draws of the one-sided weights mean.
fn stage_bridge(w_old: &[f64], ln_l_new: &[f64], dq: f64) -> Option<StageBridge> {
    let w_new: Vec<f64> = ln_l_new.iter().map(|l| dq * l).collect();
    // p₁ = f_{j+1} (drawn: the new samples), p₂ = f_j (the old), l = ln p̃₁ − ln p̃₂ = Δq·ln L.
    let (c, _) = crate::evidence::optimal_bridge(&w_new, w_old)?;
    let (n1, n2) = (w_new.len() as f64, w_old.len() as f64);
    let (s1, s2) = (n1 / (n1 + n2), n2 / (n1 + n2));
    // The estimating equation mean_old a − mean_new b = 0 at ln r = c.
    let a: Vec<f64> = w_old.iter().map(|&w| 1.0 / (s1 + s2 * (c - w).exp())).collect();
    let b: Vec<f64> = w_new.iter().map(|&w| 1.0 / (s1 * (w - c).exp() + s2)).collect();
    let (ma, mb) = (mean(&a), mean(&b));
    let jac = mean(&a.iter().map(|a| a * (1.0 - s1 * a)).collect::<Vec<_>>())
        + mean(&b.iter().map(|b| b * (1.0 - s2 * b)).collect::<Vec<_>>());
    if jac.is_nan() || jac <= 0.0 {
        return None;
    }
    Some(StageBridge {
        ln_s: c,
        d_old: a.iter().map(|a| (a - ma) / (n2 * jac)).collect(),
        d_new: b.iter().map(|b| -(b - mb) / (n1 * jac)).collect(),
    })
}

/// Multinomial resampling: `n` draws with probabilities ∝ `weights` (non-negative, at
/// least one positive); returns the count of each index.
pub fn multinomial_counts(weights: &[f64], n: usize, rng: &mut Stream) -> Vec<usize> {
    let mut cum = Vec::with_capacity(weights.len());
    let mut total = 0.0;
    for &w in weights {
        total += w.max(0.0);
        cum.push(total);
    }
    let last_positive = weights.iter().rposition(|w| *w > 0.0).unwrap_or(weights.len() - 1);
    let mut counts = vec![0usize; weights.len()];
    for _ in 0..n {
        let u = rng.random::<f64>() * total;
        let idx = cum.partition_point(|c| *c <= u).min(last_positive);
        counts[idx] += 1;
    }
    counts
}

/// The adaptive kernel's inflation of the independent proposals before it was an option.
const LEGACY_INFLATION: f64 = 1.21;

fn is_legacy_inflation(f: &f64) -> bool {
    *f == LEGACY_INFLATION
}
/// Adaptive kernel: acceptance rate the random-walk scale is steered to between stages.
const WALK_ACCEPTANCE: f64 = 0.3;
/// Adaptive kernel, a stage started over with look-ahead proposals: its exponent is chosen
/// for this fraction of `target_cov` (gentler stages give the mutation more sweeps per
/// unit of tempering).
const LOOKAHEAD_COV: f64 = 0.7;
/// Adaptive kernel, a stage started over with look-ahead proposals: its sweeps continue to
/// this fraction of `decorrelation` (0.2 at the default 0.25: on the funnel of
/// docs/evidence.md, 0.25 there left ln Z 0.33 low in the ln s parametrisation, 0.2 0.10).
const LOOKAHEAD_DECORRELATION: f64 = 0.8;

/// `lookahead_acceptance` before it was an option: no look-ahead.
fn is_legacy_lookahead(a: &f64) -> bool {
    *a == 0.0
}

/// How a stage's mutation went.
struct Mixing {
    steps: usize,
    correlation: f64,
    acc_ind: f64,
    acc_rw: f64,
}

/// The adaptive kernel: every resampled copy c (starting at `starts[c]`) is its own chain
/// with stream (seed, stage, c). Sweeps of one Metropolis step per chain, each step an
/// independent proposal from the mixture `ind` with probability `independent_fraction`,
/// else a random-walk step with covariance `rw`, until every parameter's correlation
/// between the chains' starts and current states is at most `decorrelation` (the option's,
/// or less on a look-ahead stage), at most `max_steps` sweeps. `Err(acceptance)` if
/// `give_up_below` is given and the first sweep's independent proposals were accepted less
/// often than that.
#[allow(clippy::too_many_arguments)]
fn mutate_adaptive<T: Target>(
    post: &T,
    o: &TmcmcOptions,
    (ind, rw): (&Mixture, &Cholesky),
    (q, decorrelation): (f64, f64),
    st: &TmcmcState,
    starts: &[usize],
    stage: u64,
    give_up_below: Option<f64>,
    progress: &dyn Progress,
) -> Result<(Vec<ChainOut>, Mixing), f64> {
    struct Chain {
        x: Vec<f64>,
        ll: f64,
        lp: f64,
        rng: Stream,
        /// Proposed and accepted independent moves, proposed and accepted random-walk
        /// moves, moves outside the support.
        counts: [u64; 5],
        /// Where this round's move is counted: 0 independent, 2 random walk.
        slot: usize,
    }
    impl mh::Chain for Chain {
        fn point(&mut self) -> (&mut Vec<f64>, &mut f64, &mut f64) {
            (&mut self.x, &mut self.ll, &mut self.lp)
        }
    }
    let mut chains: Vec<Chain> = starts
        .iter()
        .enumerate()
        .map(|(c, &k)| Chain {
            x: st.samples[k].clone(),
            ll: st.ln_likelihood[k],
            lp: st.ln_prior[k],
            rng: stream(o.seed, stage, c as u64),
            counts: [0; 5],
            slot: 0,
        })
        .collect();
    let d = post.dim();
    let n = chains.len();
    let x0: Vec<Vec<f64>> = chains.iter().map(|c| c.x.clone()).collect();
    let mut steps = 0;
    let mut corr = 1.0;
    while steps < o.max_steps {
        let decisions = mh::step(post, q, &mut chains, |_, c| {
            let pick: f64 = c.rng.random();
            let independent = pick < o.independent_fraction;
            let (y, ln_q) = if independent {
                let (y, _) = ind.sample(&mut c.rng);
                let ln_q = ind.ln_pdf(&c.x) - ind.ln_pdf(&y);
                (y, ln_q)
            } else {
                (rw.sample(&c.x, &mut c.rng), 0.0)
            };
            let u: f64 = c.rng.random();
            c.slot = if independent { 0 } else { 2 };
            c.counts[c.slot] += 1;
            let Some(ln_prior) = mh::ln_prior_inside(post, &y) else {
                c.counts[4] += 1;
                return None;
            };
            Some(mh::Move { y, ln_prior, ln_q, u })
        });
        for (c, d) in chains.iter_mut().zip(decisions) {
            if d.is_some_and(|d| d.accepted) {
                c.counts[c.slot + 1] += 1;
            }
        }
        steps += 1;
        if let Some(min) = give_up_below
            && steps == 1
        {
            let (p, a) = chains.iter().fold((0u64, 0u64), |(p, a), c| (p + c.counts[0], a + c.counts[1]));
            if p > 0 && (a as f64) < min * p as f64 {
                return Err(a as f64 / p as f64);
            }
        }
        // Largest |correlation| between start and current value over the parameters.
        corr = 0.0f64;
        for j in 0..d {
            let (m0, m1) = (
                x0.iter().map(|x| x[j]).sum::<f64>() / n as f64,
                chains.iter().map(|c| c.x[j]).sum::<f64>() / n as f64,
            );
            let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
            for (a, c) in x0.iter().zip(&chains) {
                let (p, r) = (a[j] - m0, c.x[j] - m1);
                sxy += p * r;
                sxx += p * p;
                syy += r * r;
            }
            if sxx > 0.0 && syy > 0.0 {
                corr = corr.max((sxy / (sxx * syy).sqrt()).abs());
            }
        }
        if corr <= decorrelation {
            break;
        }
    }
    progress.advance(n as u64);
    let mut tot = [0u64; 5];
    for c in &chains {
        for (t, v) in tot.iter_mut().zip(&c.counts) {
            *t += v;
        }
    }
    let rate = |a: u64, p: u64| if p > 0 { a as f64 / p as f64 } else { f64::NAN };
    let mix = Mixing { steps, correlation: corr, acc_ind: rate(tot[1], tot[0]), acc_rw: rate(tot[3], tot[2]) };
    let outs = chains
        .into_iter()
        .map(|c| ChainOut {
            samples: vec![c.x],
            ln_l: vec![c.ll],
            ln_p: vec![c.lp],
            accepted: c.counts[1] + c.counts[3],
            proposed: c.counts[0] + c.counts[2],
            outside: c.counts[4],
        })
        .collect();
    Ok((outs, mix))
}

struct ChainOut {
    samples: Vec<Vec<f64>>,
    ln_l: Vec<f64>,
    ln_p: Vec<f64>,
    accepted: u64,
    proposed: u64,
    outside: u64,
}

/// The paper's kernel: from each start `(k, len)` (chain c with stream (seed, stage, c)) a
/// random-walk Metropolis chain of `burn_in + len` steps with proposal `chol`, keeping the
/// last `len` states. The chains advance in lockstep, one step each per round, so that
/// every round's evaluations form one batch.
#[allow(clippy::too_many_arguments)]
fn run_chains<T: Target>(
    post: &T,
    chol: &Cholesky,
    q: f64,
    st: &TmcmcState,
    starts: &[(usize, usize)],
    o: &TmcmcOptions,
    stage: u64,
    progress: &dyn Progress,
) -> Vec<ChainOut> {
    struct Walker {
        x: Vec<f64>,
        ll: f64,
        lp: f64,
        rng: Stream,
        steps: usize,
        out: ChainOut,
    }
    impl mh::Chain for Walker {
        fn point(&mut self) -> (&mut Vec<f64>, &mut f64, &mut f64) {
            (&mut self.x, &mut self.ll, &mut self.lp)
        }
    }
    let mut walkers: Vec<Walker> = starts
        .iter()
        .enumerate()
        .map(|(c, &(k, len))| Walker {
            x: st.samples[k].clone(),
            ll: st.ln_likelihood[k],
            lp: st.ln_prior[k],
            rng: stream(o.seed, stage, c as u64),
            steps: o.burn_in + len,
            out: ChainOut {
                samples: Vec::with_capacity(len),
                ln_l: Vec::with_capacity(len),
                ln_p: Vec::with_capacity(len),
                accepted: 0,
                proposed: 0,
                outside: 0,
            },
        })
        .collect();
    let rounds = walkers.iter().map(|w| w.steps).max().unwrap_or(0);
    for it in 0..rounds {
        let decisions = mh::step(post, q, &mut walkers, |_, w| {
            if it >= w.steps {
                return None;
            }
            let y = chol.sample(&w.x, &mut w.rng);
            let u: f64 = w.rng.random();
            w.out.proposed += 1;
            let Some(ln_prior) = mh::ln_prior_inside(post, &y) else {
                w.out.outside += 1;
                return None;
            };
            Some(mh::Move { y, ln_prior, ln_q: 0.0, u })
        });
        let mut kept = 0;
        for (w, d) in walkers.iter_mut().zip(decisions) {
            if it >= w.steps {
                continue;
            }
            if d.is_some_and(|d| d.accepted) {
                w.out.accepted += 1;
            }
            if it >= o.burn_in {
                w.out.samples.push(w.x.clone());
                w.out.ln_l.push(w.ll);
                w.out.ln_p.push(w.lp);
                kept += 1;
            }
        }
        progress.advance(kept);
    }
    walkers.into_iter().map(|w| w.out).collect()
}

impl Sampler for Tmcmc {
    type State = TmcmcState;
    type Diagnostics = TmcmcStage;

    fn name(&self) -> &'static str {
        "tmcmc"
    }

    fn init(&self, post: &Posterior, progress: &dyn Progress) -> Result<TmcmcState, SamplerError> {
        self.init_with(post, progress)
    }

    fn step(
        &self,
        post: &Posterior,
        st: TmcmcState,
        progress: &dyn Progress,
    ) -> Result<(TmcmcState, TmcmcStage), SamplerError> {
        self.step_with(post, st, None, progress)
    }

    fn is_finished(&self, st: &TmcmcState) -> bool {
        st.q >= 1.0 || st.stage >= self.options.max_stages
    }

    fn step_samples(&self, st: &TmcmcState) -> SampleSet {
        self.snapshot(st)
    }

    fn finish(
        &self,
        post: &Posterior,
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
            sampler: self.name().into(),
            names: post.names().to_vec(),
            posterior: self.snapshot(st),
            log_evidence: Some(evidence_of(st)),
            steps: stages.iter().map(StepRecord::new).collect(),
            diagnostics: RunDiagnostics::new(&self.diagnostics(st, stages)),
            counts: post.counts(),
        })
    }
}

/// The log-evidence and its standard error from a state (any stage: the partial sum).
pub fn evidence_of(st: &TmcmcState) -> LogEvidence {
    let n = st.influence.len() as f64;
    let var: f64 = st.influence.iter().map(|u| u * u).sum::<f64>() * if n > 1.0 { n / (n - 1.0) } else { 1.0 };
    LogEvidence { value: st.ln_s.iter().sum(), std_error: var.sqrt() }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The stage bridge between f_A = N(0, 1) (normalised) and f̃_B = exp(−(x−μ)²/2), μ = 1.5
    /// (equal widths, so both sides' error terms count alike): ln(Z_B/Z_A) = ln √(2π) exactly.
    /// Over 400 replications of N = 500 per side, the mean estimate is within 4 standard
    /// errors of the mean (sd/√400) of the truth, and the linearised error terms' √Σd²
    /// matches the replications' sd within 15 % (the Monte Carlo error of a sample sd from
    /// 400 draws is about 3.5 %). A one-sided weights mean on the same draws has a larger spread.
    #[test]
    fn stage_bridge_is_unbiased_with_the_right_error() {
        use rand_distr::{Distribution, StandardNormal};
        let mu: f64 = 1.5;
        let truth = 0.5 * (2.0 * std::f64::consts::PI).ln();
        let omega = |x: f64| -(x - mu).powi(2) / 2.0 + x * x / 2.0 + truth;
        let (reps, n) = (400, 500);
        let (mut est, mut se, mut one_sided) = (vec![], vec![], vec![]);
        for r in 0..reps {
            let mut rng = stream(7, r, 0);
            let z = |rng: &mut Stream| -> f64 { StandardNormal.sample(rng) };
            let w_old: Vec<f64> = (0..n).map(|_| omega(z(&mut rng))).collect();
            let w_new: Vec<f64> = (0..n).map(|_| omega(mu + z(&mut rng))).collect();
            let b = stage_bridge(&w_old, &w_new, 1.0).unwrap();
            est.push(b.ln_s);
            se.push(b.d_old.iter().chain(&b.d_new).map(|d| d * d).sum::<f64>().sqrt());
            one_sided.push(weight_stats(&w_old).ln_mean);
        }
        let mean_sd = |v: &[f64]| {
            let (m, var) = crate::linalg::mean_var(v);
            (m, var.sqrt())
        };
        let (m, sd) = mean_sd(&est);
        let mean_se = mean(&se);
        assert!((m - truth).abs() < 4.0 * sd / (reps as f64).sqrt(), "mean {m} vs {truth} (sd {sd})");
        assert!((mean_se / sd - 1.0).abs() < 0.15, "linearised s.e. {mean_se} vs spread {sd}");
        assert!(sd < mean_sd(&one_sided).1, "bridge sd {sd} not below the one-sided mean's");
    }

    fn cov_at(ln_l: &[f64], dq: f64) -> f64 {
        let lw: Vec<f64> = ln_l.iter().map(|&l| if l == f64::NEG_INFINITY { l } else { dq * l }).collect();
        weight_stats(&lw).cov
    }

    #[test]
    fn exponent_hits_target_cov() {
        let mut rng = stream(5, 0, 0);
        let ln_l: Vec<f64> = (0..1000).map(|_| -5000.0 * rng.random::<f64>().powi(2)).collect();
        let q1 = next_exponent(&ln_l, 0.0, 1.0).unwrap();
        assert!(q1 > 0.0 && q1 < 1.0);
        assert!((cov_at(&ln_l, q1) - 1.0).abs() < 1e-9, "{}", cov_at(&ln_l, q1));
        let q2 = next_exponent(&ln_l, q1, 0.5).unwrap();
        assert!((cov_at(&ln_l, q2 - q1) - 0.5).abs() < 1e-9);
        // Tiny increments for very peaked likelihoods.
        let peaked: Vec<f64> = ln_l.iter().map(|l| l * 1e9).collect();
        let q = next_exponent(&peaked, 0.0, 1.0).unwrap();
        assert!(q > 0.0 && q < 1e-8 && (cov_at(&peaked, q) - 1.0).abs() < 1e-9);
    }

    #[test]
    fn exponent_capped_and_degenerate_cases() {
        // Flat likelihood: one step to q = 1.
        assert_eq!(next_exponent(&[-3.0; 50], 0.0, 1.0).unwrap(), 1.0);
        // Gentle likelihood: capped at 1.
        let gentle: Vec<f64> = (0..100).map(|i| -0.001 * i as f64).collect();
        assert_eq!(next_exponent(&gentle, 0.3, 1.0).unwrap(), 1.0);
        // A few failed samples: target still met, counting them as weight 0.
        let mut l: Vec<f64> = (0..100).map(|i| -(i as f64)).collect();
        l[3] = f64::NEG_INFINITY;
        l[50] = f64::NEG_INFINITY;
        let q = next_exponent(&l, 0.0, 1.0).unwrap();
        assert!((cov_at(&l, q) - 1.0).abs() < 1e-9);
        // Most samples failed: CoV over the finite ones.
        let mut m = vec![f64::NEG_INFINITY; 100];
        for (i, v) in m.iter_mut().enumerate().take(30) {
            *v = -10.0 * i as f64;
        }
        let q = next_exponent(&m, 0.0, 1.0).unwrap();
        let fin: Vec<f64> = m[..30].to_vec();
        assert!(q > 0.0 && (cov_at(&fin, q) - 1.0).abs() < 1e-9);
        assert!(next_exponent(&[f64::NEG_INFINITY; 10], 0.0, 1.0).is_err());
        assert_eq!(next_exponent(&[-1.0, -2.0], 1.0, 1.0).unwrap(), 1.0);
    }

    /// Counts sum to N; over R replications the mean count of index k is N·p_k within
    /// 5 standard errors (sd of a count is sqrt(N p (1−p)), of its mean that / sqrt(R)).
    #[test]
    fn resampling_counts_sum_to_n_and_are_unbiased() {
        let w = [0.1, 0.0, 2.0, 0.5, 1.4, 0.0];
        let total: f64 = w.iter().sum();
        let (n, reps) = (200, 400);
        let mut sums = [0.0f64; 6];
        for r in 0..reps {
            let c = multinomial_counts(&w, n, &mut stream(9, r, STAGE_STREAM));
            assert_eq!(c.iter().sum::<usize>(), n);
            assert_eq!(c[1] + c[5], 0);
            for k in 0..6 {
                sums[k] += c[k] as f64;
            }
        }
        for k in 0..6 {
            let p = w[k] / total;
            let mean = sums[k] / reps as f64;
            let se = (n as f64 * p * (1.0 - p) / reps as f64).sqrt();
            assert!((mean - n as f64 * p).abs() <= 5.0 * se + 1e-12, "k {k}: {mean} vs {}", n as f64 * p);
        }
    }

    #[test]
    fn options_validate_names_fields() {
        let e = TmcmcOptions { samples: 1, ..Default::default() }.validate().unwrap_err();
        assert!(e.to_string().contains("`samples`"), "{e}");
        let e = TmcmcOptions { max_chain_length: Some(0), ..Default::default() }.validate().unwrap_err();
        assert!(e.to_string().contains("max_chain_length"));
        assert!(TmcmcOptions { scale: -1.0, ..Default::default() }.validate().is_err());
        assert!(TmcmcOptions { target_cov: f64::NAN, ..Default::default() }.validate().is_err());
    }
}
