//! One TMCMC stage j → j+1 (module docs of `tmcmc`): the next exponent and its weights,
//! resampling, mutation (started over with look-ahead proposals on a funnel), evidence.

use super::evidence::{add_error_terms, stage_bridge};
use super::mutation::{
    ChainOut, LOOKAHEAD_COV, LOOKAHEAD_DECORRELATION, Mixing, mutate_adaptive, next_scale, run_chains,
};
use super::resample::{chain_starts, ln_weights, multinomial_counts};
use super::schedule::next_exponent_offset;
use super::{Kernel, Tmcmc, TmcmcStage, TmcmcState};
use crate::diagnostics::{WeightStats, weight_stats};
use crate::linalg::{Cholesky, weighted_mean_cov};
use crate::mh::OPTIMAL_RW_SCALE;
use crate::mixture::Mixture;
use crate::sampler::{Progress, SamplerError};
use crate::target::Target;
use pisces_core::rng::{STAGE_STREAM, stream};

/// A stage's weights at its next exponent and the weighted moments of the current samples.
struct Tempered {
    q_next: f64,
    /// Log plausibility weights, their statistics, and the normalised weights w/w̄.
    ln_w: Vec<f64>,
    ws: WeightStats,
    rel: Vec<f64>,
    /// Weighted mean and covariance Σ of the samples.
    mean: Vec<f64>,
    cov_w: Vec<f64>,
}

/// A stage whose mutation went through: what the rest of the stage is built from.
struct Mutated {
    tempered: Tempered,
    /// The chains run, `(start sample, length)`, and the distinct starts among them.
    chains: Vec<(usize, usize)>,
    distinct: usize,
    outs: Vec<ChainOut>,
    mix: Mixing,
    /// Jitter added to the proposal covariance, and the proposal scale b used.
    jitter: f64,
    b: f64,
}

/// The mutated chains' states in chain order: the next stage's samples and their lineage.
struct Population {
    samples: Vec<Vec<f64>>,
    ln_likelihood: Vec<f64>,
    ln_prior: Vec<f64>,
    eve: Vec<u32>,
    parent: Vec<u32>,
    accepted: u64,
    proposed: u64,
    outside: u64,
}

/// `cov` scaled by `f`.
fn scaled(cov: &[f64], f: f64) -> Vec<f64> {
    cov.iter().map(|v| v * f).collect()
}

impl Tmcmc {
    /// One stage on any target (the sampler's `step`). The state's `reweight`, if set, adds
    /// a log-weight per current sample (the target's likelihood changed since they were drawn).
    pub(super) fn stage<T: Target + ?Sized>(
        &self,
        post: &T,
        mut st: TmcmcState,
        progress: &dyn Progress,
    ) -> Result<(TmcmcState, TmcmcStage), SamplerError> {
        let reweight = st.reweight.take();
        let offset = reweight.as_deref();
        let o = &self.options;
        let n = st.samples.len();
        let before = post.counts();
        let next_stage = st.stage + 1;
        // The adaptive kernel's first sweep may show a stage far from Gaussian (its
        // independent proposals accepted less than `lookahead_acceptance`): then the stage
        // starts over with gentler tempering and look-ahead proposal components.
        let mut lookahead = false;
        let m = loop {
            match self.mutate_stage(post, &st, offset, lookahead, progress)? {
                Ok(m) => break m,
                Err(acc) => {
                    progress.end(&format!(
                        "stage {next_stage}: {acc:.2} of the independent proposals accepted (< {}): \
                         starting over with gentler tempering and look-ahead proposals",
                        o.lookahead_acceptance
                    ));
                    lookahead = true;
                }
            }
        };
        let q_next = m.tempered.q_next;
        let pop = gather(m.outs, &m.chains, &st.eve, n);
        // ln S_j and its error terms d (module docs): the bridge between the stages with the
        // adaptive kernel, the paper's importance weights with its kernel or after the
        // likelihood changed (`offset`: the old likelihood of the new samples is unknown).
        let bridge = (o.kernel == Kernel::Adaptive && offset.is_none())
            .then(|| stage_bridge(&m.tempered.ln_w, &pop.ln_likelihood, q_next - st.q))
            .flatten();
        let ln_s = bridge.as_ref().map_or(m.tempered.ws.ln_mean, |b| b.ln_s);
        add_error_terms(&mut st, bridge.as_ref(), &m.tempered.rel, &pop.eve, &pop.parent);
        let spent = post.counts() - before;
        let mut lineages = pop.eve.clone();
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
            weight_cov: m.tempered.ws.cov,
            weight_ess: m.tempered.ws.ess,
            distinct: m.distinct,
            chains: m.chains.len(),
            acceptance: if pop.proposed > 0 { pop.accepted as f64 / pop.proposed as f64 } else { 0.0 },
            scale: m.b,
            out_of_support: pop.outside,
            proposal_jitter: m.jitter,
            eve_lineages: lineages.len(),
            evaluations: spent.evaluations,
            failures: spent.failures,
            steps: m.mix.steps,
            correlation: m.mix.correlation,
            acceptance_independent: m.mix.acc_ind,
            acceptance_walk: m.mix.acc_rw,
        };
        progress.end(&format!(
            "stage {next_stage}: q = {q_next:.4e}, acceptance {:.3}, {} distinct, ln Z so far {log_evidence:.4}",
            diag.acceptance, m.distinct
        ));
        let st = TmcmcState {
            stage: next_stage,
            scale: next_scale(o, m.b, diag.acceptance, &m.mix),
            q: q_next,
            samples: pop.samples,
            ln_likelihood: pop.ln_likelihood,
            ln_prior: pop.ln_prior,
            eve: pop.eve,
            parent: pop.parent,
            ..st
        };
        Ok((st, diag))
    }

    /// One try at the stage's tempering, resampling and mutation: `Ok(Err(acceptance))`
    /// when the adaptive kernel gave up after its first sweep (tried without `lookahead`).
    fn mutate_stage<T: Target + ?Sized>(
        &self,
        post: &T,
        st: &TmcmcState,
        offset: Option<&[f64]>,
        lookahead: bool,
        progress: &dyn Progress,
    ) -> Result<Result<Mutated, f64>, SamplerError> {
        let o = &self.options;
        let n = st.samples.len();
        let next_stage = st.stage + 1;
        let tempered = self.temper(st, offset, lookahead)?;
        let b = st.scale;
        let scale = st.samples.iter().flatten().fold(0.0f64, |a, v| a.max(v.abs()));

        // Resampling and chain starts.
        let mut rng = stream(o.seed, next_stage as u64, STAGE_STREAM);
        let counts = multinomial_counts(&tempered.rel, n, &mut rng);
        let distinct = counts.iter().filter(|c| **c > 0).count();
        let max_len = match o.kernel {
            Kernel::Paper => o.max_chain_length.unwrap_or(usize::MAX),
            Kernel::Adaptive => 1,
        };
        let chains = chain_starts(&counts, max_len);
        let gentle = if lookahead { ", look-ahead proposals" } else { "" };
        progress.begin(&format!("stage {next_stage}, q = {:.4e}{gentle}", tempered.q_next), n as u64);
        let d = post.dim();
        let stage = next_stage as u64;
        let (outs, mix, jitter) = match o.kernel {
            Kernel::Paper => {
                let chol = Cholesky::new_regularised(&scaled(&tempered.cov_w, b * b), d, scale);
                let outs = run_chains(post, &chol, tempered.q_next, st, &chains, o, stage, progress);
                let mix = Mixing { steps: 1 + o.burn_in, correlation: f64::NAN, acc_ind: f64::NAN, acc_rw: f64::NAN };
                (outs, mix, chol.jitter)
            }
            Kernel::Adaptive => {
                match self.mutate_adaptive_stage(post, st, &tempered, &chains, (b, scale), lookahead, progress) {
                    Ok(m) => m,
                    Err(acc) => return Ok(Err(acc)),
                }
            }
        };
        Ok(Ok(Mutated { tempered, chains, distinct, outs, mix, jitter, b }))
    }

    /// The next exponent (for a gentler target CoV on a look-ahead stage), the weights it
    /// gives the current samples and their weighted moments.
    fn temper(&self, st: &TmcmcState, offset: Option<&[f64]>, lookahead: bool) -> Result<Tempered, SamplerError> {
        let o = &self.options;
        let target_cov = if lookahead { o.target_cov * LOOKAHEAD_COV } else { o.target_cov };
        let q_next = next_exponent_offset(&st.ln_likelihood, offset, st.q, target_cov)?;
        let dq = q_next - st.q;
        let ln_w = ln_weights(&st.ln_likelihood, offset, dq);
        let ws = weight_stats(&ln_w);
        // Normalised weights w/w̄.
        let rel: Vec<f64> = ln_w.iter().map(|&l| (l - ws.ln_mean).exp()).collect();

        // Proposal covariance from the weighted samples Σ.
        let (mean, cov_w) = weighted_mean_cov(&st.samples, &rel);
        Ok(Tempered { q_next, ln_w, ws, rel, mean, cov_w })
    }

    /// The adaptive kernel on a stage: proposals fitted to the weighted samples (with
    /// look-ahead components on a look-ahead stage) for every resampled copy, `b` the
    /// random-walk scale, `scale` the samples' largest magnitude (for the jitter).
    /// Returns the chains, their mixing and the proposals' jitter, or `Err(acceptance)`.
    #[allow(clippy::too_many_arguments)]
    fn mutate_adaptive_stage<T: Target + ?Sized>(
        &self,
        post: &T,
        st: &TmcmcState,
        t: &Tempered,
        chains: &[(usize, usize)],
        (b, scale): (f64, f64),
        lookahead: bool,
        progress: &dyn Progress,
    ) -> Result<(Vec<ChainOut>, Mixing, f64), f64> {
        let o = &self.options;
        let d = post.dim();
        let ind = Cholesky::new_regularised(&scaled(&t.cov_w, o.independent_inflation), d, scale);
        let rw = Cholesky::new_regularised(
            &scaled(&t.cov_w, b * b * OPTIMAL_RW_SCALE * OPTIMAL_RW_SCALE / d as f64),
            d,
            scale,
        );
        let jitter = ind.jitter.max(rw.jitter);
        let mut proposal = Mixture::single(t.mean.clone(), ind);
        if lookahead {
            let dq = t.q_next - st.q;
            proposal.add_lookahead(&st.samples, &t.ln_w, &st.ln_likelihood, dq, o.independent_inflation, scale);
        }
        let starts: Vec<usize> = chains.iter().map(|c| c.0).collect();
        let give_up_below = (!lookahead && o.lookahead_acceptance > 0.0).then_some(o.lookahead_acceptance);
        let stage = (st.stage + 1) as u64;
        let decorrelation = if lookahead { o.decorrelation * LOOKAHEAD_DECORRELATION } else { o.decorrelation };
        let q = t.q_next;
        mutate_adaptive(post, o, (&proposal, &rw), (q, decorrelation), st, &starts, stage, give_up_below, progress)
            .map(|(outs, mix)| (outs, mix, jitter))
    }
}

/// The chains' kept states as one population in chain order, each with its start's Eve
/// index (`eve` of the previous stage) and its start as parent; with the move counts.
fn gather(outs: Vec<ChainOut>, chains: &[(usize, usize)], eve_before: &[u32], n: usize) -> Population {
    let mut pop = Population {
        samples: Vec::with_capacity(n),
        ln_likelihood: Vec::with_capacity(n),
        ln_prior: Vec::with_capacity(n),
        eve: Vec::with_capacity(n),
        parent: Vec::with_capacity(n),
        accepted: 0,
        proposed: 0,
        outside: 0,
    };
    for (out, &(k, _)) in outs.into_iter().zip(chains) {
        pop.accepted += out.accepted;
        pop.proposed += out.proposed;
        pop.outside += out.outside;
        for _ in 0..out.samples.len() {
            pop.eve.push(eve_before[k]);
            pop.parent.push(k as u32);
        }
        pop.samples.extend(out.samples);
        pop.ln_likelihood.extend(out.ln_l);
        pop.ln_prior.extend(out.ln_p);
    }
    pop
}
