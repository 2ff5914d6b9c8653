//! The exact correction at q = 1: the model run at final samples, importance weights
//! L_exact/L_emulator, acceptance or refinement, and the corrected posterior and evidence.

use super::acquisition::Refined;
use super::training::{Outputs, exact_runs, key, learn_from};
use super::{
    CORRECTION_STREAM, Correction, CorrectionSummary, MIN_CORRECTION_ESS, SurrogateStage, SurrogateState,
    SurrogateTmcmc,
};
use crate::diagnostics::weight_stats;
use crate::sampler::{LogEvidence, Progress, SampleSet, SamplerError};
use pisces_core::rng::stream;
use pisces_core::{EvalCounts, Posterior};
use rand::RngExt;
use std::collections::BTreeMap;

impl SurrogateTmcmc {
    /// At q = 1 with an emulator that needed no exact runs (`r`): the exact correction
    /// (none with `correct = false`: the run is done). Accepted, the run is done; rejected,
    /// its runs train the emulator and the last stage is repeated; rejected after
    /// `max_refinements`, the run fails. `before`: the exact-run counts at the step's start.
    pub(super) fn correction_step(
        &self,
        post: &Posterior,
        mut st: SurrogateState,
        r: &Refined,
        before: EvalCounts,
        progress: &dyn Progress,
    ) -> Result<(SurrogateState, SurrogateStage), SamplerError> {
        let so = &self.options;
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
            emulator_calls: r.calls,
            error_bound_before: r.bound_before,
            error_bound: r.bound,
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
            let accept =
                frac >= so.min_correction_ess || (st.refinements >= so.max_refinements && c.ess >= MIN_CORRECTION_ESS);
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
                learn_from(&mut st, runs, outs);
                self.refit(post, &mut st)?;
            }
            diag.correction_accepted = Some(accept);
        }
        let spent = post.counts() - before;
        diag.exact_runs = spent.evaluations;
        diag.exact_failures = spent.failures;
        diag.exact_runs_total = post.counts().evaluations;
        diag.training_runs = st.train_x.len();
        st.emulator_calls += r.calls;
        Ok((st, diag))
    }

    /// The exact correction at the final samples, with the model parameters of its exact
    /// runs and their outputs.
    fn correct(
        &self,
        post: &Posterior,
        st: &SurrogateState,
        progress: &dyn Progress,
    ) -> (Correction, Vec<Vec<f64>>, Outputs) {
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

    /// The corrected posterior (the correction's samples resampled ∝ w, systematically, in
    /// sample order) and evidence, with a warning if the correction rests on few samples.
    pub(super) fn corrected(
        &self,
        st: &SurrogateState,
        c: &Correction,
        emu_ev: LogEvidence,
        warnings: &mut Vec<String>,
    ) -> (SampleSet, LogEvidence, CorrectionSummary) {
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
        (set, ev, summary)
    }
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
}
