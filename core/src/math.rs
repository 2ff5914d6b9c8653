//! Small numerical routines shared across the crates.

/// ln Σ exp(tᵢ), computed as m + ln Σ exp(tᵢ − m) with m the largest term (summed in order,
/// so the same terms give the same bits everywhere); m itself when it is not finite (every
/// term −∞, or one +∞).
pub fn log_sum_exp(t: &[f64]) -> f64 {
    let m = t.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if !m.is_finite() {
        return m;
    }
    m + t.iter().map(|v| (v - m).exp()).sum::<f64>().ln()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_sum_exp_is_stable_and_handles_infinities() {
        assert!((log_sum_exp(&[1000.0, 1000.0]) - (1000.0 + 2f64.ln())).abs() < 1e-12);
        assert!((log_sum_exp(&[-1e3, 0.0]) - (1.0 + (-1e3f64).exp()).ln()).abs() < 1e-15);
        assert_eq!(log_sum_exp(&[f64::NEG_INFINITY; 3]), f64::NEG_INFINITY);
        assert_eq!(log_sum_exp(&[]), f64::NEG_INFINITY);
        assert_eq!(log_sum_exp(&[1.0, f64::INFINITY]), f64::INFINITY);
        assert_eq!(log_sum_exp(&[2.0, f64::NEG_INFINITY]), 2.0);
    }
}
