//! `pisces simulate CONFIG.toml --out DIR [--set model.field=value ...] [--code-path PATH]`: run the
//! micro-swimmer model once, at the configuration's values, and write
//!
//! ```text
//! DIR/observations.json          the model outputs as a (noise-free) data set: values, channels
//! DIR/observations.csv           the same, `channel,value` rows (pisces data-set CSV)
//! DIR/observations_by_time.csv   one row per observation time: time, then one column per channel
//! DIR/positions.csv              time,swimmer,point,x,y for every point at every observation time
//! DIR/swimmer.{png,svg}          the swimmers at the final time, tail-end and head-centre paths
//! DIR/flow.{png,svg}             velocity arrows over the pressure at the final time
//! DIR/head_x.{png,svg}           head-centre x against time
//! ```
//!
//! Only the `[model]` table (of `type = "swimmer"`) is used; `[noise]`, `[data]`,
//! `[prior.*]`, `[sampler]` may be present and are ignored.

use super::bad_input;
use super::config::{LoadedConfig, Overrides};
use crate::plot::swimmer::{
    Arrows, Outline, PressureGrid, Scene, grid_points, picture_bounds, write_flow, write_scene, write_series,
};
use anyhow::Context;
use pisces_core::{Dataset, DatasetMeta, ForwardModel, ModelError};
use pisces_models::swimmer::kernel::CodePath;
use pisces_models::swimmer::observe::Trajectory;
use pisces_models::swimmer::{SwimmerConfig, SwimmerModel};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Options of `pisces simulate`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Configuration file (TOML) with a `[model]` table of `type = "swimmer"`.
    pub config: PathBuf,
    /// Output directory (created if missing; files in it are overwritten).
    #[arg(long, short)]
    pub out: PathBuf,
    #[command(flatten)]
    pub overrides: Overrides,
    /// Interval between the frames of positions.csv (default: the observation interval
    /// dt_obs); a whole multiple of dt.
    #[arg(long)]
    pub frame_dt: Option<f64>,
    /// Number of arrows across the flow picture's width.
    #[arg(long, default_value_t = 26)]
    pub arrows: usize,
    /// Do not draw pictures.
    #[arg(long)]
    pub no_plots: bool,
    /// Do not print the summary.
    #[arg(long, short)]
    pub quiet: bool,
    /// The fluid's pair-loop code path: `auto` (the fastest this CPU has), `scalar`,
    /// `avx2` or `avx512`. Every path gives the same bits (docs/performance.md); a path
    /// this CPU lacks is an error (exit code 2). For tests and benchmarks.
    #[arg(long, value_name = "PATH", default_value = "auto", value_parser = ["auto", "scalar", "avx2", "avx512"])]
    pub code_path: String,
}

/// Read the `[model]` table of `file` (after `sets`) as a swimmer configuration.
pub fn load_swimmer_config(file: &Path, sets: &[String]) -> anyhow::Result<SwimmerConfig> {
    let loaded = LoadedConfig::load(file, sets)?;
    let f = file.display();
    let model = match loaded.table.get("model") {
        None => return Err(bad_input(format!("{f}: no [model] table (simulate needs `[model] type = \"swimmer\"`)"))),
        Some(toml::Value::Table(t)) => t.clone(),
        Some(_) => return Err(bad_input(format!("{f}: `model` must be a table ([model])"))),
    };
    let mut model = model;
    match model.remove("type") {
        Some(toml::Value::String(s)) if s == "swimmer" => {}
        Some(toml::Value::String(s)) => {
            return Err(bad_input(format!("{f}: [model] type = \"{s}\": simulate runs only the swimmer model")));
        }
        _ => return Err(bad_input(format!("{f}: [model]: missing `type = \"swimmer\"`"))),
    }
    toml::Value::Table(model).try_into::<SwimmerConfig>().map_err(|e| {
        let msg = e.to_string().lines().map(str::trim).filter(|l| !l.is_empty()).collect::<Vec<_>>().join(" ");
        bad_input(format!("{f}: [model]: {msg}"))
    })
}

/// Steps between trajectory frames: a divisor of `obs_every` (and of `pos_every`) giving
/// frames about every 0.01 time units, at most ~20000 frames in all.
fn trace_every(model: &SwimmerModel, pos_every: usize) -> usize {
    let obs_every = model.steps_per_observation();
    let target = (0.01_f64).max(model.t_final() / 20000.0);
    let mut best = 1;
    for d in 1..=obs_every {
        if obs_every.is_multiple_of(d) && pos_every.is_multiple_of(d) && d as f64 * model.dt() <= target * (1.0 + 1e-9)
        {
            best = d;
        }
    }
    best
}

fn step_of(t: f64, dt: f64) -> usize {
    (t / dt).round() as usize
}

/// Run the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let file = &args.config;
    let cfg = load_swimmer_config(file, &args.overrides.set)?;
    let mut model = SwimmerModel::new(&cfg).map_err(|e| match e {
        ModelError::Config { field, reason } => bad_input(format!("{}: model.{field}: {reason}", file.display())),
        other => bad_input(format!("{}: {other}", file.display())),
    })?;
    let code_path: CodePath = args.code_path.parse().map_err(|e: String| bad_input(format!("--code-path: {e}")))?;
    model.set_code_path(code_path).map_err(|e| match e {
        ModelError::Config { reason, .. } => bad_input(format!("--code-path {code_path}: {reason}")),
        other => bad_input(format!("--code-path {code_path}: {other}")),
    })?;
    let names = model.param_names();
    let params = model.nominal().unwrap_or_default();
    let dt = model.dt();

    let pos_every = match args.frame_dt {
        None => model.steps_per_observation(),
        Some(fd) => {
            let k = (fd / dt).round();
            if !(fd.is_finite() && k >= 1.0 && (k * dt - fd).abs() <= 1e-9 * fd) {
                return Err(bad_input(format!("--frame-dt {fd}: must be a whole multiple of dt = {dt}")));
            }
            k as usize
        }
    };
    let every = trace_every(&model, pos_every);

    let started = std::time::Instant::now();
    let (traj, sim) = model.trajectory(&params, every).map_err(|e| anyhow::anyhow!("the swimmer run failed: {e}"))?;
    let elapsed = started.elapsed();
    let outputs = model.outputs_from(&traj)?;

    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create output directory {}", args.out.display()))?;
    let out = |name: &str| args.out.join(name);
    let mut written: Vec<PathBuf> = Vec::new();

    // Observations: as a data set (JSON and CSV) and as a table by time.
    let layout = ForwardModel::layout(&model);
    let nominal: BTreeMap<String, f64> = names.iter().cloned().zip(params.iter().copied()).collect();
    let meta = DatasetMeta {
        nominal,
        description: format!("noise-free outputs of `pisces simulate {}`", file.display()),
        ..Default::default()
    };
    let ds = Dataset::new(outputs.clone(), layout.channels.clone(), meta)
        .map_err(|e| anyhow::anyhow!("the run produced unusable outputs: {e}"))?;
    for name in ["observations.json", "observations.csv"] {
        write_file(&out(name), ds.text_for(&out(name)).as_bytes())?;
        written.push(out(name));
    }
    let per = layout.len() / model.observations().max(1);
    let mut text = String::from("time");
    for c in &layout.channels[..per] {
        let _ = write!(text, ",{c}");
    }
    text.push('\n');
    for (k, row) in outputs.chunks(per).enumerate() {
        let _ = write!(text, "{}", (k + 1) as f64 * model.dt_obs());
        for v in row {
            let _ = write!(text, ",{v:e}");
        }
        text.push('\n');
    }
    write_file(&out("observations_by_time.csv"), text.as_bytes())?;
    written.push(out("observations_by_time.csv"));

    // Positions at every frame time (multiples of pos_every steps).
    let mut pos = Trajectory::with_capacity(traj.layout, traj.swimmers, traj.len() / (pos_every / every).max(1) + 1);
    for f in 0..traj.len() {
        if step_of(traj.times[f], dt).is_multiple_of(pos_every) {
            let fr = traj.frame(f);
            pos.push(traj.times[f], fr.x, fr.y);
        }
    }
    let mut buf = Vec::new();
    pos.write_csv(&mut buf)?;
    write_file(&out("positions.csv"), &buf)?;
    written.push(out("positions.csv"));

    let last = traj.frame(traj.len() - 1);
    let t_end = traj.times[traj.len() - 1];
    let l = traj.layout;
    let n = l.len();
    let centres: Vec<Vec<(f64, f64)>> = (0..traj.swimmers)
        .map(|i| {
            (0..traj.len())
                .map(|f| {
                    let c = traj.frame(f).head_centre(i);
                    (c[0], c[1])
                })
                .collect()
        })
        .collect();

    if !args.no_plots {
        let scene = Scene {
            time: t_end,
            outlines: (0..traj.swimmers)
                .map(|i| Outline {
                    flagellum: (0..l.n_flagellum).map(|k| (last.x[i * n + k], last.y[i * n + k])).collect(),
                    head: l.head_range().map(|k| (last.x[i * n + k], last.y[i * n + k])).collect(),
                })
                .collect(),
            tail_traces: (0..traj.swimmers)
                .map(|i| {
                    (0..traj.len())
                        .map(|f| {
                            let p = traj.frame(f).tail_end(i);
                            (p[0], p[1])
                        })
                        .collect()
                })
                .collect(),
            head_traces: centres.clone(),
        };
        written.extend(write_scene(&out("swimmer"), &scene)?);

        // Flow and pressure at the final time, from the forces there.
        let bounds = picture_bounds(&scene, 0.25);
        let np = last.x.len();
        let (mut fx, mut fy) = (vec![0.0; np], vec![0.0; np]);
        sim.forces(last.x, last.y, t_end, &mut fx, &mut fy);
        let kernel = sim.kernel();
        let spacing = bounds.size().0 / args.arrows.max(2) as f64;
        let at = grid_points(bounds, spacing);
        let (ax, ay): (Vec<f64>, Vec<f64>) = at.iter().copied().unzip();
        let (mut u, mut v) = (vec![0.0; at.len()], vec![0.0; at.len()]);
        kernel.velocities_at(&ax, &ay, last.x, last.y, &fx, &fy, &mut u, &mut v);
        let arrows = Arrows { at, velocity: u.into_iter().zip(v).collect(), spacing };
        let nx = 150;
        let ny = ((nx as f64) * bounds.size().1 / bounds.size().0).round().max(1.0) as usize;
        let (px, py) = PressureGrid::centres(bounds, nx, ny);
        let mut p = vec![0.0; px.len()];
        kernel.pressure_at(&px, &py, last.x, last.y, &fx, &fy, &mut p);
        let grid = PressureGrid { bounds, nx, ny, values: p };
        written.extend(write_flow(&out("flow"), &scene, &grid, &arrows)?);

        let series: Vec<(String, Vec<(f64, f64)>)> = centres
            .iter()
            .enumerate()
            .map(|(i, c)| (format!("swimmer {}", i + 1), traj.times.iter().zip(c).map(|(&t, p)| (t, p.0)).collect()))
            .collect();
        written.extend(write_series(&out("head_x"), "head-centre x against time", "t", "head-centre x", &series)?);
    }

    if !args.quiet {
        let mut text = String::new();
        let theta: Vec<String> = names.iter().zip(&params).map(|(n, v)| format!("{n} = {v}")).collect();
        let _ = writeln!(
            text,
            "simulated {} swimmer(s), T = {}, dt = {} ({} steps) at {} in {:.2?} (code path {})",
            traj.swimmers,
            model.t_final(),
            dt,
            model.steps(),
            if theta.is_empty() { "the configured values".to_string() } else { theta.join(", ") },
            elapsed,
            model.code_path()
        );
        for (i, c) in centres.iter().enumerate() {
            let (a, b) = (c[0], c[c.len() - 1]);
            let _ = writeln!(text, "  swimmer {}: head centre moved ({:+.4}, {:+.4})", i + 1, b.0 - a.0, b.1 - a.1);
        }
        let _ = writeln!(text, "  {} outputs ({}) ", outputs.len(), layout.distinct().join(", "));
        for w in &written {
            let _ = writeln!(text, "  wrote {}", w.display());
        }
        super::print_out(&text)?;
    }
    Ok(())
}

/// Write one output file: atomically, never through a symbolic link planted at its name.
fn write_file(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    super::output::write_atomic(path, bytes).with_context(|| format!("cannot write {}", path.display()))
}
