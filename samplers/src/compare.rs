//! Model comparison by evidence: log Bayes factors against the most probable model and
//! posterior model probabilities, each with a standard error propagated from the
//! log-evidence standard errors (runs are independent).
//!
//! p_i = π_i Z_i / Σ_k π_k Z_k with the prior probabilities π normalised by their sum.
//! The standard error of p_i is the delta method on the softmax:
//! ∂p_i/∂ln Z_k = p_i(δ_ik − p_k), so var p_i = Σ_k p_i²(δ_ik − p_k)² s_k².
//! The log Bayes factor of model i against the best b is ln Z_i − ln Z_b with standard
//! error sqrt(s_i² + s_b²) (0 for the best itself). The verbal scale is Kass & Raftery
//! (1995) on ln B: < 1 barely worth mentioning, 1–3 positive, 3–5 strong, > 5 very strong.

use crate::sampler::{LogEvidence, SamplerError};
use serde::{Deserialize, Serialize};
use std::fmt;

/// One model in a comparison.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Candidate {
    pub name: String,
    pub log_evidence: LogEvidence,
    /// Prior probability (any positive weight; normalised over the candidates).
    pub prior_probability: f64,
}

/// One row of a comparison.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ComparisonRow {
    pub name: String,
    pub log_evidence: LogEvidence,
    /// Normalised prior probability.
    pub prior_probability: f64,
    /// ln Z − ln Z of the best model.
    pub log_bayes_factor: f64,
    pub log_bayes_factor_se: f64,
    pub posterior_probability: f64,
    pub posterior_probability_se: f64,
    /// Kass & Raftery's words for the evidence against this model relative to the best.
    pub evidence_against: String,
}

/// The comparison: rows in the candidates' order and the most probable model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Comparison {
    /// Name of the model with the highest posterior probability.
    pub best: String,
    pub rows: Vec<ComparisonRow>,
}

fn kass_raftery(ln_b: f64) -> &'static str {
    let a = ln_b.abs();
    if a < 1.0 {
        "barely worth mentioning"
    } else if a < 3.0 {
        "positive"
    } else if a < 5.0 {
        "strong"
    } else {
        "very strong"
    }
}

/// Compare candidates by evidence. Errors: no candidates, repeated names, a prior
/// probability that is not finite and > 0, a log-evidence that is not finite, or a
/// standard error that is negative or not finite.
pub fn compare(candidates: &[Candidate]) -> Result<Comparison, SamplerError> {
    if candidates.is_empty() {
        return Err(SamplerError::options("candidates", "nothing to compare"));
    }
    for (i, c) in candidates.iter().enumerate() {
        if candidates[..i].iter().any(|o| o.name == c.name) {
            return Err(SamplerError::options("name", format!("model `{}` is listed twice", c.name)));
        }
        if !(c.prior_probability.is_finite() && c.prior_probability >= 0.0) {
            return Err(SamplerError::options(
                "prior_probability",
                format!("model `{}`: must be finite and ≥ 0, got {}", c.name, c.prior_probability),
            ));
        }
        if !c.log_evidence.value.is_finite() {
            return Err(SamplerError::options(
                "log_evidence",
                format!("model `{}`: must be finite, got {}", c.name, c.log_evidence.value),
            ));
        }
        if !(c.log_evidence.std_error.is_finite() && c.log_evidence.std_error >= 0.0) {
            return Err(SamplerError::options(
                "std_error",
                format!("model `{}`: must be finite and ≥ 0, got {}", c.name, c.log_evidence.std_error),
            ));
        }
    }
    let total: f64 = candidates.iter().map(|c| c.prior_probability).sum();
    if !(total > 0.0) {
        return Err(SamplerError::options("prior_probability", "at least one model needs a prior probability > 0"));
    }
    let prior: Vec<f64> = candidates.iter().map(|c| c.prior_probability / total).collect();
    let logits: Vec<f64> = candidates.iter().zip(&prior).map(|(c, p)| c.log_evidence.value + p.ln()).collect();
    let norm = pisces_core::math::log_sum_exp(&logits);
    let post: Vec<f64> = logits.iter().map(|l| (l - norm).exp()).collect();
    let best = (0..candidates.len()).fold(0, |b, i| if logits[i] > logits[b] { i } else { b });
    let zb = candidates[best].log_evidence;
    let rows = candidates
        .iter()
        .enumerate()
        .map(|(i, c)| {
            let var_p: f64 = (0..candidates.len())
                .map(|k| {
                    let g = post[i] * (if i == k { 1.0 } else { 0.0 } - post[k]);
                    g * g * candidates[k].log_evidence.std_error.powi(2)
                })
                .sum();
            let lbf = c.log_evidence.value - zb.value;
            ComparisonRow {
                name: c.name.clone(),
                log_evidence: c.log_evidence,
                prior_probability: prior[i],
                log_bayes_factor: lbf,
                log_bayes_factor_se: if i == best {
                    0.0
                } else {
                    (c.log_evidence.std_error.powi(2) + zb.std_error.powi(2)).sqrt()
                },
                posterior_probability: post[i],
                posterior_probability_se: var_p.sqrt(),
                evidence_against: if i == best { "best".into() } else { kass_raftery(lbf).into() },
            }
        })
        .collect();
    Ok(Comparison { best: candidates[best].name.clone(), rows })
}

impl fmt::Display for Comparison {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let w = self.rows.iter().map(|r| r.name.chars().count()).max().unwrap_or(5).max(5);
        writeln!(
            f,
            "{:<w$}  {:>20}  {:>6}  {:>20}  {:>18}  evidence against",
            "model", "ln Z ± s.e.", "prior", "ln B vs best ± s.e.", "P(model) ± s.e."
        )?;
        for r in &self.rows {
            writeln!(
                f,
                "{:<w$}  {:>20}  {:>6.3}  {:>20}  {:>18}  {}",
                r.name,
                format!("{:.3} ± {:.3}", r.log_evidence.value, r.log_evidence.std_error),
                r.prior_probability,
                format!("{:.3} ± {:.3}", r.log_bayes_factor, r.log_bayes_factor_se),
                format!("{:.4} ± {:.4}", r.posterior_probability, r.posterior_probability_se),
                r.evidence_against
            )?;
        }
        write!(f, "most probable: {}", self.best)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cand(name: &str, v: f64, se: f64, p: f64) -> Candidate {
        Candidate { name: name.into(), log_evidence: LogEvidence { value: v, std_error: se }, prior_probability: p }
    }

    /// Hand computed: ln Z = (0, ln 3 − ...) chosen so that π·Z ∝ (1, 3) → P = (1/4, 3/4).
    #[test]
    fn probabilities_and_bayes_factors_by_hand() {
        // Equal priors, Z ratio 3: P = 0.25, 0.75; ln B of a vs b = −ln 3.
        let c = compare(&[cand("a", -10.0, 0.1, 1.0), cand("b", -10.0 + 3f64.ln(), 0.2, 1.0)]).unwrap();
        assert_eq!(c.best, "b");
        let (a, b) = (&c.rows[0], &c.rows[1]);
        assert!((a.posterior_probability - 0.25).abs() < 1e-12);
        assert!((b.posterior_probability - 0.75).abs() < 1e-12);
        assert!((a.log_bayes_factor + 3f64.ln()).abs() < 1e-12);
        assert_eq!(b.log_bayes_factor, 0.0);
        assert!((a.log_bayes_factor_se - (0.01f64 + 0.04).sqrt()).abs() < 1e-12);
        assert_eq!(b.log_bayes_factor_se, 0.0);
        // Delta method: var p_a = p_a²(1−p_a)² s_a² + p_a² p_b² s_b² = (3/16)²(0.01 + 0.04).
        let want = 3.0 / 16.0 * 0.05f64.sqrt();
        assert!((a.posterior_probability_se - want).abs() < 1e-12);
        assert!((b.posterior_probability_se - want).abs() < 1e-12);
        assert_eq!(a.evidence_against, "positive");
        // Unequal priors 3:1 against b cancel the evidence: P = 0.5, 0.5; priors normalised.
        let c = compare(&[cand("a", -10.0, 0.0, 3.0), cand("b", -10.0 + 3f64.ln(), 0.0, 1.0)]).unwrap();
        assert!((c.rows[0].posterior_probability - 0.5).abs() < 1e-12);
        assert!((c.rows[0].prior_probability - 0.75).abs() < 1e-12);
        // Three models, huge differences: no overflow.
        let c =
            compare(&[cand("x", -1e5, 0.1, 1.0), cand("y", -1e5 + 6.0, 0.1, 1.0), cand("z", -2e5, 0.1, 1.0)]).unwrap();
        assert_eq!(c.best, "y");
        let e6 = 6f64.exp();
        assert!((c.rows[1].posterior_probability - e6 / (1.0 + e6)).abs() < 1e-9);
        assert_eq!(c.rows[2].posterior_probability, 0.0);
        assert_eq!(c.rows[2].evidence_against, "very strong");
        let text = c.to_string();
        assert!(text.contains("most probable: y") && text.lines().count() == 5, "{text}");
        let json = serde_json::to_value(&c).unwrap();
        assert_eq!(json["best"], "y");
    }

    #[test]
    fn invalid_candidates_are_refused() {
        assert!(compare(&[]).is_err());
        let e = compare(&[cand("a", 0.0, 0.1, 0.0)]).unwrap_err().to_string();
        assert!(e.contains("prior_probability"), "{e}");
        assert!(compare(&[cand("a", 0.0, 0.1, -1.0)]).is_err());
        assert!(compare(&[cand("a", f64::NAN, 0.1, 1.0)]).is_err());
        assert!(compare(&[cand("a", 0.0, -0.1, 1.0)]).is_err());
        assert!(
            compare(&[cand("a", 0.0, 0.1, 1.0), cand("a", 1.0, 0.1, 1.0)]).unwrap_err().to_string().contains("twice")
        );
    }

    #[test]
    fn a_model_with_prior_zero_gets_posterior_zero() {
        let c = compare(&[cand("a", 5.0, 0.1, 0.0), cand("b", 0.0, 0.1, 1.0)]).unwrap();
        assert_eq!(c.best, "b");
        assert_eq!(c.rows[0].posterior_probability, 0.0);
        assert_eq!(c.rows[1].posterior_probability, 1.0);
    }
}
