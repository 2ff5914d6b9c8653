//! A second log-evidence estimate from posterior samples: bridge sampling (Meng & Wong
//! 1996) with a multivariate normal proposal, and its error (Frühwirth-Schnatter 2004).
//!
//! - The samples are split by position: odd positions fit the proposal q = N(μ, Σ) (their
//!   mean and covariance); even positions (n₁ of them, kept in sampler order) are the
//!   posterior half of the bridge. n₂ = n₁ draws from q are the other half; those need
//!   likelihood evaluations, run as one batch through the posterior's evaluator, except for draws
//!   outside the prior support, which have p = 0 and are not evaluated.
//! - Support: the proposal lives in the original parameter space and is not transformed;
//!   it may spill over the prior's bounds, which costs efficiency (those draws carry
//!   p = 0) but not validity, since q covers the posterior's support. For posteriors
//!   piled against a bound the estimate is still consistent, only noisier.
//! - The optimal-bridge iteration ([`optimal_bridge`], which TMCMC's adaptive kernel also
//!   uses between consecutive stages), with s₁ = n₁/(n₁+n₂), s₂ = n₂/(n₁+n₂),
//!   l = ln p̃ − ln q (p̃ = prior × likelihood):
//!   Ẑ ← [ (1/n₂) Σ_j e^{l₂ⱼ} / (s₁ e^{l₂ⱼ} + s₂ Ẑ) ] / [ (1/n₁) Σ_i 1 / (s₁ e^{l₁ᵢ} + s₂ Ẑ) ],
//!   in log space, until ln Ẑ changes by less than 1e-10.
//! - Error: the relative mean-square error of Ẑ (Frühwirth-Schnatter 2004, eq. 9)
//!   RE² = V_q(f₂)/(n₂ E_q(f₂)²) + ρ·V_p(f₁)/(n₁ E_p(f₁)²), with
//!   f₁ = q/(s₁ p̃/Ẑ + s₂ q) at the posterior draws, f₂ = (p̃/Ẑ)/(s₁ p̃/Ẑ + s₂ q) at the
//!   proposal draws, and ρ = n₁/ESS(f₁) the integrated autocorrelation time of the f₁
//!   series in sampler order (the proposal draws are independent). The standard error of
//!   ln Ẑ is RE. Correlation between samples far apart in the sample order (e.g. TMCMC
//!   samples sharing an ancestor several stages back) is not seen by ESS(f₁).

use crate::diagnostics::ess_single;
use crate::linalg::{Cholesky, mean_cov, mean_var};
use crate::sampler::{LogEvidence, SampleSet, SamplerError};
use pisces_core::Posterior;
use pisces_core::math::log_sum_exp;
use pisces_core::rng::{BRIDGE_STREAM, stream};
use serde::{Deserialize, Serialize};

/// A bridge-sampling estimate with the numbers behind it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BridgeEstimate {
    pub log_evidence: LogEvidence,
    /// Posterior draws in the bridge (n₁) and proposal draws (n₂).
    pub n_posterior: usize,
    pub n_proposal: usize,
    /// Proposal draws outside the prior support (not evaluated).
    pub proposal_outside_support: usize,
    /// Proposal draws whose likelihood evaluation failed.
    pub proposal_failures: usize,
    /// Effective sample size of f₁ over the posterior draws.
    pub ess_posterior: f64,
    /// Fixed-point iterations used.
    pub iterations: usize,
    /// Relative mean-square error of Ẑ.
    pub relative_mse: f64,
}

fn log_add(a: f64, b: f64) -> f64 {
    if a == f64::NEG_INFINITY {
        return b;
    }
    if b == f64::NEG_INFINITY {
        return a;
    }
    let m = a.max(b);
    m + ((a - m).exp() + (b - m).exp()).ln()
}

/// The optimal bridge (Meng & Wong 1996) between unnormalised densities p̃₁ and p̃₂: ln(Z₁/Z₂)
/// from l = ln p̃₁ − ln p̃₂ at n₁ draws from p₁ (`l1`) and n₂ draws from p₂ (`l2`; −∞ where
/// p̃₁ = 0), with s₁ = n₁/(n₁+n₂), s₂ = n₂/(n₁+n₂):
/// r ← [ (1/n₂) Σ_j e^{l₂ⱼ} / (s₁ e^{l₂ⱼ} + s₂ r) ] / [ (1/n₁) Σ_i 1 / (s₁ e^{l₁ᵢ} + s₂ r) ],
/// in log space (shifted by the median of l₁) until ln r changes by less than 1e-10.
/// Returns ln r and the iterations used; `None` if it diverged (no draw of p₂ has p̃₁ > 0).
pub(crate) fn optimal_bridge(l1: &[f64], l2: &[f64]) -> Option<(f64, usize)> {
    let (n1, n2) = (l1.len(), l2.len());
    let mut sorted = l1.to_vec();
    sorted.sort_by(|a, b| a.total_cmp(b));
    let c = sorted[n1 / 2];
    let a1: Vec<f64> = l1.iter().map(|v| v - c).collect();
    let a2: Vec<f64> = l2.iter().map(|v| v - c).collect();
    let (ln_s1, ln_s2) = ((n1 as f64 / (n1 + n2) as f64).ln(), (n2 as f64 / (n1 + n2) as f64).ln());
    let mut ln_r = 0.0;
    for it in 1..=10_000 {
        let num: Vec<f64> = a2.iter().map(|&a| a - log_add(ln_s1 + a, ln_s2 + ln_r)).collect();
        let den: Vec<f64> = a1.iter().map(|&a| -log_add(ln_s1 + a, ln_s2 + ln_r)).collect();
        let (num, den) = (log_sum_exp(&num) - (n2 as f64).ln(), log_sum_exp(&den) - (n1 as f64).ln());
        let next = num - den;
        if !next.is_finite() {
            return None;
        }
        let done = (next - ln_r).abs() < 1e-10;
        ln_r = next;
        if done {
            return Some((ln_r + c, it));
        }
    }
    Some((ln_r + c, 10_000))
}

/// Bridge-sampling log-evidence from equally weighted posterior samples (with their
/// ln L and ln prior); `seed` keys the proposal draws.
pub fn bridge_sampling(post: &Posterior, posterior: &SampleSet, seed: u64) -> Result<LogEvidence, SamplerError> {
    bridge_sampling_detailed(post, posterior, seed).map(|b| b.log_evidence)
}

/// [`bridge_sampling`] with its diagnostics.
pub fn bridge_sampling_detailed(
    post: &Posterior,
    posterior: &SampleSet,
    seed: u64,
) -> Result<BridgeEstimate, SamplerError> {
    let d = post.dim();
    let n = posterior.samples.len();
    if posterior.ln_likelihood.len() != n || posterior.ln_prior.len() != n {
        return Err(SamplerError::Failed(format!(
            "bridge sampling: {n} samples but {} log-likelihoods and {} log-priors",
            posterior.ln_likelihood.len(),
            posterior.ln_prior.len()
        )));
    }
    if posterior.samples.iter().any(|s| s.len() != d) {
        return Err(SamplerError::Failed(format!("bridge sampling: samples must have {d} parameters")));
    }
    let min = 4 * (d + 2);
    if n < min {
        return Err(SamplerError::Failed(format!("bridge sampling needs at least {min} posterior samples, got {n}")));
    }
    let fit: Vec<Vec<f64>> = posterior.samples.iter().skip(1).step_by(2).cloned().collect();
    let idx1: Vec<usize> = (0..n).step_by(2).collect();
    let (mu, cov) = mean_cov(&fit);
    let scale = mu.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    let q = Cholesky::new_regularised(&cov, d, scale);

    // Posterior half: ln p̃ − ln q.
    let l1: Vec<f64> = idx1
        .iter()
        .map(|&i| posterior.ln_likelihood[i] + posterior.ln_prior[i] - q.mvn_ln_pdf(&mu, &posterior.samples[i]))
        .collect();
    if l1.iter().any(|v| !v.is_finite()) {
        return Err(SamplerError::Failed(
            "bridge sampling: a posterior sample has zero prior or likelihood (not a posterior sample?)".into(),
        ));
    }
    // Proposal half.
    let n1 = l1.len();
    let n2 = n1;
    let mut rng = stream(seed, 0, BRIDGE_STREAM);
    let draws: Vec<Vec<f64>> = (0..n2).map(|_| q.sample(&mu, &mut rng)).collect();
    let ln_prior: Vec<f64> =
        draws.iter().map(|x| if post.in_support(x) { post.ln_prior(x) } else { f64::NEG_INFINITY }).collect();
    let inside: Vec<usize> = (0..n2).filter(|&j| ln_prior[j] > f64::NEG_INFINITY).collect();
    let to_eval: Vec<Vec<f64>> = inside.iter().map(|&j| draws[j].clone()).collect();
    let before = post.counts();
    let ll = post.ln_likelihood_batch(&to_eval, &|| {});
    let failures = (post.counts() - before).failures as usize;
    let mut l2 = vec![f64::NEG_INFINITY; n2];
    for (k, &j) in inside.iter().enumerate() {
        if ll[k] > f64::NEG_INFINITY {
            l2[j] = ll[k] + ln_prior[j] - q.mvn_ln_pdf(&mu, &draws[j]);
        }
    }

    let Some((ln_z, iterations)) = optimal_bridge(&l1, &l2) else {
        return Err(SamplerError::Failed(
            "bridge sampling diverged: no proposal draw has positive posterior density".into(),
        ));
    };
    // Relative MSE (Frühwirth-Schnatter 2004).
    let (s1, s2) = (n1 as f64 / (n1 + n2) as f64, n2 as f64 / (n1 + n2) as f64);
    let f1: Vec<f64> = l1.iter().map(|&l| 1.0 / (s1 * (l - ln_z).exp() + s2)).collect();
    let f2: Vec<f64> = l2
        .iter()
        .map(|&l| {
            let e = (l - ln_z).exp();
            e / (s1 * e + s2)
        })
        .collect();
    let (m1, v1) = mean_var(&f1);
    let (m2, v2) = mean_var(&f2);
    let ess1 = {
        let e = ess_single(&f1);
        if e.is_finite() && e > 0.0 { e.min(n1 as f64) } else { n1 as f64 }
    };
    let re2 = v2 / (n2 as f64 * m2 * m2) + v1 / (ess1 * m1 * m1);
    Ok(BridgeEstimate {
        log_evidence: LogEvidence { value: ln_z, std_error: re2.sqrt() },
        n_posterior: n1,
        n_proposal: n2,
        proposal_outside_support: n2 - inside.len(),
        proposal_failures: failures,
        ess_posterior: ess1,
        iterations,
        relative_mse: re2,
    })
}
