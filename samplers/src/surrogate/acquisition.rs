//! Refinement before a stage: the emulated log-likelihood's error bound at the samples and
//! the greedy batches of exact runs (acquisition) that bring it under the tolerance.

use super::emulator::Emulator;
use super::stage::offsets;
use super::training::key;
use super::{SurrogateState, SurrogateTmcmc};
use crate::sampler::{Progress, SamplerError};
use crate::tmcmc::next_exponent_offset;
use pisces_core::Posterior;
use pisces_core::batch::par_map;
use std::collections::{BTreeMap, BTreeSet};

/// Most exact-run batches per stage (a stage that needs more goes on, and the next one refines).
const MAX_BATCHES_PER_STAGE: usize = 25;

/// What the refinement before a stage leaves.
pub(super) struct Refined {
    /// The emulator after refining, and its ln L at the current samples.
    pub(super) emu: Emulator,
    pub(super) ln_new: Vec<f64>,
    /// The samples' log-weights q·(ln L_new − ln L_old) for the emulator's change.
    pub(super) off: Vec<f64>,
    /// The `quantile` of q'·(ln L error bound) before and after refining.
    pub(super) bound_before: f64,
    pub(super) bound: f64,
    /// Whether exact runs changed the emulator.
    pub(super) changed: bool,
    /// Emulator predictions made.
    pub(super) calls: u64,
}

/// The `q` quantile of `values` (the smallest value with at least a fraction q at or below
/// it; 0 for none).
fn quantile(values: &[f64], q: f64) -> f64 {
    if values.is_empty() {
        return 0.0;
    }
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let i = ((q * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1;
    v[i]
}

impl SurrogateTmcmc {
    /// Refine at the current samples: while the `quantile` of q'·(ln L error bound) (q' the
    /// next exponent) exceeds `tolerance`, a batch of exact runs and a refit, at most
    /// `MAX_BATCHES_PER_STAGE` batches and `max_training_runs` runs.
    pub(super) fn refine(
        &self,
        post: &Posterior,
        st: &mut SurrogateState,
        progress: &dyn Progress,
    ) -> Result<Refined, SamplerError> {
        let so = &self.options;
        let n_model = post.n_model();
        let mut calls = 0u64;
        let mut emu = self.build(post, st)?;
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
            let picks = self.select(&emu, st, &bounds, n_model, room);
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
            self.train_on(post, st, picks, progress);
            emu = self.refit(post, st)?;
            progress.end(&format!("stage {}: emulator trained on {} runs", st.tmcmc.stage, st.train_x.len()));
            (ln_new, err) = self.predict_all(post, &emu, &st.tmcmc.samples);
            calls += ln_new.len() as u64;
            batches += 1;
        }
        // Changed: exact runs here, or before (a correction's runs, learnt from after it was
        // refused), so that the samples' ln L is no longer this emulator's.
        let changed =
            batches > 0 || ln_new.iter().zip(&st.tmcmc.ln_likelihood).any(|(a, b)| a.to_bits() != b.to_bits());
        Ok(Refined { emu, ln_new, off, bound_before: bound_before.unwrap_or(0.0), bound, changed, calls })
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
        let known: BTreeSet<Vec<u64>> = st.train_x.iter().chain(&st.failed_x).map(|m| key(m)).collect();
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
}
