//! `pisces synth`: a synthetic data set from a model configuration at its nominal parameters.
//!
//! `D_k = ξ_k + γ β_c ε_k`: ξ the noise-free outputs at the nominal parameters, γ the noise
//! level (`--noise`), β_c the mean absolute noise-free output of the group `c` that output k
//! belongs to (grouping from the configuration's `[noise] groups`, default one group `all`),
//! ε standard normal draws from the stream `pisces_core::rng::stream(seed, 0, 0)`, in output
//! order. The data set records β per group, γ, the seed and the nominal parameters, so that
//! `[noise] type = "relative"` can use β and a reader can tell how the data were made.
//!
//! With any other `[noise]` model (Student-t, counts, AR(1), a covariance file, your own),
//! the data are drawn by that model's own `simulate` around ξ, from the same stream: its
//! relative scales s are γ, its absolute σ are γ·β of their group, and every other noise
//! parameter (ν, φ, a dispersion) is given with `--noise-param NAME=VALUE`; the values used
//! are recorded with the nominal parameters.

use super::bad_input;
use super::config::LoadedConfig;
use anyhow::Context;
use pisces_core::{
    DataConfig, Dataset, DatasetMeta, ForwardModel, ModelConfig, ModelError, NoiseConfig, NoiseRole, Univariate,
};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Options of `pisces synth`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Configuration file (TOML) with a `[model]` table whose model has nominal values;
    /// its `[noise] groups` (if any) decides the channel groups β is computed for.
    pub config: PathBuf,
    /// Relative noise level γ (0.01 is 1%): σ_c = γ β_c. Required but for a `[noise]` model
    /// whose parameters are all given by --noise-param (or that has none, e.g. Poisson).
    #[arg(long, allow_hyphen_values = true)]
    pub noise: Option<f64>,
    /// Seed of the noise (stream (seed, 0, 0)); 0 to 2^63 − 1, as for `run`.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(..=i64::MAX as u64))]
    pub seed: u64,
    /// Output file, `.json` or `.csv` (`-`: JSON on standard output). Default: the
    /// configuration's `[data] file` (resolved relative to the configuration file). An
    /// existing file is refused without --force; a symbolic link, FIFO or device is written
    /// through.
    #[arg(long, short)]
    pub out: Option<PathBuf>,
    /// Overwrite an existing output file.
    #[arg(long)]
    pub force: bool,
    /// The value of a noise parameter of the configuration's `[noise]` model that is not a
    /// scale, e.g. `--noise-param phi=0.7` for AR(1) errors (repeatable; see the module
    /// notes: scales follow --noise).
    #[arg(long = "noise-param", value_name = "NAME=VALUE")]
    pub noise_params: Vec<String>,
    #[command(flatten)]
    pub overrides: super::config::Overrides,
    /// Free-text description stored in the data set (default: names the command).
    #[arg(long)]
    pub description: Option<String>,
    /// Do not print the summary line.
    #[arg(long, short)]
    pub quiet: bool,
}

/// The data set of `config` (after `sets`): its model evaluated at its nominal parameters, with
/// relative noise added. Errors in the input are bad input (exit code 2); a failing model run is a
/// runtime error (exit code 1).
pub fn synthesize(
    config: &Path,
    sets: &[String],
    noise: Option<f64>,
    seed: u64,
    noise_params: &[String],
    description: &str,
) -> anyhow::Result<Dataset> {
    if let Some(noise) = noise.filter(|g| !(g.is_finite() && *g > 0.0)) {
        return Err(bad_input(format!("--noise must be a finite number > 0 (0.01 is 1%), got {noise}")));
    }
    let cfg = LoadedConfig::load(config, sets)?;
    let model_cfg: Box<dyn ModelConfig> = cfg
        .section("model")?
        .ok_or_else(|| bad_input(format!("{}: no [model] table (synth needs a forward model)", config.display())))?;
    // Say what code the configuration runs, as `run` and `sbc` do.
    if let Some(code) = model_cfg.external_code(&cfg.context()) {
        super::eprint_line(&format!("pisces: {}", code.description));
    }
    let noise_cfg: Option<Box<dyn NoiseConfig>> = cfg.section("noise")?;
    let groups = noise_cfg.as_ref().map(|n| n.groups().clone()).unwrap_or_default();

    let model: Box<dyn ForwardModel> = model_cfg.build(&cfg.context()).map_err(|e| match e {
        ModelError::Config { field, reason } => bad_input(format!("{}: `model.{field}`: {reason}", config.display())),
        other => bad_input(format!("{}: [model]: {other}", config.display())),
    })?;
    let names = model.param_names();
    let nominal = model.nominal().ok_or_else(|| {
        bad_input(format!("{}: the model has no nominal parameter values to make data at", config.display()))
    })?;
    if nominal.len() != names.len() {
        return Err(bad_input(format!(
            "{}: the model gives {} nominal values for {} parameters",
            config.display(),
            nominal.len(),
            names.len()
        )));
    }
    let layout = model.layout();
    let clean = model
        .evaluate(&nominal)
        .with_context(|| format!("evaluating the model of {} at its nominal parameters", config.display()))?;
    if clean.len() != layout.len() {
        anyhow::bail!("the model returned {} outputs but its layout has {}", clean.len(), layout.len());
    }
    if let Some(i) = clean.iter().position(|v| !v.is_finite()) {
        anyhow::bail!("noise-free output {} (channel `{}`) is {}", i + 1, layout.channels[i], clean[i]);
    }

    let (group_names, group_of) =
        groups.assign(&layout.channels).map_err(|e| bad_input(format!("{}: {e}", config.display())))?;
    let beta = group_beta(&clean, &group_of, group_names.len());
    for (g, b) in group_names.iter().zip(&beta) {
        if !(b.is_finite() && *b > 0.0) {
            return Err(bad_input(format!(
                "{}: noise group `{g}` has mean absolute output {b}; relative noise needs it > 0",
                config.display()
            )));
        }
    }

    let mut rng = pisces_core::rng::stream(seed, 0, 0);
    let mut meta = DatasetMeta {
        beta: group_names.iter().cloned().zip(beta.iter().copied()).collect(),
        noise_level: noise,
        seed: Some(seed),
        nominal: names.iter().cloned().zip(nominal.iter().copied()).collect::<BTreeMap<_, _>>(),
        description: description.to_string(),
    };
    let gaussian = noise_cfg.as_ref().is_none_or(|n| GAUSSIAN.contains(&n.typetag_name()));
    let values: Vec<f64> = match noise_cfg.as_deref() {
        Some(n) if !gaussian => {
            let template = Dataset::new(clean.clone(), layout.channels.clone(), meta.clone())
                .map_err(|e| anyhow::anyhow!("noise-free outputs: {e}"))?;
            let (values, params) = simulate_with(n, &template, noise, noise_params, &cfg, config, &mut rng)?;
            meta.nominal.extend(params);
            values
        }
        _ => {
            if !noise_params.is_empty() {
                return Err(bad_input(format!(
                    "--noise-param: the [noise] model of {} has no parameters beyond its scale (set by --noise)",
                    config.display()
                )));
            }
            let noise = noise.ok_or_else(|| {
                bad_input(format!("--noise is required: the [noise] model of {} is Gaussian", config.display()))
            })?;
            let std_normal = Univariate::Normal { mean: 0.0, sd: 1.0 };
            clean.iter().zip(&group_of).map(|(xi, &g)| xi + noise * beta[g] * std_normal.sample(&mut rng)).collect()
        }
    };
    if let Some(i) = values.iter().position(|v| !v.is_finite()) {
        return Err(bad_input(format!(
            "{}noisy value {} (channel `{}`) is {}; give a smaller noise level",
            noise.map_or_else(String::new, |g| format!("--noise {g:e}: ")),
            i + 1,
            layout.channels[i],
            values[i]
        )));
    }
    let dataset = Dataset::new(values, layout.channels, meta).map_err(|e| anyhow::anyhow!("synthetic data: {e}"))?;
    Ok(dataset)
}

/// The `[noise]` types whose data `synth` draws as ξ + γβε (its original rule, kept so that
/// committed data sets are remade byte for byte).
const GAUSSIAN: [&str; 3] = ["gaussian_known", "gaussian", "relative"];

/// Data from the configured noise model's own `simulate` around the noise-free outputs
/// (`template`), and the noise parameters it was drawn at (name, value).
fn simulate_with(
    noise_cfg: &dyn NoiseConfig,
    template: &Dataset,
    gamma: Option<f64>,
    given: &[String],
    cfg: &LoadedConfig,
    config: &Path,
    rng: &mut pisces_core::Stream,
) -> anyhow::Result<(Vec<f64>, Vec<(String, f64)>)> {
    let at = |e: &dyn std::fmt::Display| bad_input(format!("{}: {e}", config.display()));
    let model = noise_cfg.build(template, &cfg.context()).map_err(|e| at(&e))?;
    let mut values: BTreeMap<String, f64> = BTreeMap::new();
    for g in given {
        let (k, v) = g.split_once('=').ok_or_else(|| bad_input(format!("--noise-param {g}: write NAME=VALUE")))?;
        let v: f64 = v.trim().parse().map_err(|_| bad_input(format!("--noise-param {g}: `{v}` is not a number")))?;
        values.insert(k.trim().to_string(), v);
    }
    let mut params = Vec::new();
    for p in model.params() {
        let beta = template.meta.beta.get(p.group.as_deref().unwrap_or("all")).copied().unwrap_or(f64::NAN);
        let scale = || {
            gamma.ok_or_else(|| {
                bad_input(format!(
                    "{}: the [noise] model's scale `{}` needs --noise γ (or --noise-param {}=VALUE)",
                    config.display(),
                    p.name,
                    p.name
                ))
            })
        };
        let v = match (values.remove(&p.name), &p.role) {
            (Some(v), _) => v,
            (None, NoiseRole::RelativeSigma) => scale()?,
            (None, NoiseRole::Sigma) => scale()? * beta,
            (None, NoiseRole::Other { .. }) => {
                return Err(bad_input(format!(
                    "{}: the [noise] model's parameter `{}` needs a value: --noise-param {}=VALUE",
                    config.display(),
                    p.name,
                    p.name
                )));
            }
        };
        params.push((p.name.clone(), v));
    }
    if let Some(k) = values.keys().next() {
        let known: Vec<String> = model.param_names();
        return Err(bad_input(format!(
            "--noise-param {k}: the [noise] model of {} has no parameter `{k}` (its parameters: {})",
            config.display(),
            if known.is_empty() { "none".to_string() } else { known.join(", ") }
        )));
    }
    let theta: Vec<f64> = params.iter().map(|p| p.1).collect();
    let data = model.simulate(&template.values, &theta, rng).ok_or_else(|| {
        bad_input(format!(
            "{}: the [noise] model cannot simulate at {} (a parameter outside its range, or a non-finite draw)",
            config.display(),
            params.iter().map(|(n, v)| format!("{n} = {v}")).collect::<Vec<_>>().join(", ")
        ))
    })?;
    Ok((data, params))
}

/// Mean absolute value of the outputs in each group.
fn group_beta(clean: &[f64], group_of: &[usize], n_groups: usize) -> Vec<f64> {
    let mut sum = vec![0.0; n_groups];
    let mut count = vec![0usize; n_groups];
    for (v, &g) in clean.iter().zip(group_of) {
        sum[g] += v.abs();
        count[g] += 1;
    }
    sum.iter().zip(&count).map(|(s, &n)| if n == 0 { f64::NAN } else { s / n as f64 }).collect()
}

/// The `[data] file` of a configuration, resolved as `pisces run` resolves it.
fn data_file_of(config: &Path, sets: &[String]) -> anyhow::Result<PathBuf> {
    let cfg = LoadedConfig::load(config, sets)?;
    let data: DataConfig = cfg.section("data")?.ok_or_else(|| {
        bad_input(format!("{}: no --out given and no [data] file in the configuration", config.display()))
    })?;
    Ok(cfg.context().resolve(&data.file))
}

/// Run the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let out = match &args.out {
        Some(p) => p.clone(),
        None => data_file_of(&args.config, &args.overrides.set)?,
    };
    let description = args.description.clone().unwrap_or_else(|| {
        let mut d = format!("pisces synth {}", args.config.display());
        if let Some(g) = args.noise {
            d.push_str(&format!(" --noise {g}"));
        }
        d.push_str(&format!(" --seed {}", args.seed));
        for s in &args.overrides.set {
            d.push_str(&format!(" --set {s}"));
        }
        for p in &args.noise_params {
            d.push_str(&format!(" --noise-param {p}"));
        }
        d
    });
    let stdout = out.as_os_str() == "-";
    if !args.force && !stdout && std::fs::metadata(&out).is_ok_and(|m| m.is_file()) {
        return Err(bad_input(format!(
            "{} exists{}; use --force to overwrite it, or --out to write elsewhere",
            out.display(),
            if args.out.is_none() {
                format!(" (the `[data] file` of {})", args.config.display())
            } else {
                String::new()
            }
        )));
    }
    let dataset =
        synthesize(&args.config, &args.overrides.set, args.noise, args.seed, &args.noise_params, &description)?;
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty() && !stdout) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let text = dataset.text_for(&out);
    super::output::write_named(&out, text.as_bytes())
        .with_context(|| format!("cannot write {}", super::output::named(&out)))?;
    if !args.quiet {
        let beta: Vec<String> = dataset.meta.beta.iter().map(|(g, b)| format!("β_{g} = {b:.6}")).collect();
        let nominal: Vec<String> = dataset.meta.nominal.iter().map(|(n, v)| format!("{n} = {v}")).collect();
        super::eprint_line(&format!(
            "wrote {} ({} values; nominal {}; {}; noise {}, seed {})",
            super::output::named(&out),
            dataset.len(),
            nominal.join(", "),
            beta.join(", "),
            args.noise.map_or_else(|| "no level".to_string(), noise_text),
            args.seed
        ));
    }
    Ok(())
}

/// The noise level as a percentage, or as γ where the percentage would overflow.
fn noise_text(noise: f64) -> String {
    let pct = noise * 100.0;
    if pct.is_finite() { format!("{}%", super::output::fmt_f64(pct)) } else { format!("γ = {noise:e}") }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_text_never_prints_inf() {
        assert_eq!(noise_text(0.05), "5%");
        assert_eq!(noise_text(1e308), "γ = 1e308");
        assert_eq!(noise_text(1e300), "1e302%");
    }

    #[test]
    fn beta_is_mean_absolute_value_per_group() {
        let b = group_beta(&[1.0, -2.0, 3.0, -4.0], &[0, 1, 0, 1], 2);
        assert_eq!(b, vec![2.0, 3.0]);
    }
}
