//! `pisces sbc`: simulation-based calibration of the configured sampler on the configured
//! problem ([`pisces_harness::sbc`]), with a directory of results that `--resume` continues.
//!
//! ```text
//! DIR/config.toml              effective configuration (as `pisces run` writes it)
//! DIR/sbc.json                 what identifies the SBC: fingerprint, seed, L, parameters
//! DIR/replicates/rep_NNNNNN.json  one finished replicate (truth, ranks, evaluations)
//! DIR/partial/rep_NNNNNN/      the sampler's checkpoint of a replicate under way
//! DIR/ranks.csv                ranks per replicate and parameter
//! DIR/calibration.json         histograms, chi-square p-values, coverages
//! DIR/rank_histograms.{png,svg}
//! DIR/timing.json              wall-clock times of every invocation (not reproducible)
//! ```

use super::bad_input;
use super::config::{LoadedConfig, Overrides};
use super::output::{self, LOCK};
use crate::run_dir::sbc::{
    self as dir, CALIBRATION, CalibrationFile, HISTOGRAMS, MANIFEST, MANIFEST_FORMAT, Manifest, PARTIAL, RANKS,
    REPLICATE_FORMAT_UNCHECKED, REPLICATES, ReplicateError, ReplicateFile,
};
use crate::run_dir::timing::{SbcInvocation, SbcTiming};
use anyhow::Context as _;
use pisces_harness::sbc::{self as engine, Replicate, Sbc, SbcError, SbcOptions, Simulator, Workspace};
use pisces_samplers::SamplerConfig;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Instant;

/// Options of `pisces sbc`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The configuration (TOML): [model] + [noise] + [data] (the data set is the template of
    /// the synthetic ones: channels, and β for relative noise), one [prior.NAME] per
    /// parameter, [sampler] (the sampler checked, with all its options).
    #[arg(value_name = "CONFIG.toml")]
    pub config: PathBuf,
    /// Number of replicates R (at least 1): each draws θ from the prior, makes data at θ and
    /// samples the posterior.
    #[arg(long, short = 'r', value_name = "R", value_parser = clap::value_parser!(u64).range(1..=10_000_000))]
    pub replicates: u64,
    /// Directory of the results [default: runs/sbc_<config file stem>].
    #[arg(long, short, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Seed of the replicates' random streams [default: the configuration's `sampler.seed`];
    /// 0 to 2^63 − 1.
    #[arg(long, value_name = "S", value_parser = clap::value_parser!(u64).range(..=i64::MAX as u64))]
    pub seed: Option<u64>,
    /// L: the truth is ranked among L posterior draws, evenly spaced through the sampler's
    /// samples, so ranks are 0..=L; at most the distinct samples a run gives.
    #[arg(long, value_name = "L", default_value_t = 99)]
    pub draws: usize,
    /// Rank bins B of the histograms and the chi-square test; must divide L + 1 [default:
    /// the largest divisor of L + 1 that is at most 20 and at most R/10].
    #[arg(long, value_name = "B")]
    pub bins: Option<usize>,
    #[command(flatten)]
    pub overrides: Overrides,
    /// Continue the SBC in DIR: finished replicates are kept, an interrupted one continues
    /// from its checkpoint, a larger --replicates adds replicates. The same configuration,
    /// data, seed and L are required; the results are identical to an uninterrupted run.
    #[arg(long)]
    pub resume: bool,
    /// Show no progress (only the table on stdout and errors on stderr).
    #[arg(long, short)]
    pub quiet: bool,
}

/// Everything checked before DIR is touched.
struct Prepared {
    sampler: Box<dyn SamplerConfig>,
    simulator: Simulator,
    options: SbcOptions,
    bins: usize,
    out: PathBuf,
    config_text: String,
    manifest: Manifest,
    inputs: Vec<PathBuf>,
}

fn invalid(file: &Path, e: SbcError) -> anyhow::Error {
    match e {
        SbcError::Invalid(m) => bad_input(format!("{}: {m}", file.display())),
        other => anyhow::Error::new(other),
    }
}

fn prepare(args: &Args) -> anyhow::Result<Prepared> {
    let mut cfg = LoadedConfig::load(&args.config, &args.overrides.set)?;
    let file = cfg.file.clone();
    if let Some(toml::Value::Table(t)) = cfg.table.get_mut("sampler") {
        t.entry("type").or_insert_with(|| toml::Value::String("tmcmc".into()));
    }
    let sampler: Box<dyn SamplerConfig> = cfg.section("sampler")?.unwrap_or_default();
    sampler.validate().map_err(|e| bad_input(format!("{}: [sampler]: {e}", file.display())))?;
    // Every table checked with the messages of `pisces run`, then the generative model.
    let code = super::code::announce(&cfg, &cfg.context())?;
    let problem = cfg.build_problem()?;
    let simulator = Simulator::from_config(&cfg.problem_config()?, &cfg.context()).map_err(|e| invalid(&file, e))?;
    let seed = args.seed.unwrap_or_else(|| sampler.seed());
    let options = SbcOptions { seed, draws: args.draws };
    Sbc::new(&simulator, &sampler, options).map_err(|e| match e {
        SbcError::Invalid(m) => bad_input(format!("{}: --draws: {m}", file.display())),
        other => anyhow::Error::new(other),
    })?;
    simulator
        .check_prior(&mut pisces_core::rng::stream(seed, pisces_core::rng::PRIOR_CHECK_STAGE, 0), 1000)
        .map_err(|e| invalid(&file, e))?;
    let bins = args.bins.unwrap_or_else(|| engine::default_bins(args.replicates as usize, args.draws));
    engine::check_bins(bins, args.draws).map_err(|e| bad_input(format!("--bins: {e}")))?;

    let out = match &args.out {
        Some(o) => o.clone(),
        None => {
            let stem = file.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "run".into());
            PathBuf::from("runs").join(format!("sbc_{stem}"))
        }
    };
    let sampler_value = toml::Value::try_from(&sampler).context("cannot write the [sampler] table")?;
    cfg.table.remove("sampler");
    let (config_text, fingerprint_text) = cfg.texts_for(&out, &[("sampler", sampler_value)]);
    let data_bytes = match &problem.data_file {
        Some(f) => pisces_core::config::read_input(f)
            .map_err(|e| bad_input(format!("{}: cannot read data file {}: {e}", file.display(), f.display())))?,
        None => Vec::new(),
    };
    let settings = format!("sbc seed={seed} draws={}", args.draws);
    // The code a plug-in or program model runs is recorded in the text, hence fingerprinted.
    let code_text = super::code::record(code.as_ref(), &out, args.resume)?;
    let fingerprint_text = fingerprint_text + &code_text;
    let fingerprint =
        pisces_core::config::fingerprint(&[fingerprint_text.as_bytes(), &data_bytes, settings.as_bytes()]);
    let config_text = config_text + &code_text;
    let manifest = Manifest {
        format: MANIFEST_FORMAT.into(),
        fingerprint,
        sampler: sampler.name().into(),
        seed,
        draws: args.draws,
        parameters: simulator.names().to_vec(),
    };
    let inputs = [Some(file.clone()), problem.data_file.clone()]
        .into_iter()
        .flatten()
        .filter_map(|p| p.canonicalize().ok())
        .collect();
    Ok(Prepared { sampler, simulator, options, bins, out, config_text, manifest, inputs })
}

/// Refuse a DIR that holds something else, or another SBC (unless resuming the same one).
fn check_out_dir(args: &Args, p: &Prepared) -> anyhow::Result<()> {
    let out = &p.out;
    if !out.exists() {
        return Ok(());
    }
    if !out.is_dir() {
        return Err(bad_input(format!("--out {}: exists and is not a directory", out.display())));
    }
    let manifest_path = out.join(MANIFEST);
    if !manifest_path.exists() {
        let other: Vec<&str> = [
            crate::run_dir::SUMMARY,
            crate::run_dir::CHECKPOINT_FILE,
            crate::run_dir::SAMPLES,
            REPLICATES,
            CALIBRATION,
        ]
        .into_iter()
        .filter(|f| out.join(f).exists())
        .collect();
        if !other.is_empty() {
            return Err(bad_input(format!(
                "--out {}: holds {} but no {MANIFEST}: not an SBC directory; use another --out",
                out.display(),
                other.join(", ")
            )));
        }
        return Ok(());
    }
    if !args.resume {
        return Err(bad_input(format!(
            "--out {} already holds an SBC; use --resume to continue it (or to add replicates), or another --out",
            out.display()
        )));
    }
    let text = std::fs::read_to_string(&manifest_path)
        .map_err(|e| bad_input(format!("--resume: cannot read {}: {e}", manifest_path.display())))?;
    let old: Manifest = serde_json::from_str(&text)
        .map_err(|e| bad_input(format!("--resume: {} is damaged ({e}); use another --out", manifest_path.display())))?;
    if old != p.manifest {
        return Err(bad_input(format!(
            "--resume: the SBC in {} was made with another configuration, data, sampler, seed or --draws; use another --out",
            out.display()
        )));
    }
    // An input inside DIR under a name the SBC writes would be replaced.
    for name in dir::OWN_FILES {
        if let Ok(c) = out.join(name).canonicalize()
            && p.inputs.contains(&c)
        {
            return Err(bad_input(format!(
                "--out {}: the SBC would write over {}, which it reads",
                out.display(),
                c.display()
            )));
        }
    }
    Ok(())
}

/// The finished replicates among 0..r in DIR, and how many are unchecked files of format 1;
/// a file that cannot be used is bad input saying what to do.
fn load_finished(out: &Path, r: u64, fingerprint: &str) -> anyhow::Result<(BTreeMap<u64, Replicate>, usize)> {
    dir::read_finished(out, r, fingerprint).map_err(|e| match e {
        ReplicateError::Link { .. } => bad_input(format!("--out {e}; remove it, or use another --out")),
        ReplicateError::Io { .. } => anyhow::Error::new(e),
        _ => bad_input(format!("--resume: {e}; delete it to run that replicate again")),
    })
}

/// Progress lines on stderr: at most one a second (and the last), with an estimate of the
/// time left.
struct Reporter<'a> {
    quiet: bool,
    total: usize,
    started: Instant,
    started_unix: f64,
    out: &'a Path,
    previous: Vec<SbcInvocation>,
    state: Mutex<(usize, Option<Instant>)>,
}

impl Reporter<'_> {
    fn line(&self, text: &str) {
        if !self.quiet {
            super::eprint_line(text);
        }
    }

    /// This invocation so far.
    fn invocation(&self, replicates_run: usize) -> SbcInvocation {
        SbcInvocation {
            started_unix_seconds: Some(self.started_unix),
            seconds: self.started.elapsed().as_secs_f64(),
            threads: rayon::current_num_threads(),
            replicates_run,
        }
    }

    /// A replicate finished: record the time, and print a line (at most one a second).
    fn finished(&self, rep: &Replicate) -> Result<(), String> {
        if let Some(reason) = &rep.failure {
            self.line(&format!("warning: replicate {}: the sampler failed: {reason}", rep.index));
        }
        let mut st = self.state.lock().unwrap_or_else(|p| p.into_inner());
        st.0 += 1;
        let done = st.0;
        SbcTiming::new(&self.previous, self.invocation(done)).write(self.out).map_err(|e| e.to_string())?;
        let now = Instant::now();
        if done < self.total && st.1.is_some_and(|t| now.duration_since(t).as_secs_f64() < 1.0) {
            return Ok(());
        }
        st.1 = Some(now);
        let elapsed = self.started.elapsed().as_secs_f64();
        let left = elapsed / done as f64 * (self.total - done) as f64;
        self.line(&format!(
            "replicate {} done ({done}/{}): {} evaluations; elapsed {}, about {} left",
            rep.index,
            self.total,
            rep.evaluations.evaluations,
            fmt_secs(elapsed),
            fmt_secs(left)
        ));
        Ok(())
    }
}

fn fmt_secs(s: f64) -> String {
    if s < 120.0 { format!("{s:.0} s") } else { format!("{:.1} min", s / 60.0) }
}

/// Run the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let started = Instant::now();
    let started_unix =
        std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs_f64()).unwrap_or(0.0);
    let p = prepare(&args)?;
    check_out_dir(&args, &p)?;
    let out = &p.out;
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let _lock = output::lock_dir(out).map_err(|e| match e {
        output::LockError::Held(note) => bad_input(format!(
            "--out {}: another pisces process ({}) is writing this directory; wait for it to finish, or use another --out",
            out.display(),
            if note.is_empty() { "process unknown".to_string() } else { note }
        )),
        output::LockError::Io(e) => anyhow::anyhow!("cannot lock {}: {e}", out.join(LOCK).display()),
    })?;
    check_out_dir(&args, &p)?;
    let resuming = args.resume && out.join(MANIFEST).exists();
    if args.resume && !resuming && !args.quiet {
        super::eprint_line(&format!("no SBC in {}; starting a fresh one", out.display()));
    }
    for dir in [REPLICATES, PARTIAL] {
        std::fs::create_dir_all(out.join(dir)).with_context(|| format!("cannot create {}", out.join(dir).display()))?;
    }
    let config_path = out.join(super::output::CONFIG);
    if !p.inputs.contains(&config_path.canonicalize().unwrap_or_default()) {
        output::write_atomic(&config_path, p.config_text.as_bytes())
            .with_context(|| format!("cannot write {}", config_path.display()))?;
    }
    let manifest_path = out.join(MANIFEST);
    output::write_atomic(&manifest_path, output::json_text(&p.manifest).as_bytes())
        .with_context(|| format!("cannot write {}", manifest_path.display()))?;

    let r = args.replicates;
    let (mut finished, unchecked) = load_finished(out, r, &p.manifest.fingerprint)?;
    if unchecked > 0 && !args.quiet {
        super::eprint_line(&format!(
            "warning: {unchecked} replicate file(s) in {} are of format {REPLICATE_FORMAT_UNCHECKED} (no checksum) and are used unchecked",
            out.join(REPLICATES).display()
        ));
    }
    let workspace = Workspace { dir: out.join(PARTIAL), fingerprint: p.manifest.fingerprint.clone() };
    for i in finished.keys() {
        let stale = workspace.replicate_dir(*i);
        if stale.exists() {
            std::fs::remove_dir_all(&stale).with_context(|| format!("cannot remove {}", stale.display()))?;
        }
    }
    let todo: Vec<u64> = (0..r).filter(|i| !finished.contains_key(i)).collect();
    let reporter = Reporter {
        quiet: args.quiet,
        total: todo.len(),
        started,
        started_unix,
        out,
        // An unreadable record loses only the earlier invocations' times.
        previous: if resuming {
            SbcTiming::read(out).ok().flatten().map_or_else(Vec::new, |t| t.invocations)
        } else {
            Vec::new()
        },
        state: Mutex::new((0, None)),
    };
    reporter.line(&format!(
        "sbc: {r} replicates ({} done before), sampler {}, {} thread(s); results in {}",
        finished.len(),
        p.manifest.sampler,
        rayon::current_num_threads(),
        out.display()
    ));
    let sbc = Sbc::new(&p.simulator, &p.sampler, p.options).map_err(|e| invalid(&args.config, e))?;
    let fingerprint = p.manifest.fingerprint.clone();
    let save = |rep: &Replicate| -> Result<(), String> {
        let path = dir::replicate_file(out, rep.index);
        output::write_atomic(&path, ReplicateFile::new(&fingerprint, rep).to_json().as_bytes())
            .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
        reporter.finished(rep)
    };
    let new = sbc.run(&todo, Some(&workspace), &save).map_err(|e| match e {
        SbcError::Invalid(m) => bad_input(format!("{}: {m}", args.config.display())),
        other => anyhow::Error::new(other).context(format!(
            "the SBC in {} did not finish (finished replicates are kept; --resume continues)",
            out.display()
        )),
    })?;
    let run_count = new.len();
    finished.extend(new.into_iter().map(|rep| (rep.index, rep)));
    let all: Vec<Replicate> = finished.into_values().collect();

    let names = p.simulator.names();
    let calibration = engine::calibrate(names, &all, p.options.draws, p.bins).map_err(|e| bad_input(e.to_string()))?;
    let file = CalibrationFile::new(&p.manifest.sampler, p.options.seed, r, &calibration, &all);
    let ranks_path = out.join(RANKS);
    output::write_atomic(&ranks_path, dir::ranks_csv(names, &all)?.as_bytes())
        .with_context(|| format!("cannot write {}", ranks_path.display()))?;
    let cal_path = out.join(CALIBRATION);
    output::write_atomic(&cal_path, output::json_text(&file).as_bytes())
        .with_context(|| format!("cannot write {}", cal_path.display()))?;
    let stem = out.join(HISTOGRAMS);
    let title = format!("SBC rank histograms: {} on {}", p.manifest.sampler, file_name(&args.config));
    if calibration.replicates > 0 {
        let noise = p.simulator.noise_params().to_vec();
        crate::plot::ranks::write_ranks(&stem, &calibration, &title, &|n| super::plot::param_label(n, &noise))?;
    }
    SbcTiming::new(&reporter.previous, reporter.invocation(run_count)).write(out)?;
    super::print_out(&table(&file, &args.config, out))?;
    Ok(())
}

fn file_name(p: &Path) -> String {
    p.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| p.display().to_string())
}

/// The table on stdout.
fn table(f: &CalibrationFile, config: &Path, out: &Path) -> String {
    use std::fmt::Write as _;
    let c = f.calibration;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "SBC of {} with {}: {} replicates ranked ({} asked for), L = {} draws, {} bins, seed {}",
        config.display(),
        f.sampler,
        c.replicates,
        f.replicates_requested,
        c.draws,
        c.bins,
        f.seed
    );
    let _ = writeln!(
        s,
        "{:<14} {:>9} {:>4} {:>9} {:>16} {:>16} {:>9}  rank histogram",
        "parameter",
        "chi²",
        "dof",
        "p-value",
        format!("50% cover ±{:.3}", c.coverage_50_se),
        format!("90% cover ±{:.3}", c.coverage_90_se),
        "mean rank"
    );
    for p in &c.parameters {
        let chi = p.chi_square.map_or("-".to_string(), |x| format!("{x:.2}"));
        let pv = p.p_value.map_or("-".to_string(), crate::plot::ranks::fmt_p);
        let _ = writeln!(
            s,
            "{:<14} {:>9} {:>4} {:>9} {:>16.3} {:>16.3} {:>9.3}  {}",
            p.name,
            chi,
            p.dof,
            pv,
            p.coverage_50,
            p.coverage_90,
            p.mean_rank,
            spark(&p.histogram)
        );
    }
    if c.bins < 2 {
        let _ = writeln!(s, "no uniformity test: one bin (give more replicates, or --bins)");
    }
    let _ = writeln!(
        s,
        "failed replicates: {}{}; prior redraws: {}; likelihood evaluations: {} ({} failed)",
        f.failed.len(),
        if f.failed.is_empty() {
            String::new()
        } else {
            format!(
                " ({}; left out of the ranks, which may bias them)",
                f.failed.iter().map(|x| x.replicate.to_string()).collect::<Vec<_>>().join(", ")
            )
        },
        f.redraws,
        f.evaluations.evaluations,
        f.evaluations.failures
    );
    let _ = writeln!(s, "results: {}", out.display());
    s
}

/// A histogram as a line of block characters.
fn spark(h: &[u64]) -> String {
    const BLOCKS: [char; 8] = ['▁', '▂', '▃', '▄', '▅', '▆', '▇', '█'];
    let max = h.iter().copied().max().unwrap_or(0).max(1) as f64;
    h.iter().map(|&v| BLOCKS[((v as f64 / max) * 7.0).round() as usize]).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spark_scales_to_the_largest_bin() {
        assert_eq!(spark(&[0, 5, 10]), "▁▅█");
        assert_eq!(spark(&[0, 0]), "▁▁");
    }
}
