//! A TMCMC stage on the emulated posterior, the samples' weights carrying the emulator's
//! change since they were drawn.

use super::acquisition::Refined;
use super::emulated::Emulated;
use super::{SurrogateStage, SurrogateState, SurrogateTmcmc};
use crate::sampler::{Progress, Sampler, SamplerError};
use pisces_core::{EvalCounts, Posterior};

impl SurrogateTmcmc {
    /// One TMCMC stage on the emulator `r.emu` (its predictions `r.ln_new` at the current
    /// samples, its change `r.off` if it changed); `before`: the exact-run counts at the
    /// step's start.
    pub(super) fn emulated_stage(
        &self,
        post: &Posterior,
        mut st: SurrogateState,
        r: Refined,
        before: EvalCounts,
        progress: &dyn Progress,
    ) -> Result<(SurrogateState, SurrogateStage), SamplerError> {
        let Refined { emu, ln_new, off, bound_before, bound, changed, mut calls } = r;
        let mut tm = std::mem::take(&mut st.tmcmc);
        tm.ln_likelihood = ln_new;
        tm.reweight = changed.then_some(off);
        let target = Emulated::new(post, &emu);
        let q_before = tm.q;
        let (tm, td) = self.tmcmc.step(&target, tm, progress)?;
        calls += target.calls();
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
            bound_before,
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
            error_bound_before: bound_before,
            error_bound: bound,
            tmcmc: Some(td),
            correction_ess: None,
            correction_ess_fraction: None,
            correction_accepted: None,
        };
        Ok((st, diag))
    }
}

/// q·(ln L_new − ln L_old): the log-weight a change of emulator adds at exponent q
/// (0 where both are −∞).
pub(super) fn offsets(q: f64, new: &[f64], old: &[f64]) -> Vec<f64> {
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
