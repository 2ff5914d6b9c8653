//! Convergence and weight diagnostics: effective sample size (Stan's multi-chain
//! estimator with Geyer's initial monotone sequence), split R-hat, and statistics of
//! importance weights.

use crate::linalg::{mean, mean_var};
use crate::sampler::null_as_nan;
use serde::{Deserialize, Serialize};

/// In-place iterative radix-2 FFT of (re, im); `inverse` without the 1/n factor.
fn fft(re: &mut [f64], im: &mut [f64], inverse: bool) {
    let n = re.len();
    debug_assert!(n.is_power_of_two());
    let mut j = 0usize;
    for i in 1..n {
        let mut bit = n >> 1;
        while j & bit != 0 {
            j ^= bit;
            bit >>= 1;
        }
        j |= bit;
        if i < j {
            re.swap(i, j);
            im.swap(i, j);
        }
    }
    let mut len = 2;
    while len <= n {
        let ang = 2.0 * std::f64::consts::PI / len as f64 * if inverse { 1.0 } else { -1.0 };
        let (wr, wi) = (ang.cos(), ang.sin());
        for start in (0..n).step_by(len) {
            let (mut cr, mut ci) = (1.0, 0.0);
            for k in 0..len / 2 {
                let (a, b) = (start + k, start + k + len / 2);
                let (tr, ti) = (re[b] * cr - im[b] * ci, re[b] * ci + im[b] * cr);
                re[b] = re[a] - tr;
                im[b] = im[a] - ti;
                re[a] += tr;
                im[a] += ti;
                let ncr = cr * wr - ci * wi;
                ci = cr * wi + ci * wr;
                cr = ncr;
            }
        }
        len <<= 1;
    }
}

/// Biased autocovariances (divisor n) of `x` at lags 0..n, via FFT.
pub fn autocovariance(x: &[f64]) -> Vec<f64> {
    let n = x.len();
    if n == 0 {
        return vec![];
    }
    let mean = mean(x);
    let m = (2 * n).next_power_of_two();
    let mut re = vec![0.0; m];
    let mut im = vec![0.0; m];
    for (r, v) in re.iter_mut().zip(x) {
        *r = v - mean;
    }
    fft(&mut re, &mut im, false);
    for k in 0..m {
        re[k] = re[k] * re[k] + im[k] * im[k];
        im[k] = 0.0;
    }
    fft(&mut re, &mut im, true);
    re.truncate(n);
    for v in &mut re {
        *v /= (m * n) as f64;
    }
    re
}

/// Effective sample size of several chains of one scalar (Stan's estimator: the
/// autocorrelations of all chains combined with the between-chain variance, summed with
/// Geyer's initial positive sequence made monotone). Chains are cut to the shortest.
/// A single chain is allowed. NaN for constant draws or chains shorter than 4.
pub fn ess(chains: &[&[f64]]) -> f64 {
    let m = chains.len();
    let n = chains.iter().map(|c| c.len()).min().unwrap_or(0);
    if m == 0 || n < 4 {
        return f64::NAN;
    }
    let acovs: Vec<Vec<f64>> = chains.iter().map(|c| autocovariance(&c[..n])).collect();
    let stats: Vec<(f64, f64)> = chains.iter().map(|c| mean_var(&c[..n])).collect();
    let mean_var_w = stats.iter().map(|s| s.1).sum::<f64>() / m as f64;
    let mut var_plus = mean_var_w * (n as f64 - 1.0) / n as f64;
    if m > 1 {
        let means: Vec<f64> = stats.iter().map(|s| s.0).collect();
        var_plus += mean_var(&means).1;
    }
    if !(var_plus > 0.0) || !var_plus.is_finite() {
        return f64::NAN;
    }
    let acov_mean = |t: usize| acovs.iter().map(|a| a[t]).sum::<f64>() / m as f64;
    let rho = |t: usize| 1.0 - (mean_var_w - acov_mean(t)) / var_plus;
    let mut rho_hat = vec![0.0; n + 2];
    rho_hat[0] = 1.0;
    let mut rho_even = 1.0;
    let mut rho_odd = rho(1);
    rho_hat[1] = rho_odd;
    let mut s = 1;
    while s + 4 < n && rho_even + rho_odd > 0.0 {
        rho_even = rho(s + 1);
        rho_odd = rho(s + 2);
        if rho_even + rho_odd >= 0.0 {
            rho_hat[s + 1] = rho_even;
            rho_hat[s + 2] = rho_odd;
        }
        s += 2;
    }
    let max_s = s;
    if rho_even > 0.0 {
        rho_hat[max_s + 1] = rho_even;
    }
    let mut t = 1;
    while t + 3 <= max_s {
        if rho_hat[t + 1] + rho_hat[t + 2] > rho_hat[t - 1] + rho_hat[t] {
            rho_hat[t + 1] = (rho_hat[t - 1] + rho_hat[t]) / 2.0;
            rho_hat[t + 2] = rho_hat[t + 1];
        }
        t += 2;
    }
    let total = (m * n) as f64;
    let tau = -1.0 + 2.0 * rho_hat[..max_s].iter().sum::<f64>() + rho_hat[max_s + 1];
    (total / tau).min(total * total.log10())
}

/// Effective sample size of one chain.
pub fn ess_single(x: &[f64]) -> f64 {
    ess(&[x])
}

/// Split each chain in two halves (dropping the middle draw of an odd length).
pub fn split_chains<'a>(chains: &[&'a [f64]]) -> Vec<&'a [f64]> {
    let mut out = Vec::with_capacity(2 * chains.len());
    for c in chains {
        let h = c.len() / 2;
        out.push(&c[..h]);
        out.push(&c[c.len() - h..]);
    }
    out
}

/// Split R-hat (Gelman et al., BDA3 §11.4): each chain is split in halves, then
/// R̂ = sqrt(var⁺ / W) with W the mean within-half variance and
/// var⁺ = (n−1)/n·W + B/n. NaN if fewer than 4 draws per chain or W = 0.
pub fn split_rhat(chains: &[&[f64]]) -> f64 {
    let halves = split_chains(chains);
    let n = halves.iter().map(|c| c.len()).min().unwrap_or(0);
    if halves.len() < 2 || n < 2 {
        return f64::NAN;
    }
    let stats: Vec<(f64, f64)> = halves.iter().map(|c| mean_var(&c[..n])).collect();
    let w = stats.iter().map(|s| s.1).sum::<f64>() / stats.len() as f64;
    let means: Vec<f64> = stats.iter().map(|s| s.0).collect();
    let b_over_n = mean_var(&means).1;
    if !(w > 0.0) {
        return f64::NAN;
    }
    let var_plus = (n as f64 - 1.0) / n as f64 * w + b_over_n;
    (var_plus / w).sqrt()
}

/// Statistics of a set of importance weights given by their logarithms (−∞ = weight 0).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct WeightStats {
    /// Kish's effective sample size (Σw)² / Σw².
    pub ess: f64,
    /// Coefficient of variation std(w)/mean(w) (population standard deviation).
    pub cov: f64,
    /// ln mean(w), computed with the largest weight factored out.
    pub ln_mean: f64,
}

/// Weight statistics from log-weights. With no positive weight: ess 0, cov and ln_mean NaN/−∞.
pub fn weight_stats(ln_w: &[f64]) -> WeightStats {
    let n = ln_w.len() as f64;
    let max = ln_w.iter().copied().filter(|v| v.is_finite()).fold(f64::NEG_INFINITY, f64::max);
    if !max.is_finite() {
        return WeightStats { ess: 0.0, cov: f64::NAN, ln_mean: f64::NEG_INFINITY };
    }
    let (mut s1, mut s2) = (0.0, 0.0);
    for &l in ln_w {
        let w = (l - max).exp();
        s1 += w;
        s2 += w * w;
    }
    let mean = s1 / n;
    let var = (s2 / n - mean * mean).max(0.0);
    WeightStats { ess: s1 * s1 / s2, cov: var.sqrt() / mean, ln_mean: mean.ln() + max }
}

/// Per-parameter summary of draws from several chains.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ParamDiagnostics {
    pub name: String,
    #[serde(deserialize_with = "null_as_nan::number")]
    pub mean: f64,
    #[serde(deserialize_with = "null_as_nan::number")]
    pub sd: f64,
    /// Split R-hat.
    #[serde(deserialize_with = "null_as_nan::number")]
    pub rhat: f64,
    /// Multi-chain effective sample size (of the split chains).
    #[serde(deserialize_with = "null_as_nan::number")]
    pub ess: f64,
}

/// Summaries per parameter; `chains[c][i][k]` is draw i of chain c, parameter k.
pub fn param_diagnostics(names: &[String], chains: &[Vec<Vec<f64>>]) -> Vec<ParamDiagnostics> {
    names
        .iter()
        .enumerate()
        .map(|(k, name)| {
            let series: Vec<Vec<f64>> = chains.iter().map(|c| c.iter().map(|x| x[k]).collect()).collect();
            let refs: Vec<&[f64]> = series.iter().map(|s| s.as_slice()).collect();
            let all: Vec<f64> = series.concat();
            let (mean, var) = mean_var(&all);
            ParamDiagnostics {
                name: name.clone(),
                mean,
                sd: var.sqrt(),
                rhat: split_rhat(&refs),
                ess: ess(&split_chains(&refs)),
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use pisces_core::rng::stream;
    use rand_distr::{Distribution, StandardNormal};

    fn ar1(phi: f64, n: usize, seed: u64) -> Vec<f64> {
        let mut r = stream(seed, 0, 0);
        let mut x = 0.0;
        let s = (1.0 - phi * phi).sqrt();
        let z0: f64 = StandardNormal.sample(&mut r);
        x += z0;
        (0..n)
            .map(|_| {
                let z: f64 = StandardNormal.sample(&mut r);
                x = phi * x + s * z;
                x
            })
            .collect()
    }

    #[test]
    fn autocovariance_matches_direct_sum() {
        let x = ar1(0.5, 300, 3);
        let a = autocovariance(&x);
        let m = x.iter().sum::<f64>() / 300.0;
        for t in [0, 1, 5, 299] {
            let d: f64 = (0..300 - t).map(|i| (x[i] - m) * (x[i + t] - m)).sum::<f64>() / 300.0;
            assert!((a[t] - d).abs() < 1e-10, "lag {t}: {} vs {d}", a[t]);
        }
    }

    /// AR(1) with coefficient φ has integrated autocorrelation time (1+φ)/(1−φ), so
    /// ESS ≈ n(1−φ)/(1+φ). The estimator's relative sd at these lengths is a few per cent
    /// (≈ sqrt(2·(2·window)/n) for the truncation window); 15 % tolerance is > 3 sd.
    #[test]
    fn ess_of_iid_and_ar1() {
        let n = 40_000;
        let iid = ar1(0.0, n, 1);
        let e = ess_single(&iid);
        assert!((e / n as f64 - 1.0).abs() < 0.1, "iid ESS {e}");
        for phi in [0.5, 0.9] {
            let x = ar1(phi, n, 2);
            let want = n as f64 * (1.0 - phi) / (1.0 + phi);
            let e = ess_single(&x);
            assert!((e / want - 1.0).abs() < 0.15, "phi {phi}: ESS {e} vs {want}");
        }
        // Four chains combined.
        let chains: Vec<Vec<f64>> = (0..4).map(|s| ar1(0.9, 10_000, 10 + s)).collect();
        let refs: Vec<&[f64]> = chains.iter().map(|c| c.as_slice()).collect();
        let want = 40_000.0 * 0.1 / 1.9;
        let e = ess(&refs);
        assert!((e / want - 1.0).abs() < 0.15, "4 chains: {e} vs {want}");
        assert!(ess_single(&[1.0; 100]).is_nan());
    }

    #[test]
    fn split_rhat_detects_disagreeing_chains() {
        let chains: Vec<Vec<f64>> = (0..4).map(|s| ar1(0.5, 2000, 20 + s)).collect();
        let refs: Vec<&[f64]> = chains.iter().map(|c| c.as_slice()).collect();
        let r = split_rhat(&refs);
        assert!((r - 1.0).abs() < 0.01, "R-hat of agreeing chains {r}");
        let shifted: Vec<f64> = chains[0].iter().map(|v| v + 3.0).collect();
        let refs2 = vec![shifted.as_slice(), refs[1], refs[2], refs[3]];
        assert!(split_rhat(&refs2) > 1.3);
        // A trend inside one chain shows up through the split.
        let trend: Vec<f64> = (0..2000).map(|i| i as f64 / 200.0).collect();
        assert!(split_rhat(&[trend.as_slice()]) > 1.5);
        // Strongly autocorrelated chains have a small ESS.
        let slow: Vec<Vec<f64>> = (0..4).map(|s| ar1(0.99, 2000, 30 + s)).collect();
        let refs: Vec<&[f64]> = slow.iter().map(|c| c.as_slice()).collect();
        assert!(ess(&refs) < 400.0);
    }

    #[test]
    fn weight_statistics() {
        let s = weight_stats(&[0.0, 0.0, 0.0, 0.0]);
        assert!((s.ess - 4.0).abs() < 1e-12 && s.cov.abs() < 1e-12 && s.ln_mean.abs() < 1e-12);
        // Weights 1, 0 (−∞), 3: mean 4/3, population sd sqrt(14/9), ESS 16/10.
        let s = weight_stats(&[1000.0, f64::NEG_INFINITY, 1000.0 + 3f64.ln()]);
        assert!((s.ess - 1.6).abs() < 1e-12);
        assert!((s.cov - (14.0f64 / 9.0).sqrt() / (4.0 / 3.0)).abs() < 1e-12);
        assert!((s.ln_mean - (1000.0 + (4.0f64 / 3.0).ln())).abs() < 1e-9);
        assert_eq!(weight_stats(&[f64::NEG_INFINITY]).ess, 0.0);
    }
}
