//! Resampling: the plausibility weights of a stage, multinomial counts drawn from them, and
//! the chains those counts start.

use pisces_core::rng::Stream;
use rand::RngExt;

/// The log plausibility weights `offset_k + dq·ln L_k` of the current samples (−∞ stays
/// −∞: a failed evaluation has weight 0).
pub(super) fn ln_weights(ln_likelihood: &[f64], offset: Option<&[f64]>, dq: f64) -> Vec<f64> {
    ln_likelihood
        .iter()
        .enumerate()
        .map(|(k, &l)| match offset {
            _ if l == f64::NEG_INFINITY => l,
            Some(off) => off[k] + dq * l,
            None => dq * l,
        })
        .collect()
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

/// The chains that resampling counts start: `(sample, length)` in sample order, a count
/// split into pieces of at most `max_len`.
pub(super) fn chain_starts(counts: &[usize], max_len: usize) -> Vec<(usize, usize)> {
    let distinct = counts.iter().filter(|c| **c > 0).count();
    let mut chains: Vec<(usize, usize)> = Vec::with_capacity(distinct);
    for (k, &c) in counts.iter().enumerate() {
        let mut left = c;
        while left > 0 {
            let len = left.min(max_len);
            chains.push((k, len));
            left -= len;
        }
    }
    chains
}

#[cfg(test)]
mod tests {
    use super::*;
    use pisces_core::rng::{STAGE_STREAM, stream};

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
}
