//! The tempering schedule: the next exponent q' chosen by bisection on the increment so
//! that the plausibility weights reach the target coefficient of variation.

use crate::sampler::SamplerError;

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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::diagnostics::weight_stats;
    use pisces_core::rng::stream;
    use rand::RngExt;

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
}
