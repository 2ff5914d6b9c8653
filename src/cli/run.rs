//! `pisces run`: sample the posterior a configuration describes and write a run directory.
//!
//! Order of work: read and validate everything (configuration, overrides, sampler options,
//! model, data, an existing checkpoint when resuming) before the run directory is created
//! or touched, so bad input never leaves files behind.

use super::bad_input;
use super::config::{EvidenceConfig, LoadedConfig, Overrides};
use super::output::{self, CONFIG, LOCK, SAMPLES, SUMMARY, TIMING};
use super::progress::{Mode, StepProgress};
use crate::run_dir::stages::{self, CHECKSUMS, STAGES};
use crate::run_dir::summary::{self, Summary};
use crate::run_dir::timing::{Invocation, StepTime, Timing};
use crate::run_dir::{self, CHECKPOINT_FILE};
use anyhow::Context as _;
use pisces_samplers::driver::{Checkpointing, continues_journal};
use pisces_samplers::{MemoryEstimate, SampleSet, SamplerConfig, SamplerError, StepRecord, bridge_sampling};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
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
    /// Seed of the sampler's random streams (replaces `sampler.seed`); 0 to 2^63 − 1, the
    /// range of a TOML integer, since the seed is written into config.toml.
    #[arg(long, value_name = "S", value_parser = clap::value_parser!(u64).range(..=i64::MAX as u64))]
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
    /// The model's code path: `auto` (the fastest this CPU has) or, for the swimmer,
    /// `scalar`, `avx2` or `avx512`. Every path gives the same bits (docs/performance.md),
    /// so it is not part of the resume fingerprint: a run may be resumed on another path.
    /// A path this CPU or model lacks is an error (exit code 2). For tests and benchmarks;
    /// timing.json records the path of every invocation.
    #[arg(long, value_name = "PATH", default_value = "auto")]
    pub code_path: String,
}

/// Where `pisces run` evaluates the likelihood: this process's threads (the default), or
/// also the other ranks of an MPI job (`--features mpi`).
#[derive(Default)]
pub struct Backend<'a> {
    #[cfg(feature = "mpi")]
    pub mpi: Option<&'a pisces_mpi::Session>,
    #[cfg(not(feature = "mpi"))]
    pub _none: std::marker::PhantomData<&'a ()>,
}

/// What an MPI worker builds `pisces run`'s problem from: the configuration's name (for
/// messages) and its text after `--set` overrides (JSON-encoded, as bytes for pisces-mpi).
#[cfg(feature = "mpi")]
#[derive(serde::Serialize, serde::Deserialize)]
struct Recipe {
    file: PathBuf,
    table: String,
    /// `--code-path` (`None`: auto).
    code_path: Option<String>,
}

#[cfg(feature = "mpi")]
fn recipe(config: &LoadedConfig, context: &pisces_core::BuildContext) -> anyhow::Result<Vec<u8>> {
    let table = toml::to_string(&config.table).map_err(|e| anyhow::anyhow!("cannot encode the configuration: {e}"))?;
    let code_path = context.code_path().map(String::from);
    serde_json::to_vec(&Recipe { file: config.file.clone(), table, code_path })
        .map_err(|e| anyhow::anyhow!("cannot encode the configuration: {e}"))
}

/// An MPI worker's problem builder: rank 0's [`recipe`] built as rank 0 built it, in `ctx`
/// (which serves the files rank 0 read).
#[cfg(feature = "mpi")]
pub(super) fn build_shipped(recipe: &[u8], ctx: &pisces_core::BuildContext) -> Result<pisces_core::Posterior, String> {
    let r: Recipe =
        serde_json::from_slice(recipe).map_err(|e| format!("cannot read the shipped configuration: {e}"))?;
    let table: toml::Table = r.table.parse().map_err(|e| format!("cannot read the shipped configuration: {e}"))?;
    let cfg = LoadedConfig { file: r.file, table, base_dir: ctx.base_dir.clone() };
    let ctx = ctx.clone().with_code_path(r.code_path);
    let problem = cfg.build_problem_in(&ctx).map_err(|e| super::error_text(&e))?;
    Ok(problem.posterior)
}

/// Everything checked before the run directory is touched.
struct Prepared {
    problem: pisces_core::Problem,
    /// The configuration after overrides and the context the problem was built in (which
    /// recorded the files it read): what MPI workers need to build it again.
    #[cfg_attr(not(feature = "mpi"), allow(dead_code))]
    config: LoadedConfig,
    #[cfg_attr(not(feature = "mpi"), allow(dead_code))]
    context: pisces_core::BuildContext,
    sampler: Box<dyn SamplerConfig>,
    evidence: EvidenceConfig,
    out: PathBuf,
    config_text: String,
    checkpoint: Checkpointing,
    /// SHA-256 of the data file (`None` for a [target]).
    data_fingerprint: Option<String>,
    /// Files the run reads (canonical paths), which it must never write over.
    inputs: Vec<PathBuf>,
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

    // `type` defaults to tmcmc, as the documentation says.
    if let Some(toml::Value::Table(t)) = cfg.table.get_mut("sampler") {
        t.entry("type").or_insert_with(|| toml::Value::String("tmcmc".into()));
    }
    let mut sampler: Box<dyn SamplerConfig> = cfg.section("sampler")?.unwrap_or_default();
    if let Some(seed) = args.seed {
        sampler.set_seed(seed);
    }
    sampler.validate().map_err(|e| sampler_error(&file, e))?;
    let mut evidence: EvidenceConfig = cfg.section("evidence")?.unwrap_or_default();
    evidence.bridge |= args.bridge;

    let context = cfg.context().with_code_path(Some(args.code_path.clone()));
    let code = super::code::announce(&cfg, &context)?;
    let problem = cfg.build_problem_in(&context)?;
    check_memory(&file, sampler.as_ref(), problem.posterior.dim())?;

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
    let (config_text, fingerprint_text) = cfg.texts_for(&out, &extra);

    let data_bytes = match &problem.data_file {
        Some(f) => pisces_core::config::read_input(f)
            .map_err(|e| bad_input(format!("{}: cannot read data file {}: {e}", file.display(), f.display())))?,
        None => Vec::new(),
    };
    // The code a plug-in or program model runs is recorded in the text, hence fingerprinted.
    let code_text = super::code::record(code.as_ref(), &out, args.resume)?;
    let fingerprint = pisces_core::config::fingerprint(&[(fingerprint_text + &code_text).as_bytes(), &data_bytes]);
    let config_text = config_text + &code_text;
    let checkpoint = Checkpointing { dir: out.clone(), fingerprint, resume: args.resume };

    let data_fingerprint = problem.data_file.as_ref().map(|_| output::sha256_hex(&data_bytes));
    let inputs = input_files(&cfg, &problem);
    check_out_dir(&out, args, sampler.as_ref(), &checkpoint, &inputs)?;
    Ok(Prepared {
        problem,
        config: cfg,
        context,
        sampler,
        evidence,
        out,
        config_text,
        checkpoint,
        data_fingerprint,
        inputs,
    })
}

/// What a run reads: the configuration file, the data file, and every string in the
/// configuration that names an existing file (a design matrix, ...); canonical paths.
fn input_files(cfg: &LoadedConfig, problem: &pisces_core::Problem) -> Vec<PathBuf> {
    fn walk(v: &toml::Value, base: &Path, out: &mut Vec<PathBuf>) {
        match v {
            toml::Value::String(s) if base.join(s).is_file() => out.push(base.join(s)),
            toml::Value::Array(a) => a.iter().for_each(|x| walk(x, base, out)),
            toml::Value::Table(t) => t.values().for_each(|x| walk(x, base, out)),
            _ => {}
        }
    }
    let mut files = vec![cfg.file.clone()];
    files.extend(problem.data_file.iter().cloned());
    for v in cfg.table.values() {
        walk(v, &cfg.base_dir, &mut files);
    }
    files.into_iter().filter_map(|p| p.canonicalize().ok()).collect()
}

/// Refuse an `--out` where the run would write over, or `--force` remove, a file it reads,
/// or whose `stages` is a symbolic link (the stage files would be written outside DIR).
fn check_inputs(out: &Path, inputs: &[PathBuf]) -> anyhow::Result<()> {
    let Ok(dir) = out.canonicalize() else { return Ok(()) };
    let stages = dir.join(STAGES);
    if std::fs::symlink_metadata(&stages).is_ok_and(|m| m.file_type().is_symlink()) {
        return Err(bad_input(format!(
            "--out {}: {STAGES} is a symbolic link, which a run never writes through; remove it, or use another --out",
            out.display()
        )));
    }
    for input in inputs {
        let (Some(parent), Some(name)) = (input.parent(), input.file_name().and_then(|n| n.to_str())) else {
            continue;
        };
        let written = if parent == dir {
            run_dir::OWN_FILES.contains(&name) || (name.starts_with('.') && name.ends_with(".tmp"))
        } else {
            parent == stages && (name.starts_with(stages::PREFIX) || name.starts_with('.') || name == CHECKSUMS)
        };
        if written {
            return Err(bad_input(format!(
                "--out {}: the run would write over or remove {}, which it reads; use another --out, or move the file",
                out.display(),
                input.display()
            )));
        }
    }
    Ok(())
}

/// On `--resume`, every stage file the checkpoint counts must be there and match
/// `stages/checksums.sha256`. A run writes a stage's checksum before the checkpoint that
/// counts the stage, so a missing checksum file (or entry) is damage, never an older run.
fn check_stages(out: &Path, steps: usize) -> anyhow::Result<()> {
    let advice = "it cannot be resumed as it was; use --force to start over, or another --out";
    if steps == 0 {
        return Ok(());
    }
    let checksums = stages::checksums_path(out);
    let Some(sums) = stages::read_checksums(out) else {
        return Err(bad_input(format!(
            "--resume: {} is missing (or unreadable), so the {steps} stage file(s) the checkpoint counts cannot be checked; {advice}",
            checksums.display()
        )));
    };
    for i in 0..steps {
        let p = stages::path(out, i);
        let name = stages::file_name(i + 1);
        let bytes = std::fs::read(&p).map_err(|e| {
            bad_input(format!("--resume: {}: {e}; the checkpoint counts {steps} step(s), so {advice}", p.display()))
        })?;
        if sums.get(&name) != Some(&output::sha256_hex(&bytes)) {
            return Err(bad_input(format!(
                "--resume: {} is damaged (it does not match {STAGES}/{CHECKSUMS}); {advice}",
                p.display()
            )));
        }
    }
    Ok(())
}

/// Remove the stage files a run will not write over (all of them on a fresh start, those
/// after step `keep` on a resume) and return the checksums of the ones kept, which
/// [`check_stages`] has checked.
fn clean_stages(out: &Path, keep: usize) -> anyhow::Result<std::collections::BTreeMap<String, String>> {
    let stages = out.join(STAGES);
    let mut sums = if keep > 0 { stages::read_checksums(out).unwrap_or_default() } else { BTreeMap::new() };
    if stages.is_dir() {
        for entry in std::fs::read_dir(&stages).with_context(|| format!("cannot read {}", stages.display()))? {
            let p = entry?.path();
            let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("").to_string();
            let stale = match stages::number(&name) {
                Some(n) => n > keep,
                None => stages::is_temp(&name) || (keep == 0 && name == CHECKSUMS),
            };
            if stale {
                std::fs::remove_file(&p).with_context(|| format!("cannot remove {}", p.display()))?;
            }
        }
    }
    sums.retain(|n, _| stages::number(n).is_some_and(|k| k <= keep));
    Ok(sums)
}

/// Bytes of memory this process may still use: the least of the kernel's `MemAvailable`
/// and the cgroup's limit less its usage; `None` where neither can be read.
fn available_memory() -> Option<u64> {
    let meminfo = std::fs::read_to_string("/proc/meminfo").ok().and_then(|t| {
        t.lines().find_map(|l| {
            let kb = l.strip_prefix("MemAvailable:")?.trim().strip_suffix("kB")?.trim().parse::<u64>().ok()?;
            Some(kb.saturating_mul(1024))
        })
    });
    let read = |f: &str| std::fs::read_to_string(f).ok().and_then(|t| t.trim().parse::<u64>().ok());
    let cgroup = match (read("/sys/fs/cgroup/memory.max"), read("/sys/fs/cgroup/memory.current")) {
        (Some(max), Some(cur)) => Some(max.saturating_sub(cur)),
        _ => None,
    };
    match (meminfo, cgroup) {
        (Some(a), Some(b)) => Some(a.min(b)),
        (a, b) => a.or(b),
    }
}

/// Human-readable bytes (GB are 10⁹ bytes).
fn fmt_bytes(b: f64) -> String {
    match b {
        b if b >= 1e12 => format!("{:.1} TB", b / 1e12),
        b if b >= 1e9 => format!("{:.1} GB", b / 1e9),
        b => format!("{:.0} MB", b / 1e6),
    }
}

/// Refuse a run whose samples cannot fit in memory, before anything is allocated or written.
fn check_memory(file: &Path, sampler: &dyn SamplerConfig, dim: usize) -> anyhow::Result<()> {
    let MemoryEstimate { bytes: need, fields } = sampler.memory_estimate(dim);
    let available = available_memory().map_or(f64::INFINITY, |a| a as f64);
    // Beyond 2^48 bytes no machine can hold it, whatever /proc says.
    if need > available || need > 2f64.powi(48) {
        let avail = if available.is_finite() {
            format!("; about {} is available", fmt_bytes(available))
        } else {
            String::new()
        };
        return Err(bad_input(format!(
            "{}: [sampler]: {fields} needs about {} of memory for {} parameter(s){avail}; make it smaller",
            file.display(),
            fmt_bytes(need),
            dim
        )));
    }
    Ok(())
}

/// Refuse to overwrite an earlier run or an input, and check the checkpoint (and stage
/// files) of one being resumed: the steps it holds, `None` for a fresh start.
fn check_out_dir(
    out: &Path,
    args: &Args,
    sampler: &dyn SamplerConfig,
    cp: &Checkpointing,
    inputs: &[PathBuf],
) -> anyhow::Result<Option<usize>> {
    if let Ok(target) = std::fs::read_link(out)
        && !out.exists()
    {
        return Err(bad_input(format!(
            "--out {}: a symbolic link to {}, which does not exist; remove the link or create its target",
            out.display(),
            target.display()
        )));
    }
    if !out.exists() {
        return Ok(None);
    }
    if !out.is_dir() {
        return Err(bad_input(format!("--out {}: exists and is not a directory", out.display())));
    }
    let checkpoint = out.join(CHECKPOINT_FILE);
    let earlier: Vec<&str> = [CHECKPOINT_FILE, SUMMARY, SAMPLES].into_iter().filter(|f| out.join(f).exists()).collect();
    if args.resume {
        if checkpoint.exists() {
            // Read it now (fingerprint, integrity), before anything in DIR is replaced.
            let steps = sampler.check_checkpoint(cp).map_err(|e| sampler_error(&args.config, e))?;
            if let Some(k) = steps {
                check_inputs(out, inputs)?;
                check_stages(out, k)?;
            }
            return Ok(steps);
        } else if !earlier.is_empty() {
            return Err(bad_input(format!(
                "--resume: {} holds results ({}) but no checkpoint to continue from; use --force to start over, or another --out",
                out.display(),
                earlier.join(", ")
            )));
        }
        check_inputs(out, inputs)?;
        return Ok(None);
    }
    check_inputs(out, inputs)?;
    if earlier.is_empty() {
        return Ok(None);
    }
    if !args.force {
        return Err(bad_input(format!(
            "{} already holds a run ({}); use --resume to continue it, --force to start over, or another --out",
            out.display(),
            earlier.join(", ")
        )));
    }
    Ok(None)
}

/// Remove what an earlier run left (only Pisces's own files).
fn clear_out_dir(out: &Path) -> anyhow::Result<()> {
    for f in run_dir::result_files(out).into_iter().chain(run_dir::checkpoint_files(out)) {
        if f.exists() {
            std::fs::remove_file(&f).with_context(|| format!("cannot remove {}", f.display()))?;
        }
    }
    let stages = out.join(STAGES);
    if stages.is_dir() {
        for entry in std::fs::read_dir(&stages).with_context(|| format!("cannot read {}", stages.display()))? {
            let p = entry?.path();
            let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
            if stages::is_own(name) {
                std::fs::remove_file(&p).with_context(|| format!("cannot remove {}", p.display()))?;
            }
        }
    }
    Ok(())
}

/// While a step makes progress, `timing.json` is rewritten at its first finished evaluation
/// and then at most this often, so that a killed invocation keeps its time to within it (a
/// long exact correction is one step).
const TIMING_EVERY: std::time::Duration = std::time::Duration::from_secs(30);

/// This invocation's wall-clock record, `timing.json`: written after every step, as work is
/// done within one ([`TIMING_EVERY`]), and at the end.
struct TimingRecord {
    path: PathBuf,
    previous: Vec<Invocation>,
    resume: bool,
    started: Instant,
    /// This invocation, but for its `seconds` and `steps_run`.
    this: Invocation,
    steps: Mutex<Vec<StepTime>>,
}

impl TimingRecord {
    fn lock(&self) -> std::sync::MutexGuard<'_, Vec<StepTime>> {
        self.steps.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// The record now, with this invocation's `steps`.
    fn timing(&self, steps: &[StepTime]) -> Timing {
        let now =
            Invocation { seconds: self.started.elapsed().as_secs_f64(), steps_run: steps.len(), ..self.this.clone() };
        Timing::new(&self.previous, now, self.resume, steps.to_vec())
    }

    fn write(&self, timing: &Timing) -> std::io::Result<()> {
        output::write_atomic(&self.path, timing.to_json().as_bytes())
    }

    /// Step `step` (counted from 1) ended after `seconds`.
    fn step_done(&self, step: usize, seconds: f64) -> Result<(), SamplerError> {
        let mut steps = self.lock();
        steps.push(StepTime { step, seconds });
        self.write(&self.timing(&steps))
            .map_err(|source| SamplerError::Io { path: self.path.display().to_string(), source })
    }

    /// Within a step. Best effort: the step's end writes the record again and reports a
    /// failure.
    fn beat(&self) {
        let steps = self.lock();
        let _ = self.write(&self.timing(&steps));
    }

    /// The record at the end, `edit`ed (bridge time, failures) and written.
    fn finish(&self, edit: impl FnOnce(&mut Timing)) -> std::io::Result<()> {
        let steps = self.lock();
        let mut timing = self.timing(&steps);
        edit(&mut timing);
        self.write(&timing)
    }
}

/// The invocations recorded in a run directory's `timing.json` (a record from before
/// invocations were recorded counts as one); none if it is missing or unreadable.
fn previous_invocations(out: &Path) -> Vec<Invocation> {
    Timing::read(out).ok().flatten().map(|t| t.all_invocations()).unwrap_or_default()
}

/// Run the subcommand.
pub fn run(args: Args, backend: &Backend) -> anyhow::Result<()> {
    let started = Instant::now();
    let started_unix =
        std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs_f64()).unwrap_or(0.0);
    #[allow(unused_mut)]
    let mut p = prepare(&args)?;
    let out = &p.out;
    #[allow(unused_mut)]
    let (mut ranks, mut worker_threads) = (1, vec![]);
    #[cfg(feature = "mpi")]
    let mut traffic = None;
    #[cfg(feature = "mpi")]
    if let Some(s) = backend.mpi {
        let attached = recipe(&p.config, &p.context)
            .and_then(|r| Ok(s.attach(&r, &p.context, &mut p.problem.posterior)?))
            .context("cannot start the MPI workers")?;
        (worker_threads, traffic) = (attached.worker_threads, Some(attached.traffic));
        ranks = s.size();
        if ranks > 1 {
            pisces_mpi::explain_termination(&format!(
                "pisces: terminated while running {dir}: an MPI rank died, or the job was cancelled or ran out of time. \
                 Every finished step is in {dir}/{CHECKPOINT_FILE}; continue with `pisces run {config} --out {dir} --resume` \
                 (under any number of ranks, or none).\n",
                dir = out.display(),
                config = args.config.display()
            ));
        }
    }
    #[cfg(not(feature = "mpi"))]
    let _ = backend;

    // Validation passed: from here on the run directory is written, under its lock.
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let _lock = output::lock_dir(out).map_err(|e| match e {
        output::LockError::Held(note) => bad_input(format!(
            "--out {}: another `pisces run` ({}) is writing this run directory; wait for it to finish, or use another --out",
            out.display(),
            if note.is_empty() { "process unknown".to_string() } else { note }
        )),
        output::LockError::Io(e) => anyhow::anyhow!("cannot lock {}: {e}", out.join(LOCK).display()),
    })?;
    // Look again under the lock: another run may have written DIR since `prepare` looked.
    let resume_steps = check_out_dir(out, &args, p.sampler.as_ref(), &p.checkpoint, &p.inputs)?;
    if args.force {
        clear_out_dir(out)?;
    }
    std::fs::create_dir_all(out.join(STAGES))
        .with_context(|| format!("cannot create {}", out.join(STAGES).display()))?;
    let mut sums = clean_stages(out, resume_steps.unwrap_or(0))?;
    // The wall-clock record: earlier invocations of a resumed run are kept, and the record
    // is rewritten after every step and during one, so a killed invocation's time is kept.
    let timing = Arc::new(TimingRecord {
        path: out.join(TIMING),
        // Earlier invocations count where this one continues their work: from the
        // checkpoint, or (one killed in the first step) from the run journal.
        previous: if resume_steps.is_some() || continues_journal(&p.checkpoint) {
            previous_invocations(out)
        } else {
            Vec::new()
        },
        resume: args.resume,
        started,
        this: Invocation {
            started_unix_seconds: started_unix,
            seconds: 0.0,
            threads: rayon::current_num_threads(),
            ranks,
            worker_threads,
            steps_run: 0,
            code_path: p.problem.posterior.likelihood().code_path().map(String::from),
        },
        steps: Mutex::new(Vec::new()),
    });
    let config_path = out.join(CONFIG);
    output::write_atomic(&config_path, p.config_text.as_bytes()).with_context(|| io_context(&config_path))?;

    let beating = timing.clone();
    let progress = StepProgress::new(Mode::detect(args.quiet)).on_work(TIMING_EVERY, move || beating.beat());
    let names = p.problem.posterior.names().to_vec();
    let mut last = Instant::now();
    let mut observer = |step: usize, set: &SampleSet, diag: &StepRecord| -> Result<(), SamplerError> {
        progress.step_done(diag);
        let path = stages::path(out, step);
        let text = output::samples_csv(&names, set);
        output::write_atomic(&path, text.as_bytes())
            .map_err(|source| SamplerError::Io { path: path.display().to_string(), source })?;
        sums.insert(stages::file_name(step + 1), run_dir::sha256_hex(text.as_bytes()));
        stages::write_checksums(out, &sums)
            .map_err(|source| SamplerError::Io { path: stages::checksums_path(out).display().to_string(), source })?;
        timing.step_done(step + 1, last.elapsed().as_secs_f64())?;
        last = Instant::now();
        Ok(())
    };
    let result = p.sampler.run(&p.problem.posterior, Some(&p.checkpoint), &progress, &mut observer);
    progress.flush();
    let result = match result {
        Ok(r) => r,
        Err(e) => {
            // Say why evaluations failed, in the error and in timing.json (best effort: the
            // error is what matters).
            let failures = p.problem.posterior.failures();
            let _ = timing.finish(|t| t.set_failures(&failures));
            let unavailable = matches!(e, SamplerError::Unavailable(_));
            let err = sampler_error(&args.config, e).context(format!(
                "the run in {} did not finish (its checkpoint and stage files are kept)",
                out.display()
            ));
            if unavailable {
                // Nothing about the parameters: say how to go on.
                return Err(anyhow::anyhow!(
                    "{err:#}\nonce the model is reachable again, continue with `pisces run {} --out {} --resume`",
                    args.config.display(),
                    out.display()
                ));
            }
            let Some(first) = &failures.first else { return Err(err) };
            // The reasons after the error's own line, keeping its exit code.
            let msg = format!(
                "{err:#}\n{} of {} likelihood evaluations of this invocation failed; the first: {first}\nfailures by reason:\n{}",
                failures.total(),
                p.problem.posterior.counts().evaluations,
                failures.tally()
            );
            return Err(if super::exit_code(&err) == 2 { bad_input(msg) } else { anyhow::anyhow!(msg) });
        }
    };

    let mut log_evidence = BTreeMap::new();
    if let Some(e) = result.log_evidence {
        log_evidence.insert(result.sampler.clone(), e.into());
    }
    let mut bridge_seconds = None;
    let mut evidence_failures = BTreeMap::new();
    if p.evidence.bridge {
        let t = Instant::now();
        match bridge_sampling(&p.problem.posterior, &result.posterior, p.sampler.seed()) {
            Ok(e) => {
                log_evidence.insert("bridge".to_string(), e.into());
            }
            Err(e) => {
                progress.println(&format!("warning: bridge sampling failed, no `bridge` estimate: {e}"));
                evidence_failures.insert("bridge".to_string(), e.to_string());
            }
        }
        bridge_seconds = Some(t.elapsed().as_secs_f64());
    }
    let mut s = Summary::of(&result, p.sampler.seed(), log_evidence);
    s.data_sha256 = p.data_fingerprint.clone();
    s.evidence_failures = evidence_failures;
    for w in s.warnings() {
        progress.println(&format!("warning: {w}"));
    }
    if let Some(w) = s.evidence_disagreement() {
        progress.println(&format!("warning: {w}"));
    }

    let samples_path = out.join(SAMPLES);
    output::write_atomic(&samples_path, output::samples_csv(&result.names, &result.posterior).as_bytes())
        .with_context(|| io_context(&samples_path))?;
    let failures = p.problem.posterior.failures();
    if let Some(first) = &failures.first {
        progress.println(&format!(
            "warning: {} of {} likelihood evaluations failed; the first: {first}\nfailures by reason (this invocation):\n{}",
            result.counts.failures,
            result.counts.evaluations,
            failures.tally()
        ));
    }
    // A finished run re-summarised by `--resume` ran nothing (no step, so no work for the
    // record's mid-step writes either): its record of what the run cost (and of its last
    // working invocation's steps) stays as it was.
    let resummarised = timing.lock().is_empty() && bridge_seconds.is_none() && !timing.previous.is_empty();
    if !resummarised {
        timing
            .finish(|t| {
                t.bridge_seconds = bridge_seconds;
                t.set_failures(&failures);
                #[cfg(feature = "mpi")]
                {
                    t.mpi = traffic.filter(|_| ranks > 1).map(|t| traffic_report(t.counts()));
                }
            })
            .with_context(|| io_context(&timing.path))?;
    }
    let summary_path = out.join(SUMMARY);
    output::write_atomic(&summary_path, output::json_text(&s).as_bytes()).with_context(|| io_context(&summary_path))?;

    super::print_out(&format!("{}run directory: {}\n", summary::table(&s), out.display()))?;
    Ok(())
}

/// pisces-mpi's counts as the `mpi` record of `timing.json` (which builds without MPI read).
#[cfg(feature = "mpi")]
fn traffic_report(c: pisces_mpi::TrafficCounts) -> crate::run_dir::timing::TrafficReport {
    crate::run_dir::timing::TrafficReport {
        messages_sent: c.messages_sent,
        messages_received: c.messages_received,
        bytes_sent: c.bytes_sent,
        bytes_received: c.bytes_received,
        remote_evaluations: c.remote_evaluations,
        local_evaluations: c.local_evaluations,
        busy_seconds: c.busy_seconds,
        busy_us_per_remote_evaluation: c.busy_us_per_remote_evaluation,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn read(dir: &Path) -> Timing {
        Timing::read(dir).unwrap().unwrap()
    }

    /// A record written within a step holds this invocation's time so far beside the
    /// earlier invocations; a step's end and the run's end add the step.
    #[test]
    fn the_timing_record_keeps_a_step_in_progress() {
        let dir = std::env::temp_dir().join(format!("pisces-timing-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let earlier = Invocation {
            started_unix_seconds: 1.0,
            seconds: 5.0,
            threads: 2,
            ranks: 1,
            worker_threads: vec![],
            steps_run: 3,
            code_path: None,
        };
        let rec = TimingRecord {
            path: dir.join(TIMING),
            previous: vec![earlier],
            resume: true,
            started: Instant::now(),
            this: Invocation {
                started_unix_seconds: 2.0,
                seconds: 0.0,
                threads: 1,
                ranks: 1,
                worker_threads: vec![],
                steps_run: 0,
                code_path: None,
            },
            steps: Mutex::new(Vec::new()),
        };
        std::thread::sleep(std::time::Duration::from_millis(20));
        rec.beat();
        let t = read(&dir);
        let inv = t.invocations.clone().unwrap();
        assert_eq!(inv.len(), 2, "{t:?}");
        let now = inv[1].seconds;
        assert!(now >= 0.02, "{t:?}");
        assert_eq!(inv[1].steps_run, 0, "{t:?}");
        assert!((t.total_seconds - (5.0 + now)).abs() < 1e-9, "{t:?}");

        rec.step_done(4, 0.5).unwrap();
        let t = read(&dir);
        assert_eq!(t.invocations.as_ref().unwrap()[1].steps_run, 1, "{t:?}");
        assert_eq!(t.steps[0].step, 4, "{t:?}");
        rec.finish(|t| t.bridge_seconds = Some(0.25)).unwrap();
        let t = read(&dir);
        let inv = t.invocations.clone().unwrap();
        assert_eq!(inv.len(), 2, "{t:?}");
        assert_eq!(t.bridge_seconds, Some(0.25), "{t:?}");
        assert!(inv[1].seconds >= now, "{t:?}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
