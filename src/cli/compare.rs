//! `pisces compare`: Bayes factors and posterior model probabilities of finished runs,
//! from the log-evidence in each run directory's `summary.json`.

use super::bad_input;
use super::output::{self, SUMMARY};
use crate::run_dir::summary::Summary;
use anyhow::Context as _;
use pisces_samplers::{Candidate, LogEvidence, SamplerError, compare};
use std::path::{Path, PathBuf};

/// Which log-evidence estimate to compare.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Estimate {
    /// `sampler` if every run has it, else `bridge` if every run has that.
    Auto,
    /// Each run's sampler's own estimate, under the sampler's name in summary.json (TMCMC's
    /// `tmcmc`, the surrogate's exact-corrected `tmcmc_surrogate`, a sampler of your own
    /// binary's); `tmcmc` is accepted too.
    #[value(alias = "tmcmc")]
    Sampler,
    /// Bridge sampling from the posterior samples (`pisces run --bridge`).
    Bridge,
}

/// Options of `pisces compare`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Run directories of `pisces run`, one per model (each with a summary.json).
    #[arg(value_name = "RUN_DIR", required = true, num_args = 1..)]
    pub runs: Vec<PathBuf>,
    /// Prior model probabilities, one per run in the order given, comma-separated
    /// (normalised to sum 1) [default: equal].
    #[arg(long, value_name = "P1,P2,...", value_delimiter = ',', conflicts_with = "prior")]
    pub prior_prob: Vec<f64>,
    /// Prior probability of one model by name, NAME=P (repeatable; NAME is the run
    /// directory's name, or the one given with --names); models not named share what is left.
    #[arg(long, value_name = "NAME=P")]
    pub prior: Vec<String>,
    /// Names of the models, comma-separated, in the order of the runs [default: the run
    /// directories' names].
    #[arg(long, value_name = "N1,N2,...", value_delimiter = ',')]
    pub names: Vec<String>,
    /// The log-evidence estimate to use.
    #[arg(long, value_enum, default_value_t = Estimate::Auto)]
    pub evidence: Estimate,
    /// Also write the comparison as JSON to FILE (`-`: standard output). A regular file is
    /// replaced atomically; a symbolic link, FIFO or device is written through.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
}

fn read_summary(dir: &Path) -> anyhow::Result<Summary> {
    let path = dir.join(SUMMARY);
    let text = pisces_core::config::read_input_string(&path).map_err(|e| {
        bad_input(format!("{}: {e} (is {} a finished `pisces run` directory?)", path.display(), dir.display()))
    })?;
    Summary::from_json(&text).map_err(|e| bad_input(format!("{}: not a Pisces summary: {e}", path.display())))
}

fn model_names(args: &Args) -> anyhow::Result<Vec<String>> {
    if !args.names.is_empty() {
        if args.names.len() != args.runs.len() {
            return Err(bad_input(format!("--names: {} names for {} runs", args.names.len(), args.runs.len())));
        }
        return Ok(args.names.clone());
    }
    Ok(args
        .runs
        .iter()
        .map(|r| {
            output::absolute(r)
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_else(|| r.display().to_string())
        })
        .collect())
}

/// Prior model probabilities from `--prior-prob` or `--prior`, normalised.
fn priors(args: &Args, names: &[String]) -> anyhow::Result<Vec<f64>> {
    let n = names.len();
    let check = |what: &str, p: f64| -> anyhow::Result<()> {
        if p.is_finite() && p > 0.0 {
            Ok(())
        } else {
            Err(bad_input(format!(
                "{what}: a prior probability must be finite and > 0, got {p} (leave a model out of the comparison instead of giving it 0)"
            )))
        }
    };
    let raw: Vec<f64> = if !args.prior_prob.is_empty() {
        if args.prior_prob.len() != n {
            return Err(bad_input(format!("--prior-prob: {} values for {n} runs", args.prior_prob.len())));
        }
        for &p in &args.prior_prob {
            check("--prior-prob", p)?;
        }
        args.prior_prob.clone()
    } else if !args.prior.is_empty() {
        let mut given: Vec<Option<f64>> = vec![None; n];
        for s in &args.prior {
            let (name, p) = s
                .split_once('=')
                .ok_or_else(|| bad_input(format!("--prior `{s}`: write NAME=P, e.g. --prior {}=0.5", names[0])))?;
            let p: f64 = p.trim().parse().map_err(|e| bad_input(format!("--prior `{s}`: {e}")))?;
            check(&format!("--prior `{s}`"), p)?;
            let i = names.iter().position(|m| m == name.trim()).ok_or_else(|| {
                bad_input(format!(
                    "--prior `{s}`: no model named `{}`; the models are {}",
                    name.trim(),
                    names.join(", ")
                ))
            })?;
            if given[i].is_some() {
                return Err(bad_input(format!("--prior: model `{}` given twice", names[i])));
            }
            given[i] = Some(p);
        }
        let sum: f64 = given.iter().flatten().sum();
        let rest = given.iter().filter(|g| g.is_none()).count();
        if rest > 0 && sum >= 1.0 {
            return Err(bad_input(format!(
                "--prior: the probabilities given sum to {sum}, leaving nothing for the other models"
            )));
        }
        let share = if rest > 0 { (1.0 - sum) / rest as f64 } else { 0.0 };
        given.into_iter().map(|g| g.unwrap_or(share)).collect()
    } else {
        vec![1.0; n]
    };
    Ok(normalised(raw))
}

/// Probabilities (finite, > 0) divided by their sum; scaled by the largest first where the
/// sum overflows (`1e308,1e308` summed to infinity and every probability became 0).
fn normalised(raw: Vec<f64>) -> Vec<f64> {
    let total: f64 = raw.iter().sum();
    if total.is_finite() {
        return raw.into_iter().map(|p| p / total).collect();
    }
    let max = raw.iter().copied().fold(0.0, f64::max);
    let total: f64 = raw.iter().map(|p| p / max).sum();
    raw.into_iter().map(|p| p / max / total).collect()
}

/// Refuse a run whose chosen estimate has no finite ln Z or standard error (`null` in its
/// summary.json), naming the file, instead of the comparison's own option message.
fn check_estimate(dir: &Path, key: &str, e: &crate::run_dir::summary::EvidenceEntry) -> anyhow::Result<()> {
    let file = dir.join(SUMMARY);
    // `null` is read back as NaN.
    let shown = |v: f64| if v.is_nan() { "null".to_string() } else { v.to_string() };
    let what = if !e.value.is_finite() {
        format!("has no log-evidence (ln Z `{key}` is {})", shown(e.value))
    } else if !(e.std_error.is_finite() && e.std_error >= 0.0) {
        format!("has no standard error for its log-evidence (`{key}` std_error is {})", shown(e.std_error))
    } else {
        return Ok(());
    };
    Err(bad_input(format!(
        "{} {what}: the run did not estimate it; leave the run out of the comparison, or compare another estimate with --evidence",
        file.display()
    )))
}

/// The summary key of a run's estimate of `family`: the sampler's own is under the
/// sampler's name (`tmcmc`, `tmcmc_surrogate` for the exact-corrected surrogate estimate,
/// docs/surrogate.md), bridge sampling's under `bridge`.
fn key<'a>(s: &'a Summary, family: &str) -> Option<&'a str> {
    let k = if family == "sampler" { s.sampler.as_str() } else { "bridge" };
    s.log_evidence.contains_key(k).then_some(k)
}

/// The summary key of every run's estimate, and the method's name for the output (the
/// distinct keys, joined by " and ").
fn method<'a>(args: &Args, summaries: &'a [(PathBuf, Summary)]) -> anyhow::Result<(Vec<&'a str>, String)> {
    let keys = |m: &str| summaries.iter().map(|(_, s)| key(s, m)).collect::<Option<Vec<_>>>();
    let missing = |m: &str| {
        summaries
            .iter()
            .filter(|(_, s)| key(s, m).is_none())
            .map(|(d, _)| d.display().to_string())
            .collect::<Vec<_>>()
            .join(", ")
    };
    let found = match args.evidence {
        Estimate::Sampler => keys("sampler").ok_or_else(|| {
            bad_input(format!(
                "--evidence sampler: no log-evidence of the run's own sampler in the summary.json of {}",
                missing("sampler")
            ))
        })?,
        Estimate::Bridge => keys("bridge").ok_or_else(|| {
            bad_input(format!(
                "--evidence bridge: no `bridge` log-evidence in the summary.json of {}",
                missing("bridge")
            ))
        })?,
        Estimate::Auto => keys("sampler").or_else(|| keys("bridge")).ok_or_else(|| {
            bad_input(format!(
                "no log-evidence estimate common to every run (the sampler's own missing in {}; bridge missing in {}); \
                 run a sampler that estimates it (TMCMC), or `pisces run --bridge`",
                missing("sampler"),
                missing("bridge")
            ))
        })?,
    };
    let mut distinct: Vec<&str> = found.clone();
    distinct.sort();
    distinct.dedup();
    Ok((found, distinct.join(" and ")))
}

/// Bayes factors compare models of the same data: refuse runs whose data differ.
fn check_same_data(summaries: &[(PathBuf, Summary)]) -> anyhow::Result<()> {
    let known: Vec<(&PathBuf, &String)> =
        summaries.iter().filter_map(|(d, s)| s.data_sha256.as_ref().map(|f| (d, f))).collect();
    if let Some((d0, f0)) = known.first()
        && let Some((d1, f1)) = known.iter().find(|(_, f)| f != f0)
    {
        return Err(bad_input(format!(
            "{} and {} were run on different data (data SHA-256 {}… and {}…); evidence compares models of the same data",
            d0.display(),
            d1.display(),
            &f0[..12.min(f0.len())],
            &f1[..12.min(f1.len())]
        )));
    }
    if !known.is_empty() {
        for (d, s) in summaries.iter().filter(|(_, s)| s.data_sha256.is_none()) {
            let _ = s;
            super::eprint_line(&format!(
                "note: {}: no data fingerprint in its {SUMMARY} (a [target] run, or an older Pisces); not checked",
                d.display()
            ));
        }
    }
    Ok(())
}

/// Run the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let names = model_names(&args)?;
    if let Some(i) = (0..names.len()).find(|&i| names[..i].contains(&names[i])) {
        return Err(bad_input(format!("model name `{}` appears twice; give distinct names with --names", names[i])));
    }
    let priors = priors(&args, &names)?;
    let summaries: Vec<(PathBuf, Summary)> =
        args.runs.iter().map(|d| read_summary(d).map(|s| (d.clone(), s))).collect::<anyhow::Result<_>>()?;
    check_same_data(&summaries)?;
    let (keys, method) = method(&args, &summaries)?;
    for ((dir, s), &key) in summaries.iter().zip(&keys) {
        check_estimate(dir, key, &s.log_evidence[key])?;
    }
    for ((dir, s), name) in summaries.iter().zip(&names) {
        if let Some(w) = s.evidence_disagreement() {
            super::eprint_line(&format!("warning: {name} ({}): {w}", dir.display()));
        }
    }
    let candidates: Vec<Candidate> = summaries
        .iter()
        .zip(&names)
        .zip(&priors)
        .zip(&keys)
        .map(|((((_, s), name), &p), &key)| Candidate {
            name: name.clone(),
            log_evidence: LogEvidence::from(s.log_evidence[key]),
            prior_probability: p,
        })
        .collect();
    let cmp = compare(&candidates).map_err(|e| match e {
        SamplerError::Options { .. } => bad_input(e.to_string()),
        other => anyhow::Error::new(other),
    })?;
    super::print_out(&format!("log-evidence estimate used: {method}\n{cmp}\n"))?;
    if let Some(path) = &args.json {
        let value = serde_json::json!({
            "evidence_method": method,
            "runs": args.runs.iter().map(|r| r.display().to_string()).collect::<Vec<_>>(),
            "comparison": cmp,
        });
        output::write_named(path, output::json_text(&value).as_bytes())
            .with_context(|| format!("cannot write {}", output::named(path)))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::run_dir::summary::EvidenceEntry;

    /// `1e308,1e308` summed to infinity, and every probability became 0.
    #[test]
    fn huge_prior_probabilities_are_normalised() {
        assert_eq!(normalised(vec![1e308, 1e308]), vec![0.5, 0.5]);
        assert_eq!(normalised(vec![f64::MAX, f64::MAX / 4.0]), vec![0.8, 0.2]);
        assert_eq!(normalised(vec![0.3, 0.7]), vec![0.3, 0.7]);
        assert_eq!(normalised(vec![1.0; 4]), vec![0.25; 4]);
    }

    /// A null ln Z (read back as NaN) is named as missing in its summary.json.
    #[test]
    fn a_null_log_evidence_names_the_file() {
        let dir = Path::new("runs/a");
        assert!(check_estimate(dir, "tmcmc", &EvidenceEntry { value: -3.0, std_error: 0.1 }).is_ok());
        let e = check_estimate(dir, "tmcmc", &EvidenceEntry { value: f64::NAN, std_error: 0.1 }).unwrap_err();
        assert_eq!(crate::cli::exit_code(&e), 2);
        let m = e.to_string();
        assert!(m.contains("runs/a/summary.json has no log-evidence (ln Z `tmcmc` is null)"), "{m}");
        let e = check_estimate(dir, "bridge", &EvidenceEntry { value: 1.0, std_error: f64::NAN }).unwrap_err();
        let m = e.to_string();
        assert!(m.contains("no standard error") && m.contains("`bridge` std_error is null"), "{m}");
    }
}
