//! A stage's evidence ratio ln S_j (the bridge between stages) and the linearised error
//! terms that the log-evidence standard error is built from (module docs of `tmcmc`).

use super::TmcmcState;
use crate::linalg::mean;
use crate::sampler::LogEvidence;

/// A stage's bridged ln S_j with its linearised error terms (module docs) for the old and
/// the mutated samples.
pub(super) struct StageBridge {
    pub(super) ln_s: f64,
    d_old: Vec<f64>,
    d_new: Vec<f64>,
}

/// One stage's ln S_j by the optimal bridge between f_j and f_{j+1} (Meng & Wong 1996;
/// Bennett's acceptance ratio), from both sides: the old samples with their log-weights
/// `w_old` = Δq·ln L (−∞ for a failed evaluation) and the mutated samples with `ln_l_new`,
/// twice the draws of the one-sided weights mean.
pub(super) fn stage_bridge(w_old: &[f64], ln_l_new: &[f64], dq: f64) -> Option<StageBridge> {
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

/// Add a stage's error terms d (module docs) to the state's sums: the bridge's for the old
/// and the new samples, or with no bridge the importance weights' (`rel` = w/w̄). `eve` and
/// `parent` are the new samples' lineages (`parent`: indices into the old samples), `st`
/// still holds the old samples.
pub(super) fn add_error_terms(
    st: &mut TmcmcState,
    bridge: Option<&StageBridge>,
    rel: &[f64],
    eve: &[u32],
    parent: &[u32],
) {
    let n = st.samples.len();
    let mut parent_sum = vec![0.0; st.influence.len().max(n)];
    let mut add = |e: u32, p: u32, di: f64| {
        st.influence[e as usize] += di;
        st.var_iid += di * di;
        parent_sum[p as usize] += di;
    };
    match bridge {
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
    use crate::diagnostics::weight_stats;
    use pisces_core::rng::{Stream, stream};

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
}
