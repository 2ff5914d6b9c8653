//! `pisces run`: sample the posterior a configuration describes and write a run directory.
//!
//! Order of work: read and validate everything (configuration, overrides, sampler options,
//! model, data, an existing checkpoint when resuming) before the run directory is created
//! or touched, so bad input never leaves files behind.

use super::bad_input;
use super::config::{EvidenceConfig, LoadedConfig, Overrides};
use super::output::{self, CONFIG, SAMPLES, STAGES, SUMMARY, TIMING};
use super::progress::{Mode, StepProgress};
use super::summary::{self, Summary};
use anyhow::Context as _;
use pisces_samplers::driver::{CHECKPOINT_FILE, Checkpointing};
use pisces_samplers::{RunResult, SampleSet, SamplerConfig, SamplerError, bridge_sampling};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Options of `pisces run`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The run configuration (TOML): [model] + [noise] + [data] or [target], one
    /// [prior.NAME] per parameter, [sampler], optionally [evidence].
    #[arg(value_name = "CONFIG.toml")]
    pub config: PathBuf,
    /// Run directory to write [default: runs/<config file stem>].
    #[arg(long, short, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Seed of the sampler's random streams (replaces `sampler.seed`).
    #[arg(long, value_name = "S")]
    pub seed: Option<u64>,
    #[command(flatten)]
    pub overrides: Overrides,
    /// Continue the run in DIR from its checkpoint (same configuration and data required);
    /// starts afresh if DIR has no checkpoint. The result is identical to an uninterrupted run.
    #[arg(long, conflicts_with = "force")]
    pub resume: bool,
    /// Delete the results and checkpoint an earlier run left in DIR and start over.
    #[arg(long)]
    pub force: bool,
    /// Also estimate the log-evidence by bridge sampling from the posterior samples
    /// (same as `[evidence] bridge = true`).
    #[arg(long)]
    pub bridge: bool,
    /// Show no progress (only the summary table on stdout and errors on stderr).
    #[arg(long, short)]
    pub quiet: bool,
}

/// Everything checked before the run directory is touched.
struct Prepared {
    problem: pisces_core::Problem,
    sampler: SamplerConfig,
    evidence: EvidenceConfig,
    out: PathBuf,
    config_text: String,
    checkpoint: Checkpointing,
}

fn sampler_error(file: &Path, e: SamplerError) -> anyhow::Error {
    match e {
        SamplerError::Options { .. } => bad_input(format!("{}: [sampler]: {e}", file.display())),
        SamplerError::Checkpoint { .. } => bad_input(e.to_string()),
        other => anyhow::Error::new(other),
    }
}

fn io_context(path: &Path) -> String {
    format!("cannot write {}", path.display())
}

fn prepare(args: &Args) -> anyhow::Result<Prepared> {
    let mut cfg = LoadedConfig::load(&args.config, &args.overrides.set)?;
    let file = cfg.file.clone();

    let mut sampler: SamplerConfig = cfg.section("sampler")?.unwrap_or_default();
    if let Some(seed) = args.seed {
        sampler.set_seed(seed);
    }
    sampler.validate().map_err(|e| sampler_error(&file, e))?;
    let mut evidence: EvidenceConfig = cfg.section("evidence")?.unwrap_or_default();
    evidence.bridge |= args.bridge;

    let problem = cfg.build_problem()?;

    let out = match &args.out {
        Some(o) => o.clone(),
        None => {
            let stem = file.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "run".into());
            PathBuf::from("runs").join(stem)
        }
    };

    // The effective configuration: the sampler table with every default filled in.
    let sampler_value = toml::Value::try_from(&sampler).context("cannot write the [sampler] table")?;
    let mut extra = vec![("sampler", sampler_value)];
    if evidence.bridge || cfg.table.contains_key("evidence") {
        extra.push(("evidence", toml::Value::try_from(&evidence).context("cannot write the [evidence] table")?));
    }
    cfg.table.remove("sampler");
    let config_text = cfg.text_for(&out, &extra);

    let data_bytes = match &problem.data_file {
        Some(f) => std::fs::read(f)
            .map_err(|e| bad_input(format!("{}: cannot read data file {}: {e}", file.display(), f.display())))?,
        None => Vec::new(),
    };
    let fingerprint = pisces_core::config::fingerprint(&[config_text.as_bytes(), &data_bytes]);
    let checkpoint = Checkpointing { dir: out.clone(), fingerprint, resume: args.resume };

    check_out_dir(&out, args, &sampler, &checkpoint)?;
    Ok(Prepared { problem, sampler, evidence, out, config_text, checkpoint })
}

/// Refuse to overwrite an earlier run, and check the checkpoint of one being resumed.
fn check_out_dir(out: &Path, args: &Args, sampler: &SamplerConfig, cp: &Checkpointing) -> anyhow::Result<()> {
    if !out.exists() {
        return Ok(());
    }
    if !out.is_dir() {
        return Err(bad_input(format!("--out {}: exists and is not a directory", out.display())));
    }
    let checkpoint = out.join(CHECKPOINT_FILE);
    let earlier: Vec<&str> = [CHECKPOINT_FILE, SUMMARY, SAMPLES].into_iter().filter(|f| out.join(f).exists()).collect();
    if args.resume {
        if checkpoint.exists() {
            // Read it now (fingerprint, integrity), before anything in DIR is replaced.
            let loaded = sampler.check_checkpoint(cp);
            loaded.map_err(|e| sampler_error(&args.config, e))?;
        } else if !earlier.is_empty() {
            return Err(bad_input(format!(
                "--resume: {} holds results ({}) but no checkpoint to continue from; use --force to start over, or another --out",
                out.display(),
                earlier.join(", ")
            )));
        }
        return Ok(());
    }
    if earlier.is_empty() {
        return Ok(());
    }
    if !args.force {
        return Err(bad_input(format!(
            "{} already holds a run ({}); use --resume to continue it, --force to start over, or another --out",
            out.display(),
            earlier.join(", ")
        )));
    }
    Ok(())
}

/// Remove what an earlier run left (only Pisces's own files).
fn clear_out_dir(out: &Path) -> anyhow::Result<()> {
    let mut files = output::result_files(out);
    files.push(out.join(CHECKPOINT_FILE));
    files.push(out.join(format!("{CHECKPOINT_FILE}.tmp")));
    for f in files {
        if f.exists() {
            std::fs::remove_file(&f).with_context(|| format!("cannot remove {}", f.display()))?;
        }
    }
    let stages = out.join(STAGES);
    if stages.is_dir() {
        for entry in std::fs::read_dir(&stages).with_context(|| format!("cannot read {}", stages.display()))? {
            let p = entry?.path();
            let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
            if name.starts_with("stage_") || name.starts_with(".stage_") {
                std::fs::remove_file(&p).with_context(|| format!("cannot remove {}", p.display()))?;
            }
        }
    }
    Ok(())
}

/// Per-step wall-clock times of this invocation (for `timing.json`).
#[derive(serde::Serialize)]
struct StepTime {
    step: usize,
    seconds: f64,
}

#[derive(serde::Serialize)]
struct Timing {
    note: &'static str,
    threads: usize,
    started_unix_seconds: f64,
    total_seconds: f64,
    resume_option: bool,
    steps: Vec<StepTime>,
    bridge_seconds: Option<f64>,
    first_failure: Option<String>,
}

/// Run the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let started = Instant::now();
    let started_unix =
        std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs_f64()).unwrap_or(0.0);
    let p = prepare(&args)?;
    let out = &p.out;

    // Validation passed: from here on the run directory is written.
    if args.force {
        clear_out_dir(out)?;
    }
    std::fs::create_dir_all(out.join(STAGES))
        .with_context(|| format!("cannot create {}", out.join(STAGES).display()))?;
    let config_path = out.join(CONFIG);
    output::write_atomic(&config_path, p.config_text.as_bytes()).with_context(|| io_context(&config_path))?;

    let progress = StepProgress::new(Mode::detect(args.quiet));
    let names = p.problem.posterior.names().to_vec();
    let mut step_times = Vec::new();
    let mut last = Instant::now();
    let mut observer = |step: usize, set: &SampleSet, diag: &serde_json::Value| -> Result<(), SamplerError> {
        progress.step_done(diag);
        let path = output::stage_file(out, step);
        output::write_atomic(&path, output::samples_csv(&names, set).as_bytes())
            .map_err(|source| SamplerError::Io { path: path.display().to_string(), source })?;
        step_times.push(StepTime { step: step + 1, seconds: last.elapsed().as_secs_f64() });
        last = Instant::now();
        Ok(())
    };
    let result = p.sampler.run(&p.problem.posterior, Some(&p.checkpoint), &progress, &mut observer);
    progress.flush();
    let result = result.map_err(|e| sampler_error(&args.config, e)).with_context(|| {
        format!("the run in {} did not finish (its checkpoint and stage files are kept)", out.display())
    })?;

    let mut log_evidence = BTreeMap::new();
    if let Some(e) = result.log_evidence {
        log_evidence.insert(result.sampler.clone(), e.into());
    }
    let mut bridge_seconds = None;
    if p.evidence.bridge {
        let t = Instant::now();
        match bridge_sampling(&p.problem.posterior, &result.posterior, p.sampler.seed()) {
            Ok(e) => {
                log_evidence.insert("bridge".to_string(), e.into());
            }
            Err(e) => progress.println(&format!("warning: bridge sampling failed, no `bridge` estimate: {e}")),
        }
        bridge_seconds = Some(t.elapsed().as_secs_f64());
    }
    let s = make_summary(&result, p.sampler.seed(), log_evidence);

    let samples_path = out.join(SAMPLES);
    output::write_atomic(&samples_path, output::samples_csv(&result.names, &result.posterior).as_bytes())
        .with_context(|| io_context(&samples_path))?;
    if let Some(msg) = p.problem.posterior.first_failure() {
        progress.println(&format!(
            "warning: {} of {} likelihood evaluations failed; one of them: {msg}",
            result.counts.failures, result.counts.evaluations
        ));
    }
    let timing = Timing {
        note: "wall-clock information of the last invocation; not reproducible (summary.json is)",
        threads: rayon::current_num_threads(),
        started_unix_seconds: started_unix,
        total_seconds: started.elapsed().as_secs_f64(),
        resume_option: args.resume,
        steps: step_times,
        bridge_seconds,
        first_failure: p.problem.posterior.first_failure(),
    };
    let timing_path = out.join(TIMING);
    output::write_atomic(&timing_path, output::json_text(&timing).as_bytes())
        .with_context(|| io_context(&timing_path))?;
    let summary_path = out.join(SUMMARY);
    output::write_atomic(&summary_path, output::json_text(&s).as_bytes()).with_context(|| io_context(&summary_path))?;

    print!("{}", summary::table(&s));
    println!("run directory: {}", out.display());
    Ok(())
}

/// The reproducible summary of a finished run.
pub fn make_summary(result: &RunResult, seed: u64, log_evidence: BTreeMap<String, summary::EvidenceEntry>) -> Summary {
    let cols = summary::columns(&result.posterior.samples, result.names.len());
    Summary {
        format: summary::FORMAT.to_string(),
        sampler: result.sampler.clone(),
        seed,
        n_samples: result.posterior.samples.len(),
        n_steps: result.steps.len(),
        parameters: result.names.iter().zip(&cols).map(|(n, c)| summary::param_summary(n, c)).collect(),
        correlation: summary::correlation(&result.names, &cols),
        log_evidence,
        evaluations: result.counts,
        cost: result.cost,
        steps: result.steps.clone(),
        diagnostics: result.diagnostics.clone(),
    }
}
