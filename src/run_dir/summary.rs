//! `summary.json`: posterior summary statistics, evidence and diagnostics of a finished
//! run, and the table `pisces run` prints.
//!
//! Everything here is a pure function of the samples, computed sequentially in sample
//! order, so the same samples give byte-identical JSON whatever the thread count.

use pisces_core::EvalCounts;
use pisces_samplers::linalg::{mean, mean_var};
use pisces_samplers::sampler::null_as_nan;
use pisces_samplers::surrogate::SurrogateDiagnostics;
use pisces_samplers::{LogEvidence, RunDiagnostics, StepRecord};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fmt::Write as _;

/// Format version written as `format` in `summary.json`.
pub const FORMAT: &str = "pisces-summary-1";

/// One parameter's marginal statistics.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ParamSummary {
    pub name: String,
    #[serde(deserialize_with = "null_as_nan::number")]
    pub mean: f64,
    /// Sample standard deviation (n − 1 denominator).
    #[serde(deserialize_with = "null_as_nan::number")]
    pub sd: f64,
    /// Coefficient of variation in percent, sd/|mean|·100 (`null` when the mean is 0).
    #[serde(deserialize_with = "null_as_nan::number")]
    pub cov_percent: f64,
    /// 5 %, 50 % and 95 % quantiles (linear interpolation between order statistics).
    #[serde(deserialize_with = "null_as_nan::number")]
    pub q05: f64,
    #[serde(deserialize_with = "null_as_nan::number")]
    pub q50: f64,
    #[serde(deserialize_with = "null_as_nan::number")]
    pub q95: f64,
}

/// A log-evidence estimate as stored in `summary.json` (non-finite values as `null`,
/// which `serde_json` writes for them and [`null_as_nan`] reads back).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvidenceEntry {
    #[serde(deserialize_with = "null_as_nan::number")]
    pub value: f64,
    #[serde(deserialize_with = "null_as_nan::number")]
    pub std_error: f64,
}

impl From<LogEvidence> for EvidenceEntry {
    fn from(e: LogEvidence) -> Self {
        EvidenceEntry { value: e.value, std_error: e.std_error }
    }
}

impl From<EvidenceEntry> for LogEvidence {
    fn from(e: EvidenceEntry) -> Self {
        LogEvidence { value: e.value, std_error: e.std_error }
    }
}

/// Pearson correlation matrix; entries with a zero-variance parameter are `null`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Correlation {
    pub names: Vec<String>,
    pub matrix: Vec<Vec<Option<f64>>>,
}

/// The content of `summary.json`. The file's `steps` and `diagnostics` are the sampler's
/// own records; [`Summary::from_json`] reads them back with their common summaries (by the
/// sampler's registered reader), through `Summary<Value, Value>`, the file as written.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(
    deny_unknown_fields,
    bound(serialize = "S: Serialize, D: Serialize", deserialize = "S: Deserialize<'de>, D: Deserialize<'de>")
)]
pub struct Summary<S = StepRecord, D = RunDiagnostics> {
    /// Always [`FORMAT`].
    pub format: String,
    /// `tmcmc` or `metropolis`.
    pub sampler: String,
    /// The sampler's seed (also in `config.toml`).
    pub seed: u64,
    /// Number of posterior samples in `samples.csv`.
    pub n_samples: usize,
    /// Number of steps (TMCMC stages, Metropolis blocks): files in `stages/`.
    pub n_steps: usize,
    /// Per-parameter statistics, in parameter order.
    pub parameters: Vec<ParamSummary>,
    pub correlation: Correlation,
    /// Log-evidence estimates by method: the sampler's own under its name (`tmcmc`, or
    /// `tmcmc_surrogate` for the surrogate sampler), `bridge` (bridge sampling from the
    /// posterior samples, when asked for). Empty when there is none.
    pub log_evidence: BTreeMap<String, EvidenceEntry>,
    /// Likelihood evaluations and failed evaluations over the whole run.
    pub evaluations: EvalCounts,
    /// The surrogate sampler's exact model runs beside plain TMCMC's (absent otherwise).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cost: Option<pisces_samplers::Cost>,
    /// The sampler's per-step diagnostics (one object per step).
    #[serde(serialize_with = "sorted_keys")]
    pub steps: Vec<S>,
    /// The sampler's whole-run diagnostics.
    #[serde(serialize_with = "sorted_keys")]
    pub diagnostics: D,
    /// SHA-256 of the data file; `pisces compare` refuses runs on different data. Absent
    /// for a `[target]` (no data).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub data_sha256: Option<String>,
    /// Why an evidence estimate that was asked for is missing, by method (`bridge`).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub evidence_failures: BTreeMap<String, String>,
}

/// Write a diagnostics record with its keys in alphabetical order (as `summary.json` has
/// always had them), whatever the order of the record's fields.
fn sorted_keys<T: Serialize, S: serde::Serializer>(v: &T, s: S) -> Result<S::Ok, S::Error> {
    serde_json::to_value(v).map_err(serde::ser::Error::custom)?.serialize(s)
}

impl Summary {
    /// The reproducible summary of a finished run (no data checksum, no evidence failures:
    /// the caller adds those it has).
    pub fn of(
        result: &pisces_samplers::RunResult,
        seed: u64,
        log_evidence: BTreeMap<String, EvidenceEntry>,
    ) -> Summary {
        let cols = columns(&result.posterior.samples, result.names.len());
        Summary {
            format: FORMAT.to_string(),
            sampler: result.sampler.clone(),
            seed,
            n_samples: result.posterior.samples.len(),
            n_steps: result.steps.len(),
            parameters: result.names.iter().zip(&cols).map(|(n, c)| param_summary(n, c)).collect(),
            correlation: correlation(&result.names, &cols),
            log_evidence,
            evaluations: result.counts,
            cost: result.diagnostics.summary.cost,
            steps: result.steps.clone(),
            diagnostics: result.diagnostics.clone(),
            data_sha256: None,
            evidence_failures: BTreeMap::new(),
        }
    }

    /// Read `summary.json`'s text.
    pub fn from_json(text: &str) -> Result<Summary, String> {
        let raw: Summary<serde_json::Value, serde_json::Value> =
            serde_json::from_str(text).map_err(|e| e.to_string())?;
        let steps = raw.steps.into_iter().map(|s| StepRecord::read(&raw.sampler, s)).collect::<Result<Vec<_>, _>>();
        let diagnostics = RunDiagnostics::read(&raw.sampler, raw.diagnostics);
        Ok(Summary {
            steps: steps.map_err(|e| e.to_string())?,
            diagnostics: diagnostics.map_err(|e| e.to_string())?,
            format: raw.format,
            sampler: raw.sampler,
            seed: raw.seed,
            n_samples: raw.n_samples,
            n_steps: raw.n_steps,
            parameters: raw.parameters,
            correlation: raw.correlation,
            log_evidence: raw.log_evidence,
            evaluations: raw.evaluations,
            cost: raw.cost,
            data_sha256: raw.data_sha256,
            evidence_failures: raw.evidence_failures,
        })
    }

    /// The sampler's warnings (`diagnostics.warnings`): the result is degenerate or unreliable.
    pub fn warnings(&self) -> &[String] {
        self.diagnostics.warnings()
    }

    /// Whether the `method` estimate of ln Z is marked unreliable: the sampler's own estimate
    /// when the run left warnings (bridge sampling uses only the final samples).
    pub fn evidence_unreliable(&self, method: &str) -> bool {
        !self.warnings().is_empty() && method != "bridge"
    }

    /// A warning when the sampler's own log-evidence and bridge sampling's disagree.
    pub fn evidence_disagreement(&self) -> Option<String> {
        evidence_disagreement(&self.log_evidence)
    }
}

/// Two estimates of one ln Z disagreeing by more than 4 combined standard errors (and more
/// than 0.1): at least one is wrong, typically TMCMC's when its particles lagged the tempered
/// posteriors (bridge sampling uses only the final samples). `None` without both estimates.
fn evidence_disagreement(log_evidence: &BTreeMap<String, EvidenceEntry>) -> Option<String> {
    let bridge = log_evidence.get("bridge")?;
    let (name, own) = log_evidence.iter().find(|(k, _)| k.as_str() != "bridge")?;
    let diff = own.value - bridge.value;
    let se = own.std_error.hypot(bridge.std_error);
    if !diff.is_finite() || diff.abs() <= 0.1 || !(diff.abs() > 4.0 * se) {
        return None;
    }
    Some(format!(
        "the log-evidence estimates disagree: {name} {} ± {}, bridge {} ± {} (difference {}, {} combined standard \
         errors); at least one is wrong — typically the sampler's, when its particles did not follow the tempered \
         posteriors (docs/evidence.md, \"Funnels\"): check with more samples or another seed before comparing models",
        fmt_g(own.value, 6),
        fmt_g(own.std_error, 2),
        fmt_g(bridge.value, 6),
        fmt_g(bridge.std_error, 2),
        fmt_g(diff, 3),
        fmt_g(diff.abs() / se, 2),
    ))
}

/// Quantile `p` of already sorted values, linear interpolation between order statistics
/// (`h = (n − 1)p`, the R/NumPy default).
pub fn quantile_sorted(sorted: &[f64], p: f64) -> f64 {
    match sorted.len() {
        0 => f64::NAN,
        1 => sorted[0],
        n => {
            let h = (n - 1) as f64 * p;
            let lo = h.floor() as usize;
            let hi = (lo + 1).min(n - 1);
            sorted[lo] + (h - lo as f64) * (sorted[hi] - sorted[lo])
        }
    }
}

/// Statistics of one parameter's values.
pub fn param_summary(name: &str, xs: &[f64]) -> ParamSummary {
    let (m, var) = mean_var(xs);
    let s = var.sqrt();
    let mut sorted = xs.to_vec();
    sorted.sort_by(f64::total_cmp);
    let cov = if m != 0.0 { s / m.abs() * 100.0 } else { f64::NAN };
    ParamSummary {
        name: name.to_string(),
        mean: m,
        sd: s,
        cov_percent: cov,
        q05: quantile_sorted(&sorted, 0.05),
        q50: quantile_sorted(&sorted, 0.50),
        q95: quantile_sorted(&sorted, 0.95),
    }
}

/// Pearson correlation matrix of the columns.
pub fn correlation(names: &[String], columns: &[Vec<f64>]) -> Correlation {
    let means: Vec<f64> = columns.iter().map(|c| mean(c)).collect();
    let d = columns.len();
    let mut cov = vec![vec![0.0; d]; d];
    for i in 0..d {
        for j in i..d {
            let c: f64 = columns[i].iter().zip(&columns[j]).map(|(a, b)| (a - means[i]) * (b - means[j])).sum();
            cov[i][j] = c;
            cov[j][i] = c;
        }
    }
    let matrix = (0..d)
        .map(|i| {
            (0..d)
                .map(|j| {
                    let denom = (cov[i][i] * cov[j][j]).sqrt();
                    if i == j && cov[i][i] > 0.0 {
                        Some(1.0)
                    } else if denom > 0.0 && denom.is_finite() {
                        Some((cov[i][j] / denom).clamp(-1.0, 1.0))
                    } else {
                        None
                    }
                })
                .collect()
        })
        .collect();
    Correlation { names: names.to_vec(), matrix }
}

/// Columns (one per parameter) of row-major samples.
pub fn columns(samples: &[Vec<f64>], dim: usize) -> Vec<Vec<f64>> {
    (0..dim).map(|k| samples.iter().map(|s| s[k]).collect()).collect()
}

/// Format like C's `%.{sig}g`: fixed notation for moderate magnitudes, exponent otherwise.
pub fn fmt_g(x: f64, sig: usize) -> String {
    if !x.is_finite() {
        return if x.is_nan() { "-".to_string() } else { format!("{x}") };
    }
    if x == 0.0 {
        return "0".to_string();
    }
    let e = x.abs().log10().floor() as i32;
    if (-4..sig as i32).contains(&e) {
        let decimals = (sig as i32 - 1 - e).max(0) as usize;
        format!("{x:.decimals$}")
    } else {
        format!("{:.*e}", sig.saturating_sub(1), x)
    }
}

/// The table printed at the end of `pisces run`.
pub fn table(s: &Summary) -> String {
    let w = s.parameters.iter().map(|p| p.name.len()).max().unwrap_or(0).max("parameter".len());
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{:<w$}  {:>12}  {:>12}  {:>9}  {:>12}  {:>12}  {:>12}",
        "parameter", "mean", "sd", "CoV %", "q05", "q50", "q95"
    );
    for p in &s.parameters {
        let _ = writeln!(
            out,
            "{:<w$}  {:>12}  {:>12}  {:>9}  {:>12}  {:>12}  {:>12}",
            p.name,
            fmt_g(p.mean, 6),
            fmt_g(p.sd, 6),
            fmt_g(p.cov_percent, 4),
            fmt_g(p.q05, 6),
            fmt_g(p.q50, 6),
            fmt_g(p.q95, 6)
        );
    }
    let warnings = s.warnings();
    if s.log_evidence.is_empty() {
        match s.evidence_failures.get("bridge") {
            Some(why) => {
                let _ = writeln!(
                    out,
                    "log-evidence: none (the {} sampler makes no estimate; bridge sampling failed: {why})",
                    s.sampler
                );
            }
            None => {
                let _ = writeln!(out, "log-evidence: none (the {} sampler makes no estimate; use --bridge)", s.sampler);
            }
        }
    } else if let Some(why) = s.evidence_failures.get("bridge") {
        let _ = writeln!(out, "log-evidence (bridge): none (bridge sampling failed: {why})");
    }
    for (method, e) in &s.log_evidence {
        let mark = if s.evidence_unreliable(method) { "  UNRELIABLE: see the warnings" } else { "" };
        let _ = writeln!(out, "log-evidence ({method}): {} ± {}{mark}", fmt_g(e.value, 8), fmt_g(e.std_error, 3));
    }
    match &s.cost {
        Some(c) => {
            let _ = writeln!(
                out,
                "samples: {}, steps: {}, exact model runs: {} ({} failed), emulator calls: {}",
                s.n_samples, s.n_steps, c.exact_runs, s.evaluations.failures, c.emulator_calls
            );
            // The paper's kernel makes one run per sample and stage: N·(tempering stages + 1).
            let tempering = s.diagnostics.detail::<SurrogateDiagnostics>().map_or(0, |d| d.tempering_stages);
            let paper = s.n_samples as u64 * (tempering as u64 + 1);
            let ratio = |runs: u64| fmt_g(runs as f64 / c.exact_runs.max(1) as f64, 3);
            let _ = writeln!(
                out,
                "plain TMCMC with the same N and stages: {} model runs with this kernel ({}x the surrogate's), {} \
                 with the paper's (N·(stages + 1), {}x)",
                c.plain_tmcmc_runs,
                ratio(c.plain_tmcmc_runs),
                paper,
                ratio(paper)
            );
        }
        None => {
            let _ = writeln!(
                out,
                "samples: {}, steps: {}, likelihood evaluations: {}, failed evaluations: {}",
                s.n_samples, s.n_steps, s.evaluations.evaluations, s.evaluations.failures
            );
        }
    }
    for w in warnings {
        let _ = writeln!(out, "warning: {w}");
    }
    if let Some(w) = s.evidence_disagreement() {
        let _ = writeln!(out, "warning: {w}");
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_match_numpy_linear() {
        let xs: Vec<f64> = (1..=10).map(f64::from).collect();
        assert_eq!(quantile_sorted(&xs, 0.5), 5.5);
        assert!((quantile_sorted(&xs, 0.05) - 1.45).abs() < 1e-12);
        assert!((quantile_sorted(&xs, 0.95) - 9.55).abs() < 1e-12);
    }

    #[test]
    fn moments_and_correlation() {
        let a = vec![1.0, 2.0, 3.0, 4.0];
        let b = vec![2.0, 4.0, 6.0, 8.0];
        let c = vec![1.0, 1.0, 1.0, 1.0];
        let p = param_summary("a", &a);
        assert_eq!(p.mean, 2.5);
        assert!((p.sd - (5.0f64 / 3.0).sqrt()).abs() < 1e-15);
        assert!((p.cov_percent - p.sd / 2.5 * 100.0).abs() < 1e-12);
        let names: Vec<String> = ["a", "b", "c"].iter().map(|s| s.to_string()).collect();
        let r = correlation(&names, &[a, b, c]);
        assert_eq!(r.matrix[0][0], Some(1.0));
        assert!((r.matrix[0][1].unwrap() - 1.0).abs() < 1e-12);
        assert_eq!(r.matrix[0][2], None);
        assert_eq!(r.matrix[2][2], None);
    }

    #[test]
    fn non_finite_round_trips_as_null() {
        let e = EvidenceEntry { value: -3.5, std_error: f64::NAN };
        let s = serde_json::to_string(&e).unwrap();
        assert_eq!(s, r#"{"value":-3.5,"std_error":null}"#);
        let back: EvidenceEntry = serde_json::from_str(&s).unwrap();
        assert!(back.std_error.is_nan());
    }

    #[test]
    fn disagreeing_evidence_estimates_are_flagged() {
        let e = |value, std_error| EvidenceEntry { value, std_error };
        let map = |own: EvidenceEntry, bridge: Option<EvidenceEntry>| {
            let mut m = BTreeMap::from([("tmcmc".to_string(), own)]);
            if let Some(b) = bridge {
                m.insert("bridge".to_string(), b);
            }
            m
        };
        // The cubic funnel before the look-ahead kernel: 50.17 ± 0.29 against 61.75 ± 0.03.
        let w = evidence_disagreement(&map(e(50.17, 0.29), Some(e(61.75, 0.03)))).unwrap();
        assert!(w.contains("tmcmc 50.17") && w.contains("bridge 61.75") && w.contains("Funnels"), "{w}");
        // Agreement within 4 combined s.e., or within 0.1, or one estimate only: no warning.
        assert!(evidence_disagreement(&map(e(61.99, 0.13), Some(e(62.06, 0.02)))).is_none());
        assert!(evidence_disagreement(&map(e(1.00, 0.001), Some(e(1.08, 0.001)))).is_none());
        assert!(evidence_disagreement(&map(e(1.0, 0.1), None)).is_none());
        assert!(evidence_disagreement(&map(e(1.0, f64::NAN), Some(e(3.0, 0.1)))).is_none());
        // 0.5 apart at 0.1 combined s.e.: flagged.
        assert!(evidence_disagreement(&map(e(1.0, 0.06), Some(e(1.5, 0.08)))).is_some());
    }

    #[test]
    fn g_format() {
        assert_eq!(fmt_g(1.0, 6), "1.00000");
        assert_eq!(fmt_g(0.0123456789, 6), "0.0123457");
        assert_eq!(fmt_g(1.5e-7, 3), "1.50e-7");
        assert_eq!(fmt_g(123456789.0, 6), "1.23457e8");
        assert_eq!(fmt_g(f64::NAN, 6), "-");
    }
}
