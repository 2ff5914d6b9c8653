//! `pisces plot`: pictures and tables of finished (or unfinished) run directories.
//!
//! Pictures (default), for each run directory, in `RUN_DIR/plots/` or `--out`:
//!
//! - `corner.png`, `corner.svg`: the corner plot of the posterior samples (`samples.csv`;
//!   for an unfinished run, the latest `stages/stage_NNN.csv`), see [`crate::plot::corner`];
//!   nominal values come from the data set's metadata (`pisces synth` records them);
//! - `stages.png`, `stages.svg`: per-stage q_j, acceptance rate and ln S_j
//!   (from `summary.json`), see [`crate::plot::stages`];
//! - with `--all-stages`, `corner_stage_NNN.*` for every stage.
//!
//! `--table` prints instead the paper-style table of all given runs: posterior mean and
//! CoV % of every parameter, beside the values a reference file reports
//! (`--reference examples/paper/paper_results.toml`, matched by run directory name), plus
//! log-evidence, correlations, stage and evaluation counts and wall-clock time.

use super::bad_input;
use super::config::LoadedConfig;
use super::output::{self, SAMPLES, SUMMARY};
use crate::plot::corner::{self, CornerData, CornerOptions};
use crate::plot::stages::{self, StagePlot};
use crate::run_dir::stages as run_stages;
use crate::run_dir::summary::{Summary, fmt_g};
use crate::run_dir::timing::Timing;
use anyhow::Context as _;
use pisces_core::{DataConfig, Dataset, NoiseConfig, NoiseParam, NoiseRole};
use pisces_samplers::SampleSet;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Options of `pisces plot`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Run directories written by `pisces run`.
    #[arg(value_name = "RUN_DIR", required = true)]
    pub run_dirs: Vec<PathBuf>,
    /// Where the pictures go [default: RUN_DIR/plots]; with several run directories,
    /// DIR/<run directory name>.
    #[arg(long, short, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Corner plot of stage N (`stages/stage_NNN.csv`) instead of the posterior.
    #[arg(long, value_name = "N")]
    pub stage: Option<usize>,
    /// Also draw a corner plot of every stage (`corner_stage_NNN.png`, `.svg`).
    #[arg(long)]
    pub all_stages: bool,
    /// Histogram bins on the corner plot's diagonal.
    #[arg(long, default_value_t = 30)]
    pub bins: usize,
    /// Print the paper-style table of the runs (mean and CoV % per parameter) instead of
    /// drawing.
    #[arg(long)]
    pub table: bool,
    /// With --table: reported values to print beside ours (TOML: one table per run
    /// directory name, e.g. `[e1_01] alpha = { mean = 1.0035, cov = 0.436 }`).
    #[arg(long, value_name = "FILE")]
    pub reference: Option<PathBuf>,
    /// With --table: write Markdown tables instead of plain text.
    #[arg(long)]
    pub markdown: bool,
}

/// A run directory's contents as far as plotting needs them.
pub struct RunData {
    pub dir: PathBuf,
    pub names: Vec<String>,
    /// The posterior (or latest stage) samples.
    pub samples: SampleSet,
    /// Which file they came from.
    pub samples_file: PathBuf,
    pub summary: Option<Summary>,
    /// Nominal value of each parameter, where the data set records it.
    pub nominal: Vec<Option<f64>>,
    /// The estimated noise parameters of the run's noise model (the other parameters are
    /// the model's).
    pub noise: Vec<NoiseParam>,
    /// `timing.json`, when present (and readable).
    pub timing: Option<Timing>,
}

/// Stage files `stages/stage_NNN.csv` of a run, in stage order.
pub fn stage_files(dir: &Path) -> Vec<PathBuf> {
    run_stages::files(dir)
}

fn read_samples(path: &Path) -> anyhow::Result<(Vec<String>, SampleSet)> {
    output::read_samples_csv(path).map_err(|e| bad_input(e.to_string()))
}

/// What the run's configuration and data set say about its parameters: the nominal value
/// of each (model parameters from `meta.nominal`; a relative noise level s = σ/β is the
/// data's noise level γ; an estimated absolute σ is γ·β of its group), and the noise
/// parameters, as the run's noise model (built from the configuration and data) has them.
pub fn parameter_roles(run_dir: &Path, names: &[String]) -> anyhow::Result<(Vec<Option<f64>>, Vec<NoiseParam>)> {
    let cfg = LoadedConfig::load(&run_dir.join(output::CONFIG), &[])?;
    let Some(data) = cfg.section::<DataConfig>("data")? else {
        return Ok((vec![None; names.len()], Vec::new()));
    };
    let ds = Dataset::read(&cfg.context().resolve(&data.file))?;
    let noise = match cfg.section::<Box<dyn NoiseConfig>>("noise")? {
        Some(n) => n.build(&ds, &cfg.context())?.params().to_vec(),
        None => Vec::new(),
    };
    let gamma = ds.meta.noise_level;
    let nominal = names
        .iter()
        .map(|n| {
            if let Some(v) = ds.meta.nominal.get(n) {
                return Some(*v);
            }
            let p = noise.iter().find(|p| &p.name == n)?;
            match p.role {
                NoiseRole::RelativeSigma => gamma,
                NoiseRole::Sigma => Some(gamma? * ds.meta.beta.get(p.group.as_deref().unwrap_or("all")).copied()?),
                NoiseRole::Other { .. } => None,
            }
        })
        .collect();
    Ok((nominal, noise))
}

/// How a parameter reads in a picture or table: a noise parameter as σ/β (relative) or σ,
/// with its group; `alpha` as α; any other by its name.
pub fn param_label(name: &str, noise: &[NoiseParam]) -> String {
    match noise.iter().find(|p| p.name == name) {
        Some(p) => {
            let sym = match &p.role {
                NoiseRole::RelativeSigma => "σ/β",
                NoiseRole::Sigma => "σ",
                NoiseRole::Other { symbol } => symbol.as_str(),
            };
            match &p.group {
                Some(g) => format!("{sym} ({g})"),
                None => sym.to_string(),
            }
        }
        None if name == "alpha" => "α".to_string(),
        None => name.to_string(),
    }
}

/// Read a run directory: posterior samples (or the latest stage), summary, nominal values.
pub fn load_run(dir: &Path) -> anyhow::Result<RunData> {
    if !dir.is_dir() {
        return Err(bad_input(format!("{}: not a run directory (no such directory)", dir.display())));
    }
    let samples_file = if dir.join(SAMPLES).exists() {
        dir.join(SAMPLES)
    } else {
        stage_files(dir).pop().ok_or_else(|| {
            bad_input(format!("{}: no {SAMPLES} and no stages/stage_NNN.csv: not a run directory", dir.display()))
        })?
    };
    let (names, samples) = read_samples(&samples_file)?;
    let summary = if dir.join(SUMMARY).exists() {
        let text = std::fs::read_to_string(dir.join(SUMMARY))
            .with_context(|| format!("reading {}", dir.join(SUMMARY).display()))?;
        Some(Summary::from_json(&text).map_err(|e| bad_input(format!("{}: {e}", dir.join(SUMMARY).display())))?)
    } else {
        None
    };
    let (nominal, noise) = match parameter_roles(dir, &names) {
        Ok(v) => v,
        Err(e) => {
            super::eprint_line(&format!("note: {}: no nominal values ({})", dir.display(), super::error_text(&e)));
            (vec![None; names.len()], Vec::new())
        }
    };
    let timing = Timing::read(dir).ok().flatten();
    Ok(RunData { dir: dir.to_path_buf(), names, samples, samples_file, summary, nominal, noise, timing })
}

fn run_name(dir: &Path) -> String {
    output::absolute(dir)
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| dir.display().to_string())
}

fn corner_data(run: &RunData, names: &[String], set: &SampleSet, what: &str) -> CornerData {
    CornerData {
        labels: names.iter().map(|n| param_label(n, &run.noise)).collect(),
        samples: set.samples.clone(),
        ln_likelihood: set.ln_likelihood.clone(),
        nominal: if names == run.names.as_slice() { run.nominal.clone() } else { vec![None; names.len()] },
        title: format!("{} — {what}, {} samples", run_name(&run.dir), set.samples.len()),
    }
}

fn draw_run(run: &RunData, out: &Path, args: &Args) -> anyhow::Result<Vec<PathBuf>> {
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let opts = CornerOptions { bins: args.bins.max(1), ..CornerOptions::default() };
    let mut written = Vec::new();
    let stages_list = stage_files(&run.dir);
    let n_stages = stages_list.len();
    match args.stage {
        Some(n) => {
            let f = run_stages::path(&run.dir, n.checked_sub(1).ok_or_else(|| bad_input("--stage counts from 1"))?);
            if !f.exists() {
                return Err(bad_input(format!("--stage {n}: {} does not exist ({n_stages} stages)", f.display())));
            }
            let (names, set) = read_samples(&f)?;
            let data = corner_data(run, &names, &set, &format!("stage {n} of {n_stages}"));
            written.extend(corner::write_corner(&out.join(format!("corner_{}", run_stages::stem(n))), &data, &opts)?);
        }
        None => {
            let what = if run.samples_file.ends_with(SAMPLES) {
                format!("posterior (stage {n_stages})")
            } else {
                format!("unfinished run, latest stage {n_stages}")
            };
            let data = corner_data(run, &run.names, &run.samples, &what);
            written.extend(corner::write_corner(&out.join("corner"), &data, &opts)?);
        }
    }
    if args.all_stages {
        for (i, f) in stages_list.iter().enumerate() {
            let (names, set) = read_samples(f)?;
            let data = corner_data(run, &names, &set, &format!("stage {} of {n_stages}", i + 1));
            written.extend(corner::write_corner(
                &out.join(format!("corner_{}", run_stages::stem(i + 1))),
                &data,
                &opts,
            )?);
        }
    }
    match &run.summary {
        Some(s) => {
            let plot = StagePlot {
                title: format!("{} — {} per-stage diagnostics", run_name(&run.dir), s.sampler),
                series: stages::from_steps(&s.steps),
            };
            if plot.series.is_empty() {
                super::eprint_line(&format!("note: {}: no per-step q, acceptance or ln S to plot", run.dir.display()));
            } else {
                written.extend(stages::write_stages(&out.join("stages"), &plot)?);
            }
        }
        None => super::eprint_line(&format!(
            "note: {}: no {SUMMARY} (unfinished run): no stage diagnostics plot",
            run.dir.display()
        )),
    }
    Ok(written)
}

/// A reported value: mean and CoV in percent.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reported {
    pub mean: f64,
    pub cov: f64,
}

/// One run's reported values.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ReferenceEntry {
    pub label: Option<String>,
    pub note: Option<String>,
    pub values: BTreeMap<String, Reported>,
}

/// Read a reference file: `[NAME]` tables with optional `label`, `note` and
/// `PARAM = { mean = .., cov = .. }` entries.
pub fn read_reference(path: &Path) -> anyhow::Result<BTreeMap<String, ReferenceEntry>> {
    let t = pisces_core::config::read_table(path).map_err(|e| bad_input(e.to_string()))?;
    let mut out = BTreeMap::new();
    for (name, v) in t {
        let tab = v.as_table().ok_or_else(|| bad_input(format!("{}: `{name}` must be a table", path.display())))?;
        let mut e = ReferenceEntry::default();
        for (k, v) in tab {
            match (k.as_str(), v) {
                ("label", toml::Value::String(s)) => e.label = Some(s.clone()),
                ("note", toml::Value::String(s)) => e.note = Some(s.clone()),
                (_, toml::Value::Table(p)) => {
                    let num = |f: &str| {
                        p.get(f)
                            .and_then(|x| x.as_float().or_else(|| x.as_integer().map(|i| i as f64)))
                            .ok_or_else(|| bad_input(format!("{}: `{name}.{k}.{f}` must be a number", path.display())))
                    };
                    e.values.insert(k.clone(), Reported { mean: num("mean")?, cov: num("cov")? });
                }
                _ => {
                    return Err(bad_input(format!(
                        "{}: `{name}.{k}`: expected label = \"..\", note = \"..\" or {k} = {{ mean = .., cov = .. }}",
                        path.display()
                    )));
                }
            }
        }
        out.insert(name, e);
    }
    Ok(out)
}

/// Correlations worth reporting: every noise parameter with every model parameter, and
/// every pair of model parameters.
fn correlations(s: &Summary, noise: &[NoiseParam]) -> Vec<(String, String, Option<f64>)> {
    let is_noise = |name: &str| noise.iter().any(|p| p.name == name);
    let names = &s.correlation.names;
    let mut out = Vec::new();
    for i in 0..names.len() {
        for j in i + 1..names.len() {
            let (a, b) = (&names[i], &names[j]);
            if is_noise(a) && is_noise(b) {
                continue;
            }
            out.push((a.clone(), b.clone(), s.correlation.matrix[i][j]));
        }
    }
    out
}

fn fmt_opt(v: Option<f64>, sig: usize) -> String {
    v.map(|x| fmt_g(x, sig)).unwrap_or_else(|| "-".into())
}

fn fmt_duration(secs: f64) -> String {
    if !secs.is_finite() {
        "-".into()
    } else if secs < 120.0 {
        format!("{secs:.1} s")
    } else if secs < 7200.0 {
        format!("{:.1} min", secs / 60.0)
    } else {
        format!("{:.2} h", secs / 3600.0)
    }
}

struct Row {
    run: String,
    label: String,
    /// The parameter as the table shows it ([`param_label`]).
    param: String,
    nominal: Option<f64>,
    mean: f64,
    sd: f64,
    cov: f64,
    paper: Option<Reported>,
}

struct RunLine {
    run: String,
    label: String,
    log_z: String,
    stages: usize,
    samples: usize,
    evaluations: u64,
    failures: u64,
    wall: String,
    corr: Vec<(String, String, Option<f64>)>,
    note: Option<String>,
}

/// The paper-style table of several runs, as plain text or Markdown.
pub fn table_text(runs: &[RunData], reference: &BTreeMap<String, ReferenceEntry>, markdown: bool) -> String {
    let mut rows = Vec::new();
    let mut lines = Vec::new();
    let names: Vec<String> = runs.iter().map(|r| run_name(&r.dir)).collect();
    for (run, name) in runs.iter().zip(names.iter().cloned()) {
        let r = reference.get(&name);
        let mut label = r.and_then(|r| r.label.clone()).unwrap_or_else(|| name.clone());
        // Runs of one experiment from several places (e.g. two kernels' result folders):
        // tell them apart by the folder that holds each.
        if names.iter().filter(|n| **n == name).count() > 1 {
            let parent = output::absolute(&run.dir)
                .parent()
                .and_then(|p| p.file_name())
                .map(|n| n.to_string_lossy().into_owned());
            if let Some(parent) = parent {
                label = format!("{label} ({parent})");
            }
        }
        let Some(s) = &run.summary else {
            lines.push(RunLine {
                run: name.clone(),
                label,
                log_z: format!("none: unfinished run (no {SUMMARY})"),
                stages: stage_files(&run.dir).len(),
                samples: run.samples.samples.len(),
                evaluations: 0,
                failures: 0,
                wall: "-".into(),
                corr: Vec::new(),
                note: None,
            });
            continue;
        };
        for (k, p) in s.parameters.iter().enumerate() {
            rows.push(Row {
                run: name.clone(),
                label: label.clone(),
                param: param_label(&p.name, &run.noise),
                nominal: run.nominal.get(k).copied().flatten(),
                mean: p.mean,
                sd: p.sd,
                cov: p.cov_percent,
                paper: r.and_then(|r| r.values.get(&p.name).copied()),
            });
        }
        let log_z = s
            .log_evidence
            .iter()
            .map(|(m, e)| {
                // As `pisces run` marks it (e.g. few surviving lineages).
                let mark = if s.evidence_unreliable(m) { "; UNRELIABLE: see the run's warnings" } else { "" };
                format!("{} ± {} ({m}{mark})", fmt_g(e.value, 7), fmt_g(e.std_error, 2))
            })
            .collect::<Vec<_>>()
            .join(", ");
        let wall = run
            .timing
            .as_ref()
            .map(|t| {
                let secs = t.total_seconds;
                // Records with `invocations` add up every invocation of a resumed run; older
                // ones hold only the last invocation.
                match t.invocations.as_ref().map(Vec::len) {
                    Some(n) if n > 1 => format!("{} ({n} invocations)", fmt_duration(secs)),
                    Some(_) => fmt_duration(secs),
                    None if t.resume_option => format!("{} (last invocation)", fmt_duration(secs)),
                    None => fmt_duration(secs),
                }
            })
            .unwrap_or_else(|| "-".into());
        lines.push(RunLine {
            run: name,
            label,
            log_z: if log_z.is_empty() { "none".into() } else { log_z },
            stages: s.n_steps,
            samples: s.n_samples,
            evaluations: s.evaluations.evaluations,
            failures: s.evaluations.failures,
            wall,
            corr: correlations(s, &run.noise)
                .into_iter()
                .map(|(a, b, c)| (param_label(&a, &run.noise), param_label(&b, &run.noise), c))
                .collect(),
            note: r.and_then(|r| r.note.clone()),
        });
    }
    let z = |row: &Row| row.nominal.map(|n| (row.mean - n) / row.sd).filter(|v| v.is_finite());
    let corr_text = |l: &RunLine| {
        l.corr.iter().map(|(a, b, c)| format!("{a}–{b} {}", fmt_opt(*c, 2))).collect::<Vec<_>>().join(", ")
    };
    let mut out = String::new();
    if markdown {
        let _ = writeln!(
            out,
            "| experiment | parameter | nominal | mean | CoV % | paper mean | paper CoV % | (mean − nominal)/sd |"
        );
        let _ = writeln!(out, "|---|---|---:|---:|---:|---:|---:|---:|");
        let mut last = String::new();
        for row in &rows {
            let first = row.run != last;
            last = row.run.clone();
            let _ = writeln!(
                out,
                "| {} | {} | {} | {} | {} | {} | {} | {} |",
                if first { row.label.as_str() } else { "" },
                row.param,
                fmt_opt(row.nominal, 4),
                fmt_g(row.mean, 5),
                fmt_g(row.cov, 3),
                fmt_opt(row.paper.map(|p| p.mean), 5),
                fmt_opt(row.paper.map(|p| p.cov), 4),
                fmt_opt(z(row), 2),
            );
        }
        let _ = writeln!(out);
        let _ = writeln!(
            out,
            "| experiment | log-evidence ± s.e. | correlations | stages | samples/stage | evaluations (failed) | wall clock |"
        );
        let _ = writeln!(out, "|---|---|---|---:|---:|---:|---|");
        for l in &lines {
            let _ = writeln!(
                out,
                "| {} | {} | {} | {} | {} | {} ({}) | {} |",
                l.label,
                l.log_z,
                corr_text(l),
                l.stages,
                l.samples,
                l.evaluations,
                l.failures,
                l.wall
            );
        }
        for l in lines.iter().filter(|l| l.note.is_some()) {
            let _ = writeln!(out, "\n{}: {}", l.label, l.note.as_deref().unwrap_or(""));
        }
        return out;
    }
    let lw = rows
        .iter()
        .map(|r| r.label.chars().count())
        .chain(lines.iter().map(|l| l.label.chars().count()))
        .max()
        .unwrap_or(0)
        .max(10);
    let pw = rows.iter().map(|r| r.param.chars().count()).max().unwrap_or(0).max(9);
    let pad = |s: &str, w: usize| format!("{s}{}", " ".repeat(w.saturating_sub(s.chars().count())));
    let _ = writeln!(
        out,
        "{}  {}  {:>9}  {:>11}  {:>8}  {:>11}  {:>11}  {:>7}",
        pad("experiment", lw),
        pad("parameter", pw),
        "nominal",
        "mean",
        "CoV %",
        "paper mean",
        "paper CoV %",
        "z"
    );
    for l in &lines {
        let mut named = false;
        for row in rows.iter().filter(|r| r.run == l.run) {
            named = true;
            let _ = writeln!(
                out,
                "{}  {}  {:>9}  {:>11}  {:>8}  {:>11}  {:>11}  {:>7}",
                pad(&row.label, lw),
                pad(&row.param, pw),
                fmt_opt(row.nominal, 4),
                fmt_g(row.mean, 5),
                fmt_g(row.cov, 3),
                fmt_opt(row.paper.map(|p| p.mean), 5),
                fmt_opt(row.paper.map(|p| p.cov), 4),
                fmt_opt(z(row), 2),
            );
        }
        let _ = writeln!(
            out,
            "{}  log-evidence {}; {} stages × {} samples, {} evaluations ({} failed), wall {}",
            pad(if named { "" } else { &l.label }, lw),
            l.log_z,
            l.stages,
            l.samples,
            l.evaluations,
            l.failures,
            l.wall
        );
        if !l.corr.is_empty() {
            let _ = writeln!(out, "{}  correlations: {}", pad("", lw), corr_text(l));
        }
        if let Some(n) = &l.note {
            let _ = writeln!(out, "{}  note: {n}", pad("", lw));
        }
    }
    let _ = writeln!(out, "z = (mean − nominal) / sd; CoV % = 100 sd / |mean|");
    out
}

/// Run the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    if args.table {
        let reference = match &args.reference {
            Some(p) => read_reference(p)?,
            None => BTreeMap::new(),
        };
        let mut runs = Vec::new();
        for d in &args.run_dirs {
            match load_run(d) {
                Ok(r) => runs.push(r),
                Err(e) if !d.exists() => {
                    super::eprint_line(&format!("note: skipping {}: {}", d.display(), super::error_text(&e)))
                }
                Err(e) => return Err(e),
            }
        }
        super::print_out(&table_text(&runs, &reference, args.markdown))?;
        return Ok(());
    }
    if args.reference.is_some() || args.markdown {
        return Err(bad_input("--reference and --markdown go with --table"));
    }
    let several = args.run_dirs.len() > 1;
    for d in &args.run_dirs {
        let run = load_run(d)?;
        let out = match &args.out {
            Some(o) if several => o.join(run_name(d)),
            Some(o) => o.clone(),
            None => d.join("plots"),
        };
        for f in draw_run(&run, &out, &args)? {
            super::print_out(&format!("{}\n", f.display()))?;
        }
    }
    Ok(())
}
