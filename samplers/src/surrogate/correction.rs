//! The exact correction at q = 1: the model run at final samples, importance weights
//! L_exact/L_emulator, acceptance or refinement, and the corrected posterior and evidence.

use super::acquisition::Refined;
use super::training::{Outputs, exact_runs, key, learn_from};
use super::{
    CORRECTION_STREAM, Correction, CorrectionMode, CorrectionSummary, MIN_CORRECTION_ESS, SurrogateStage,
    SurrogateState, SurrogateTmcmc,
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
            let (c, runs, outs, refine_for) = self.correct(post, &st, progress);
            let m = c.indices.len() as f64;
            let frac = c.ess / m;
            diag.ln_s = c.ln_mean_w;
            diag.log_evidence += c.ln_mean_w;
            diag.correction_ess = Some(c.ess);
            diag.correction_ess_fraction = Some(frac);
            let accept = refine_for.is_none()
                && (frac >= so.min_correction_ess
                    || (st.refinements >= so.max_refinements && c.ess >= MIN_CORRECTION_ESS));
            let what = format!(
                "stage {}: correction over {} samples ({} runs): ESS {:.1} ({:.0} %), ln mean w {:.4}",
                st.tmcmc.stage,
                c.indices.len(),
                c.runs,
                c.ess,
                100.0 * frac,
                c.ln_mean_w
            );
            if accept || st.refinements >= so.max_refinements {
                progress.end(&what);
            } else {
                let why = match refine_for {
                    Some((beta, needed)) => format!(
                        "the emulator is far off at some samples, coefficient β = {beta:.3}, and the precision \
                         needs about {needed} runs"
                    ),
                    None => "the effective sample size is below `min_correction_ess`".to_string(),
                };
                progress.end(&format!(
                    "{what}: refused ({why}); the emulator learns from these runs and the last stage is repeated"
                ));
            }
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
    /// runs and their outputs, and whether it asks for a refinement (then with its
    /// coefficient β and the runs its precision projects). The samples are a random
    /// permutation's first ones: all `correction_samples` at once (`fixed`), or batch after
    /// batch until [`precision`] meets `correction_precision` (`sized`); a longer prefix
    /// extends a shorter one, and each batch runs in ascending sample order. A sized
    /// correction whose coefficient β is below 1 and whose precision needs more than
    /// `correction_min` further runs stops and asks to refine (while refinements are left).
    fn correct(
        &self,
        post: &Posterior,
        st: &SurrogateState,
        progress: &dyn Progress,
    ) -> (Correction, Vec<Vec<f64>>, Outputs, Option<(f64, usize)>) {
        let so = &self.options;
        let samples = &st.tmcmc.samples;
        let n = samples.len();
        let max = so.correction_samples.min(n);
        let n_model = post.n_model();
        let mut rng = stream(self.tmcmc.options.seed, st.tmcmc.stage as u64 + 1, CORRECTION_STREAM);
        let order = permutation_prefix(n, max, &mut rng);
        let mut distinct: BTreeMap<Vec<u64>, usize> = BTreeMap::new();
        let mut runs: Vec<Vec<f64>> = Vec::new();
        let mut outs: Outputs = Vec::new();
        // (sample index, exact ln L, ln w) of the samples taken so far, batch by batch.
        let mut taken: Vec<(u32, f64, f64)> = Vec::new();
        let mut refine = None;
        loop {
            let next = match so.correction {
                CorrectionMode::Fixed => max,
                CorrectionMode::Sized if taken.is_empty() => so.correction_min.min(max),
                CorrectionMode::Sized => (taken.len() + so.correction_batch).min(max),
            };
            let mut batch = order[taken.len()..next].to_vec();
            batch.sort_unstable();
            let first_new = runs.len();
            for &i in &batch {
                let mp = &samples[i as usize][..n_model];
                distinct.entry(key(mp)).or_insert_with(|| {
                    runs.push(mp.to_vec());
                    runs.len() - 1
                });
            }
            progress.begin(
                &format!("stage {}: exact correction, {} model runs", st.tmcmc.stage, runs.len() - first_new),
                (runs.len() - first_new) as u64,
            );
            outs.extend(exact_runs(post, &runs[first_new..], progress));
            for &i in &batch {
                let s = &samples[i as usize];
                let exact = match &outs[distinct[&key(&s[..n_model])]] {
                    Some(y) => post.ln_likelihood_given(y, &s[n_model..]),
                    None => f64::NEG_INFINITY,
                };
                let emu = st.tmcmc.ln_likelihood[i as usize];
                taken.push((i, exact, if exact == f64::NEG_INFINITY { exact } else { exact - emu }));
            }
            if so.correction == CorrectionMode::Fixed {
                break;
            }
            let idx: Vec<u32> = taken.iter().map(|t| t.0).collect();
            let ln_w: Vec<f64> = taken.iter().map(|t| t.2).collect();
            let p = precision(samples, &idx, &ln_w);
            // Weights that need β < 1 (the emulator far off at some run sample) and more than
            // a new correction's first batch of further runs for the precision: learning from
            // these runs and repeating the last stage costs less.
            if p.beta < 1.0 && st.refinements < so.max_refinements {
                let needed = p.runs_for(taken.len(), so.correction_precision).min(max);
                if needed > taken.len() + so.correction_min {
                    refine = Some((p.beta, needed));
                }
            }
            if taken.len() >= max || p.worst <= so.correction_precision || refine.is_some() {
                break;
            }
            progress.end(&format!(
                "stage {}: correction over {} samples: precision {:.3} ({}){}; {} more",
                st.tmcmc.stage,
                taken.len(),
                p.worst,
                p.what_for(post.names()),
                if p.beta < 1.0 {
                    format!(", coefficient β = {:.3} (1 from about {} runs)", p.beta, p.runs_for_positive)
                } else {
                    String::new()
                },
                so.correction_batch.min(max - taken.len())
            ));
        }
        taken.sort_unstable_by_key(|t| t.0);
        let m = taken.len();
        let ln_w: Vec<f64> = taken.iter().map(|t| t.2).collect();
        let ws = weight_stats(&ln_w);
        let se = if ws.cov.is_finite() { ws.cov / (m as f64).sqrt() } else { f64::INFINITY };
        let c = Correction {
            indices: taken.iter().map(|t| t.0).collect(),
            ln_likelihood: taken.iter().map(|t| t.1).collect(),
            ln_w,
            runs: runs.len(),
            ess: ws.ess,
            ln_mean_w: ws.ln_mean,
            std_error: se,
        };
        (c, runs, outs, refine)
    }

    /// The corrected posterior and evidence, with a warning if the correction rests on few
    /// samples. `fixed`: the correction's samples resampled ∝ w (systematically, in sample
    /// order). `sized`: every final sample resampled ∝ its difference-estimator weight
    /// ([`difference_weights`]), so that the posterior's moments are the emulated ones plus
    /// the correction the exact runs measured (every weight ≥ 0 by its coefficient β); where no
    /// run has a positive weight, the `fixed` posterior of the runs made, with a warning.
    pub(super) fn corrected(
        &self,
        st: &SurrogateState,
        c: &Correction,
        names: &[String],
        emu_ev: LogEvidence,
        warnings: &mut Vec<String>,
    ) -> (SampleSet, LogEvidence, CorrectionSummary) {
        let n = st.tmcmc.samples.len();
        let m = c.indices.len();
        let u: f64 = stream(self.tmcmc.options.seed, st.tmcmc.stage as u64 + 2, CORRECTION_STREAM).random();
        let weighted = match self.options.correction {
            CorrectionMode::Fixed => None,
            CorrectionMode::Sized => {
                let v = difference_weights(n, &c.indices, &c.ln_w);
                if v.is_none() {
                    warnings.push(format!(
                        "no exact run of the sized correction's {m} gave a positive weight: the posterior is the {m} \
                         exact samples resampled ∝ w"
                    ));
                }
                v
            }
        };
        let mut set = SampleSet::default();
        let mut push = |i: usize, k: usize, ln_l: f64| {
            for _ in 0..k {
                set.samples.push(st.tmcmc.samples[i].clone());
                set.ln_likelihood.push(ln_l);
                set.ln_prior.push(st.tmcmc.ln_prior[i]);
            }
        };
        let distinct = match &weighted {
            None => {
                let counts = systematic_counts(&c.ln_w, n, u);
                for (j, &k) in counts.iter().enumerate() {
                    push(c.indices[j] as usize, k, c.ln_likelihood[j]);
                }
                counts.iter().filter(|k| **k > 0).count()
            }
            Some((v, _)) => {
                let ln_v: Vec<f64> = v.iter().map(|x| x.ln()).collect();
                let counts = systematic_counts(&ln_v, n, u);
                // A sample without an exact run keeps the emulator's ln L.
                let mut exact: Vec<Option<f64>> = vec![None; n];
                for (j, &i) in c.indices.iter().enumerate() {
                    exact[i as usize] = Some(c.ln_likelihood[j]);
                }
                for (i, &k) in counts.iter().enumerate() {
                    push(i, k, exact[i].unwrap_or(st.tmcmc.ln_likelihood[i]));
                }
                counts.iter().filter(|k| **k > 0).count()
            }
        };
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
        let precision = match self.options.correction {
            CorrectionMode::Fixed => None,
            CorrectionMode::Sized => Some(precision(&st.tmcmc.samples, &c.indices, &c.ln_w)),
        };
        if let Some(p) = &precision
            && p.worst > self.options.correction_precision
        {
            warnings.push(format!(
                "the sized correction stopped at `correction_samples` = {m} exact runs with a precision of {:.3} ({}), \
                 not the `correction_precision` of {}: the answer's Monte Carlo error is larger than asked",
                p.worst,
                p.what_for(names),
                self.options.correction_precision
            ));
        }
        let summary = CorrectionSummary {
            samples: m,
            model_runs: c.runs,
            ess: c.ess,
            ess_fraction: c.ess / m as f64,
            ln_mean_w: c.ln_mean_w,
            std_error: c.std_error,
            distinct_in_posterior: distinct,
            precision: precision.as_ref().map(|p| p.worst),
            weighted_all: precision.as_ref().map(|_| weighted.is_some()),
            coefficient: weighted.as_ref().map(|w| w.1).filter(|b| *b < 1.0),
        };
        (set, ev, summary)
    }
}

/// The first `m` of a random permutation of 0..n (partial Fisher–Yates from `rng`): the
/// first m' < m are the permutation prefix of m'.
fn permutation_prefix(n: usize, m: usize, rng: &mut pisces_core::Stream) -> Vec<u32> {
    let mut idx: Vec<u32> = (0..n as u32).collect();
    for i in 0..m {
        let j = i + (rng.random::<f64>() * (n - i) as f64) as usize;
        idx.swap(i, j.min(n - 1));
    }
    idx.truncate(m);
    idx
}

/// The weights w_j (relative to their mean, w̄ = 1) of the M run samples `taken` among N
/// and r_j = w_j − 1; `None` if no weight is positive.
fn relative_weights(ln_w: &[f64]) -> Option<Vec<f64>> {
    let max = ln_w.iter().copied().filter(|v| v.is_finite()).fold(f64::NEG_INFINITY, f64::max);
    if !max.is_finite() {
        return None;
    }
    let w: Vec<f64> = ln_w.iter().map(|l| (l - max).exp()).collect();
    let mean = w.iter().sum::<f64>() / w.len() as f64;
    Some(w.iter().map(|x| x / mean - 1.0).collect())
}

/// The control-variate coefficient β of the difference estimator: 1 (the plain difference
/// estimator) unless a run sample's weight would then be negative (r_j < −M/N, the emulator
/// overestimating L there by more than the runs can correct), else the largest β that keeps
/// every weight ≥ 0, (1 + min r)/(1 − M/N), which moves the estimator towards the runs'
/// own self-normalised one (β = 0, the fixed correction's) only as far as that needs.
fn coefficient(n: usize, r: &[f64]) -> f64 {
    let m = r.len();
    if m >= n {
        return 1.0;
    }
    let min = r.iter().copied().fold(f64::INFINITY, f64::min);
    let cap = (1.0 + min) / (1.0 - m as f64 / n as f64);
    if cap >= 1.0 { 1.0 } else { cap.max(0.0) }
}

/// The difference estimator's weight of each of the N final samples, given the exact
/// weights of the M samples `taken` (a uniform sample without replacement), and its
/// coefficient β ([`coefficient`]): v_i = β for a sample without a run, β + (N/M)·(w_j − β)
/// for run sample j (w_j relative to the runs' mean, r_j = w_j − 1; at β = 1, 1 + (N/M)·r_j).
/// Σ v_i g(θ_i)/N is the emulated mean of g, β·ḡ, plus the runs' (1/M) Σ (w_j − β) g(θ_j):
/// unbiased for the exact posterior's E[g]·(Z_emu/Z) for every g at any fixed β, with a
/// variance that shrinks with the emulator's error r (and with 1 − β) rather than with the
/// posterior's spread; every v ≥ 0. `None` when no run has a positive weight.
pub(super) fn difference_weights(n: usize, taken: &[u32], ln_w: &[f64]) -> Option<(Vec<f64>, f64)> {
    let r = relative_weights(ln_w)?;
    let beta = coefficient(n, &r);
    let scale = n as f64 / taken.len() as f64;
    let mut v = vec![beta; n];
    for (&i, rj) in taken.iter().zip(&r) {
        // At β = 1 the plain difference estimator's arithmetic, as before β existed.
        v[i as usize] = if beta == 1.0 { 1.0 + scale * rj } else { (beta + scale * (1.0 + rj - beta)).max(0.0) };
    }
    Some((v, beta))
}

/// How well a sized correction knows its answer after the exact runs at M of the N final
/// samples: the largest standard error of a correction term over the reported quantities.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Precision {
    /// The largest standard error (means in sd units, sds relative, quantiles in
    /// probability, ln Z in its units); ∞ without a positive weight.
    pub worst: f64,
    /// Which quantity: `None` for ln Z, else (parameter index, "mean" | "sd" | "5 % quantile" …).
    pub what: Option<(usize, &'static str)>,
    /// The difference estimator's coefficient β ([`coefficient`]): below 1 where the plain
    /// one would give some sample a negative weight.
    pub beta: f64,
    /// The runs M at which every weight of these runs would be ≥ 0 with β = 1 (M ≥ −N·r_j
    /// for every j).
    pub runs_for_positive: usize,
}

impl Precision {
    /// The runs the correction needs for `target` if its terms' spread stays as measured
    /// over these `m` (a standard error ∝ 1/√M): m when it is reached already.
    pub fn runs_for(&self, m: usize, target: f64) -> usize {
        if self.worst <= target {
            return m;
        }
        let runs = m as f64 * (self.worst / target).powi(2);
        if runs.is_finite() { runs.ceil() as usize } else { usize::MAX }
    }

    /// The quantity, named.
    pub fn what_for(&self, names: &[String]) -> String {
        match self.what {
            None => "ln Z".into(),
            Some((k, q)) => format!("{q} of `{}`", names.get(k).map_or("?", |s| s.as_str())),
        }
    }
}

/// The precision of the correction terms (the standard error of (1/M) Σ_j (w_j − β) g(θ_j),
/// with the finite-population factor 1 − M/N, for g the centred parameter over its sd, its
/// square and the indicator below each of the 5, 50 and 95 % quantiles; of (1/M) Σ_j r_j for
/// ln Z, whose correction ln mean w has no β). The parameters' means, sds and quantiles are
/// the N emulated samples'.
pub(super) fn precision(samples: &[Vec<f64>], taken: &[u32], ln_w: &[f64]) -> Precision {
    let n = samples.len();
    let m = taken.len();
    let Some(r) = relative_weights(ln_w) else {
        return Precision { worst: f64::INFINITY, what: None, beta: 0.0, runs_for_positive: usize::MAX };
    };
    let beta = coefficient(n, &r);
    // The moments' correction factors w_j − β (= r_j at β = 1, as before β existed).
    let c: Vec<f64> = if beta == 1.0 { r.clone() } else { r.iter().map(|rj| 1.0 + rj - beta).collect() };
    let runs_for_positive = r.iter().map(|rj| (-(n as f64) * rj).ceil().max(0.0) as usize).max().unwrap_or(0);
    let fpc = (1.0 - m as f64 / n as f64).max(0.0);
    let se = |x: &mut dyn Iterator<Item = f64>| -> f64 {
        if m < 2 {
            return f64::INFINITY;
        }
        let xs: Vec<f64> = x.collect();
        let mean = xs.iter().sum::<f64>() / m as f64;
        let var = xs.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (m - 1) as f64;
        (fpc * var / m as f64).sqrt()
    };
    let mut worst = se(&mut r.iter().copied());
    let mut what = None;
    let dim = samples.first().map_or(0, Vec::len);
    for k in 0..dim {
        let col: Vec<f64> = samples.iter().map(|s| s[k]).collect();
        let mean = col.iter().sum::<f64>() / n as f64;
        let sd = (col.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n as f64 - 1.0).max(1.0)).sqrt();
        if !(sd > 0.0) {
            continue;
        }
        let z = |j: usize| (samples[taken[j] as usize][k] - mean) / sd;
        let mut sorted = col.clone();
        sorted.sort_unstable_by(f64::total_cmp);
        let mut terms: Vec<(&'static str, f64)> = vec![
            ("mean", se(&mut (0..m).map(|j| c[j] * z(j)))),
            ("sd", 0.5 * se(&mut (0..m).map(|j| c[j] * z(j) * z(j)))),
        ];
        for (label, p) in [("5 % quantile", 0.05), ("median", 0.5), ("95 % quantile", 0.95)] {
            let q = sorted[((p * (n - 1) as f64).round() as usize).min(n - 1)];
            let below = |j: usize| if samples[taken[j] as usize][k] <= q { 1.0 } else { 0.0 };
            terms.push((label, se(&mut (0..m).map(|j| c[j] * below(j)))));
        }
        for (label, e) in terms {
            // A NaN is the worst.
            if e.is_nan() || e > worst {
                worst = e;
                what = Some((k, label));
            }
        }
    }
    Precision { worst, what, beta, runs_for_positive }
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
    fn difference_weights_add_the_measured_correction_to_every_sample() {
        assert_eq!(difference_weights(4, &[1, 2], &[-3.0, -3.0]), Some((vec![1.0; 4], 1.0)));
        // w = (1.1, 0.9): r = ±0.1, N/M = 5: 1.5 and 0.5 at the run samples, 1 elsewhere.
        let (v, beta) = difference_weights(10, &[3, 7], &[1.1f64.ln(), 0.9f64.ln()]).unwrap();
        let expect = [1.0, 1.0, 1.0, 1.5, 1.0, 1.0, 1.0, 0.5, 1.0, 1.0];
        for (a, b) in v.iter().zip(expect) {
            assert!((a - b).abs() < 1e-12, "{v:?}");
        }
        assert_eq!(beta, 1.0);
        // w = (2, 1)/1.5: r = ±1/3, and 1 − 5/3 < 0 at β = 1; β = (2/3)/(1 − 1/5) = 5/6 makes
        // the low sample's weight 0: 5/6 elsewhere, 5/6 + 5·(4/3 − 5/6) = 10/3 at the high one.
        let (v, beta) = difference_weights(10, &[3, 7], &[2f64.ln(), 0.0]).unwrap();
        assert!((beta - 5.0 / 6.0).abs() < 1e-12, "{beta}");
        let expect =
            [5.0 / 6.0, 5.0 / 6.0, 5.0 / 6.0, 10.0 / 3.0, 5.0 / 6.0, 5.0 / 6.0, 5.0 / 6.0, 0.0, 5.0 / 6.0, 5.0 / 6.0];
        for (a, b) in v.iter().zip(expect) {
            assert!((a - b).abs() < 1e-12, "{v:?}");
        }
        assert!((v.iter().sum::<f64>() - 10.0).abs() < 1e-12);
        assert_eq!(difference_weights(10, &[3, 7], &[f64::NEG_INFINITY; 2]), None);
    }

    /// Over `reps` random subsets of M = 40 of N = 400 "emulated" samples θ_i ~ N(0, 1) with
    /// exact log-weights `ln_w(i, θ_i)`: the exact posterior mean, the difference estimator's
    /// mean and variance, the subset-alone (fixed correction's) variance, and how many subsets
    /// needed β < 1 (every weight checked ≥ 0, summing to N); and the precision with the
    /// first 40 samples run.
    fn over_subsets(
        seed: u64,
        reps: usize,
        ln_w: impl Fn(usize, f64) -> f64,
    ) -> (f64, f64, f64, f64, usize, Precision) {
        let mut rng = stream(seed, 0, 0);
        let (n, m) = (400usize, 40usize);
        let theta: Vec<f64> =
            (0..n).map(|_| rand_distr::Distribution::sample(&rand_distr::StandardNormal, &mut rng)).collect();
        let ln_w_all: Vec<f64> = theta.iter().enumerate().map(|(i, t)| ln_w(i, *t)).collect();
        let w_all: Vec<f64> = ln_w_all.iter().map(|l| l.exp()).collect();
        let exact = theta.iter().zip(&w_all).map(|(t, w)| t * w).sum::<f64>() / w_all.iter().sum::<f64>();
        let column: Vec<Vec<f64>> = theta.iter().map(|t| vec![*t]).collect();
        let (mut d, mut f, mut shrunk) = (Vec::new(), Vec::new(), 0);
        for _ in 0..reps {
            let taken = permutation_prefix(n, m, &mut rng);
            let ln_w: Vec<f64> = taken.iter().map(|&i| ln_w_all[i as usize]).collect();
            let (v, beta) = difference_weights(n, &taken, &ln_w).unwrap();
            assert!(v.iter().all(|x| *x >= 0.0), "{v:?}");
            assert!((v.iter().sum::<f64>() - n as f64).abs() < 1e-9);
            assert_eq!(beta, precision(&column, &taken, &ln_w).beta);
            shrunk += usize::from(beta < 1.0);
            d.push(v.iter().zip(&theta).map(|(v, t)| v * t).sum::<f64>() / v.iter().sum::<f64>());
            let ws: f64 = taken.iter().map(|&i| w_all[i as usize]).sum();
            f.push(taken.iter().map(|&i| w_all[i as usize] * theta[i as usize]).sum::<f64>() / ws);
        }
        let stats = |x: &[f64]| {
            let mean = x.iter().sum::<f64>() / x.len() as f64;
            (mean, x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (x.len() - 1) as f64)
        };
        let ((dm, dv), (_, fv)) = (stats(&d), stats(&f));
        let first: Vec<u32> = (0..m as u32).collect();
        (exact, dm, dv, fv, shrunk, precision(&column, &first, &ln_w_all[..m]))
    }

    /// Exact weights that tilt the samples, w = exp(0.02 θ) (an emulator slightly off): the
    /// difference estimator of the exact mean is unbiased within its Monte Carlo error (4 se
    /// over 2000 subsets) with β = 1 throughout, and has a variance far below the
    /// self-normalised estimator over the subset alone (the fixed correction's), which
    /// spreads with the posterior's sd.
    #[test]
    fn the_difference_estimator_is_unbiased_and_tighter_than_the_subset_alone() {
        let reps = 2000;
        let (exact, dm, dv, fv, shrunk, p) = over_subsets(7, reps, |_, t| 0.02 * t);
        assert_eq!(shrunk, 0);
        assert!((dm - exact).abs() <= 4.0 * (dv / reps as f64).sqrt(), "bias: {dm} against {exact}, sd {}", dv.sqrt());
        assert!(dv < 0.05 * fv, "difference estimator variance {dv:.2e}, subset alone {fv:.2e}");
        // The precision measure sees the same over the first 40 samples: small, β = 1.
        assert!(p.beta == 1.0 && p.worst > 0.0 && p.worst < 0.05, "{p:?}");
    }

    /// An emulator that overestimates L by half at 2 % of the samples (w = 0.5 there, far
    /// below 1 − M/N = 0.9): a subset that holds one needs β < 1 (about 55 % of them: none of
    /// the 8 is drawn with probability ≈ 0.98^40 ≈ 0.45). Over 2000 subsets the estimator
    /// stays unbiased within 4 of its standard errors (the data-chosen β costs a bias of order
    /// (1 − β)/N, far below that), every weight is ≥ 0, and its variance stays below half the
    /// subset alone's.
    #[test]
    fn the_coefficient_keeps_every_weight_positive_and_the_estimator_unbiased() {
        let reps = 2000;
        let (exact, dm, dv, fv, shrunk, _) =
            over_subsets(8, reps, |i, t| if i % 50 == 0 { 0.5f64.ln() } else { 0.02 * t });
        assert!(shrunk > reps / 3 && shrunk < 3 * reps / 4, "{shrunk} of {reps} subsets needed β < 1");
        assert!((dm - exact).abs() <= 4.0 * (dv / reps as f64).sqrt(), "bias: {dm} against {exact}, sd {}", dv.sqrt());
        assert!(dv < 0.5 * fv, "estimator variance {dv:.2e}, subset alone {fv:.2e}");
    }

    #[test]
    fn precision_is_exact_without_an_emulator_error_and_shrinks_to_zero_at_every_sample() {
        let samples: Vec<Vec<f64>> = (0..50).map(|i| vec![i as f64, (i * i % 7) as f64]).collect();
        let p = precision(&samples, &(0..10).collect::<Vec<_>>(), &[0.25; 10]);
        assert_eq!((p.worst, p.beta), (0.0, 1.0));
        let ln_w: Vec<f64> = (0..50).map(|i| 0.01 * (i % 5) as f64).collect();
        let some = precision(&samples, &(0..10).collect::<Vec<_>>(), &ln_w[..10]);
        let more = precision(&samples, &(0..40).collect::<Vec<_>>(), &ln_w[..40]);
        let all = precision(&samples, &(0..50).collect::<Vec<_>>(), &ln_w);
        assert!(some.worst > more.worst && more.worst > 0.0, "{some:?} {more:?}");
        assert_eq!(all.worst, 0.0, "every sample run: nothing left to estimate");
        assert!(some.what_for(&["a".into(), "b".into()]).contains("of `"));
        let dead = precision(&samples, &[0, 1], &[f64::NEG_INFINITY; 2]);
        assert!(dead.worst.is_infinite() && dead.beta == 0.0);
    }

    /// One run sample where the emulator overestimates L by 10 % among exact ones (N = 2000):
    /// the plain difference weight is negative until M ≈ N·0.1 = 200, so until then β < 1
    /// (and that sample's weight is 0), and the precision of the means carries (1 − β)/√M.
    #[test]
    fn the_runs_for_positive_weights_are_those_where_the_coefficient_reaches_one() {
        let n = 2000;
        let samples: Vec<Vec<f64>> = (0..n).map(|i| vec![i as f64]).collect();
        let ln_w = |m: usize| -> Vec<f64> { (0..m).map(|j| if j == 0 { 0.9f64.ln() } else { 0.0 }).collect() };
        let taken = |m: usize| -> Vec<u32> { (0..m as u32).map(|j| 7 * j).collect() };
        let p = precision(&samples, &taken(48), &ln_w(48));
        // r = 0.9/w̄ − 1 with w̄ = (47 + 0.9)/48: −N·r = 2000·(1 − 0.9·48/47.9).
        let expect = (2000.0_f64 * (1.0 - 0.9 * 48.0 / 47.9)).ceil() as usize;
        assert_eq!(p.runs_for_positive, expect);
        assert!((190..=200).contains(&expect), "{expect}");
        let beta = (0.9 * 48.0 / 47.9) / (1.0 - 48.0 / 2000.0);
        assert!((p.beta - beta).abs() < 1e-12 && beta < 1.0, "{p:?}");
        // The runs' terms carry (1 − β)·g: the 5 % quantile's indicator (15 of these 48 runs
        // below it, sd 0.47) gives about 0.47·(1 − β)/√48 = 0.0051, where β = 1 would leave
        // only the one r ≈ −0.1, about 0.1/48 = 0.002.
        assert!(p.worst > 0.4 * (1.0 - beta) / 48f64.sqrt() && p.what == Some((0, "5 % quantile")), "{p:?}");
        assert!(p.runs_for(48, p.worst / 2.0) >= 4 * 48 && p.runs_for(48, 1.0) == 48);
        let (v, b) = difference_weights(n, &taken(48), &ln_w(48)).unwrap();
        assert_eq!((v[0], b), (0.0, p.beta));
        assert!(difference_weights(n, &taken(199), &ln_w(199)).unwrap().1 < 1.0);
        let p = precision(&samples, &taken(201), &ln_w(201));
        assert!(p.beta == 1.0 && p.runs_for_positive <= 201, "{p:?}");
        assert_eq!(difference_weights(n, &taken(201), &ln_w(201)).unwrap().1, 1.0);
    }

    #[test]
    fn a_longer_permutation_prefix_extends_a_shorter_one() {
        let a = permutation_prefix(100, 20, &mut stream(5, 1, CORRECTION_STREAM));
        let b = permutation_prefix(100, 60, &mut stream(5, 1, CORRECTION_STREAM));
        assert_eq!(a[..], b[..20]);
        let mut all = permutation_prefix(100, 100, &mut stream(5, 1, CORRECTION_STREAM));
        all.sort_unstable();
        assert_eq!(all, (0..100).collect::<Vec<u32>>());
    }

    #[test]
    fn systematic_resampling_keeps_proportions() {
        let lw = [0.0, (3.0f64).ln(), f64::NEG_INFINITY, 0.0];
        let c = systematic_counts(&lw, 100, 0.5);
        assert_eq!(c.iter().sum::<usize>(), 100);
        assert_eq!(c, vec![20, 60, 0, 20]);
    }
}
