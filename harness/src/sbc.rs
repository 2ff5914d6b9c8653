//! Simulation-based calibration (SBC; Talts et al. 2018, arXiv:1804.06788).
//!
//! Replicate r draws θ_r from the prior (model and noise parameters), data D_r from the
//! forward model and the noise model at θ_r, runs a sampler on p(θ | D_r), and ranks each
//! coordinate of θ_r among L posterior draws (the number of draws below it, 0..=L). If the
//! sampler draws from the exact posterior, every parameter's ranks are uniform on 0..=L;
//! [`calibrate`] bins them, tests uniformity by a chi-square test, and reports how often
//! θ_r lies in the central 50 % and 90 % posterior intervals.
//!
//! Random streams: replicate r's θ and noise come from `stream(seed, r, 0)` (θ redrawn where
//! the model fails or the noise is degenerate), and its sampler runs with the seed
//! [`sampler_seed`]`(seed, r)`. Replicates are independent, so they run in parallel and
//! their results do not depend on the thread count or on which of them ran before.

use pisces_core::rng::stream;
use pisces_core::{
    BuildContext, DataLikelihood, Dataset, DatasetMeta, EvalCounts, ForwardModel, ModelError, NoiseConfig, NoiseModel,
    OutputLayout, Posterior, Prior, PriorTable, ProblemConfig, Stream,
};
use pisces_samplers::driver::{self, Checkpointing};
use pisces_samplers::{RunResult, SamplerConfig, SamplerError, Silent};
use rand::Rng as _;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Prior draws tried per replicate before the model is declared unusable: a θ where the
/// model fails (or the noise σ is not > 0) is redrawn, which samples the prior restricted
/// to where the likelihood exists, as the posterior does.
pub const MAX_DRAWS: u32 = 100;

/// Why SBC could not run.
#[derive(Debug, thiserror::Error)]
pub enum SbcError {
    /// The problem or the options cannot be calibrated (the message says which part).
    #[error("{0}")]
    Invalid(String),
    /// Replicate `replicate` found no prior draw the model could run.
    #[error("replicate {replicate}: no usable prior draw in {MAX_DRAWS} tries; the last failure: {reason}")]
    Simulation { replicate: u64, reason: String },
    /// The sampler could not be run at all (options, checkpoint, files), as opposed to a
    /// replicate it failed on, which is recorded in [`Replicate::failure`].
    #[error("replicate {replicate}: {source}")]
    Sampler { replicate: u64, source: SamplerError },
    /// The caller's handler of a finished replicate failed (e.g. writing its file).
    #[error("replicate {replicate}: {reason}")]
    Report { replicate: u64, reason: String },
}

/// The generative model of a problem: prior, forward model and noise model, with the
/// configured data set as the template of every synthetic one (its channels, and the β
/// that relative noise scales by).
#[derive(Debug)]
pub struct Simulator {
    model: Arc<dyn ForwardModel>,
    noise: Arc<dyn NoiseModel>,
    /// The noise model of the posteriors: `noise` unless [`Simulator::fit_with`] changed it.
    fit_noise: Arc<dyn NoiseModel>,
    prior: Arc<dyn Prior>,
    template: Dataset,
    data_file: PathBuf,
    names: Vec<String>,
    n_model: usize,
}

/// A shared forward model: every replicate's posterior uses the one built model.
#[derive(Debug)]
struct Shared(Arc<dyn ForwardModel>);

impl ForwardModel for Shared {
    fn param_names(&self) -> Vec<String> {
        self.0.param_names()
    }
    fn layout(&self) -> OutputLayout {
        self.0.layout()
    }
    fn evaluate(&self, params: &[f64]) -> Result<Vec<f64>, ModelError> {
        self.0.evaluate(params)
    }
    fn nominal(&self) -> Option<Vec<f64>> {
        self.0.nominal()
    }
}

/// One simulated replicate: the truth and the data made at it.
#[derive(Debug, Clone)]
pub struct Draw {
    /// θ, model parameters then noise parameters.
    pub theta: Vec<f64>,
    /// D ~ p(D | θ).
    pub data: Dataset,
    /// Prior draws rejected before this one (model failed, degenerate noise).
    pub redraws: u32,
}

impl Simulator {
    /// The estimated noise parameters (their roles, for labels).
    pub fn noise_params(&self) -> &[pisces_core::NoiseParam] {
        self.noise.params()
    }

    /// Tie the pieces together; `template` (read from `data_file`) must fit the model.
    pub fn new(
        model: Box<dyn ForwardModel>,
        noise: &dyn NoiseConfig,
        template: Dataset,
        data_file: &Path,
        priors: &BTreeMap<String, PriorTable>,
        ctx: &BuildContext,
    ) -> Result<Self, SbcError> {
        let invalid = |e: pisces_core::Error| SbcError::Invalid(e.to_string());
        template.check_layout(&model.layout(), data_file).map_err(invalid)?;
        let noise: Arc<dyn NoiseModel> = Arc::from(noise.build(&template, ctx).map_err(invalid)?);
        noise.check_data(&template.values).map_err(|reason| invalid(pisces_core::Error::data(data_file, reason)))?;
        let model: Arc<dyn ForwardModel> = Arc::from(model);
        let likelihood =
            DataLikelihood::new(Box::new(Shared(model.clone())), Box::new(noise.clone()), template.clone(), data_file)
                .map_err(invalid)?;
        let names = pisces_core::Likelihood::param_names(&likelihood);
        let prior: Arc<dyn Prior> = Arc::from(pisces_core::build_prior(priors, &names, ctx).map_err(invalid)?);
        Ok(Simulator {
            n_model: model.param_names().len(),
            model,
            fit_noise: noise.clone(),
            noise,
            prior,
            template,
            data_file: data_file.to_path_buf(),
            names,
        })
    }

    /// From the problem tables of a configuration: `[model]`, `[noise]`, `[data]` (the
    /// template) and `[prior.*]`. An analytic `[target]` has no data to simulate.
    pub fn from_config(pc: &ProblemConfig, ctx: &BuildContext) -> Result<Self, SbcError> {
        let need = "SBC simulates data, so it needs a [model] with [noise] and [data] (the data set gives the \
                    channels and, for relative noise, β)";
        if pc.target.is_some() {
            return Err(SbcError::Invalid(format!("an analytic [target] cannot be calibrated: {need}")));
        }
        let (Some(model), Some(noise), Some(data)) = (&pc.model, &pc.noise, &pc.data) else {
            return Err(SbcError::Invalid(need.to_string()));
        };
        let model = model.build(ctx).map_err(|e| SbcError::Invalid(e.to_string()))?;
        let file = ctx.resolve(&data.file);
        let template = Dataset::read(&file).map_err(|e| SbcError::Invalid(e.to_string()))?;
        Self::new(model, noise.as_ref(), template, &file, &pc.prior, ctx)
    }

    /// The same simulator whose posteriors use the noise model `noise` instead of the one
    /// the data are drawn with (a misspecified fit: calibration must then fail). Its
    /// parameters must be named as the simulating model's.
    pub fn fit_with(&self, noise: &dyn NoiseConfig, ctx: &BuildContext) -> Result<Simulator, SbcError> {
        let fit: Arc<dyn NoiseModel> =
            Arc::from(noise.build(&self.template, ctx).map_err(|e| SbcError::Invalid(e.to_string()))?);
        if fit.param_names() != self.noise.param_names() {
            return Err(SbcError::Invalid(format!(
                "the fitted noise model's parameters ({}) differ from the simulating one's ({})",
                fit.param_names().join(", "),
                self.noise.param_names().join(", ")
            )));
        }
        Ok(Simulator {
            model: self.model.clone(),
            noise: self.noise.clone(),
            fit_noise: fit,
            prior: self.prior.clone(),
            template: self.template.clone(),
            data_file: self.data_file.clone(),
            names: self.names.clone(),
            n_model: self.n_model,
        })
    }

    /// Parameter names, model parameters then noise parameters.
    pub fn names(&self) -> &[String] {
        &self.names
    }

    /// Check that the prior can be sampled: `n` draws from `rng`, each a finite point of
    /// its support (no model runs).
    pub fn check_prior(&self, rng: &mut Stream, n: usize) -> Result<(), SbcError> {
        (0..n).try_for_each(|_| self.check_draw(&self.prior.sample(rng)))
    }

    fn check_draw(&self, theta: &[f64]) -> Result<(), SbcError> {
        if self.prior.in_support(theta) && self.prior.ln_pdf(theta).is_finite() && theta.iter().all(|x| x.is_finite()) {
            return Ok(());
        }
        Err(SbcError::Invalid(match self.prior.offending(theta) {
            Some(i) => format!(
                "prior of `{}`: a draw ({}) is not a finite point of its support, so the prior cannot be sampled",
                self.names[i], theta[i]
            ),
            None => {
                let shown: Vec<String> = self.names.iter().zip(theta).map(|(n, x)| format!("{n} = {x}")).collect();
                format!(
                    "prior: a draw ({}) is not a finite point of its support, so the prior cannot be sampled",
                    shown.join(", ")
                )
            }
        }))
    }

    /// θ from the prior and data from the model and noise at θ, from `rng`; `replicate`
    /// names the replicate in messages. A prior draw outside its own support or not finite
    /// is an error (the prior cannot be sampled); one where the model fails is redrawn.
    pub fn draw(&self, rng: &mut Stream, replicate: u64) -> Result<Draw, SbcError> {
        let mut reason = String::new();
        for redraws in 0..MAX_DRAWS {
            let theta = self.prior.sample(rng);
            self.check_draw(&theta)?;
            let (m, rest) = theta.split_at(self.n_model);
            let predictions = match self.model.evaluate(m) {
                Ok(p) if p.len() != self.template.len() => {
                    reason = format!("the model returned {} outputs, expected {}", p.len(), self.template.len());
                    continue;
                }
                Ok(p) if p.iter().any(|v| !v.is_finite()) => {
                    reason = "the model returned a non-finite output".into();
                    continue;
                }
                Ok(p) => p,
                Err(e) => {
                    reason = e.to_string();
                    continue;
                }
            };
            let Some(values) = self.noise.simulate(&predictions, rest, rng) else {
                reason = "the noise model cannot simulate at the drawn noise parameters (outside their range, or a \
                          non-finite draw)"
                    .into();
                continue;
            };
            let meta = DatasetMeta {
                beta: self.template.meta.beta.clone(),
                noise_level: None,
                seed: None,
                nominal: self.names.iter().cloned().zip(theta.iter().copied()).collect(),
                description: format!("SBC replicate {replicate}"),
            };
            let data = Dataset::new(values, self.template.channels.clone(), meta)
                .map_err(|e| SbcError::Simulation { replicate, reason: e })?;
            return Ok(Draw { theta, data, redraws });
        }
        Err(SbcError::Simulation { replicate, reason })
    }

    /// The posterior p(θ | data) of this problem.
    pub fn posterior(&self, data: Dataset) -> Result<Posterior, SbcError> {
        let invalid = |e: pisces_core::Error| SbcError::Invalid(e.to_string());
        let likelihood = DataLikelihood::new(
            Box::new(Shared(self.model.clone())),
            Box::new(self.fit_noise.clone()),
            data,
            &self.data_file,
        )
        .map_err(invalid)?;
        Posterior::new(Box::new(self.prior.clone()), Box::new(likelihood)).map_err(invalid)
    }
}

/// A sampler SBC can check: posterior samples of a posterior from a seed.
pub trait PosteriorSampler: Sync {
    /// Sample `post` with random streams keyed by `seed`; with `checkpoint` the run is
    /// resumable (the sampler driver's checkpoint in its directory).
    fn sample(
        &self,
        post: &Posterior,
        seed: u64,
        checkpoint: Option<&Checkpointing>,
    ) -> Result<RunResult, SamplerError>;
    /// How many distinct posterior draws a run gives, the most L may be
    /// ([`SamplerConfig::distinct_draws`]).
    fn n_samples(&self) -> usize;
}

impl PosteriorSampler for Box<dyn SamplerConfig> {
    fn sample(
        &self,
        post: &Posterior,
        seed: u64,
        checkpoint: Option<&Checkpointing>,
    ) -> Result<RunResult, SamplerError> {
        let mut cfg = self.clone();
        cfg.set_seed(seed);
        cfg.run(post, checkpoint, &Silent, &mut driver::no_observer())
    }

    fn n_samples(&self) -> usize {
        self.distinct_draws()
    }
}

/// The seed replicate `index` runs its sampler with: a draw of the stream
/// `(seed, index, 1)`, below 2⁶³ so that it fits a TOML integer.
pub fn sampler_seed(seed: u64, index: u64) -> u64 {
    stream(seed, index, 1).next_u64() >> 1
}

/// What SBC needs besides the problem and the sampler.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct SbcOptions {
    /// Seed of the replicates' streams.
    pub seed: u64,
    /// L: the truth is ranked among L posterior draws, evenly spaced through the samples
    /// (thinning), so ranks lie in 0..=L.
    pub draws: usize,
}

/// Where the truth fell in one replicate's posterior, per parameter.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Ranks {
    /// Number of the L thinned draws below the truth (0..=L).
    pub ranks: Vec<u32>,
    /// Fraction of all posterior samples below the truth (the truth lies in the central
    /// p-interval when this is within [(1 − p)/2, (1 + p)/2]).
    pub fraction_below: Vec<f64>,
    /// Posterior mean.
    pub posterior_mean: Vec<f64>,
    /// Posterior standard deviation (n − 1).
    pub posterior_sd: Vec<f64>,
    /// Number of posterior samples.
    pub n_samples: usize,
}

/// One finished replicate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Replicate {
    /// Replicate number (0-based).
    pub index: u64,
    /// Seed its sampler ran with ([`sampler_seed`]).
    pub sampler_seed: u64,
    /// θ the data were made at.
    pub truth: Vec<f64>,
    /// Prior draws rejected before `truth`.
    pub redraws: u32,
    /// Likelihood evaluations of its sampler (exact model runs for the surrogate).
    pub evaluations: EvalCounts,
    /// The ranks; `None` when the sampler failed on this replicate.
    pub ranks: Option<Ranks>,
    /// Why the sampler failed (e.g. TMCMC out of stages), if it did.
    pub failure: Option<String>,
}

/// Rank `truth` among `samples`: L evenly spaced draws (`(2i + 1)·n / 2L`, i < L) for the
/// ranks, all of them for the fraction below, mean and sd.
pub fn rank_truth(truth: &[f64], samples: &[Vec<f64>], draws: usize) -> Ranks {
    let n = samples.len();
    let d = truth.len();
    let thinned: Vec<usize> = (0..draws).map(|i| (2 * i + 1) * n / (2 * draws)).collect();
    let mut out = Ranks {
        ranks: vec![0; d],
        fraction_below: vec![0.0; d],
        posterior_mean: vec![0.0; d],
        posterior_sd: vec![0.0; d],
        n_samples: n,
    };
    for p in 0..d {
        out.ranks[p] = thinned.iter().filter(|&&j| samples[j][p] < truth[p]).count() as u32;
        out.fraction_below[p] = samples.iter().filter(|s| s[p] < truth[p]).count() as f64 / n as f64;
        let mean = samples.iter().map(|s| s[p]).sum::<f64>() / n as f64;
        let ss = samples.iter().map(|s| (s[p] - mean).powi(2)).sum::<f64>();
        out.posterior_mean[p] = mean;
        out.posterior_sd[p] = if n > 1 { (ss / (n - 1) as f64).sqrt() } else { 0.0 };
    }
    out
}

/// Directory and fingerprint for the replicates' checkpoints (`DIR/rep_NNNNNN/`), so that an
/// interrupted replicate continues where it stopped.
#[derive(Debug, Clone)]
pub struct Workspace {
    pub dir: PathBuf,
    /// Identifies the SBC (configuration, data, options); a replicate's checkpoint carries it
    /// and its index.
    pub fingerprint: String,
}

impl Workspace {
    /// The checkpoint directory of replicate `index`.
    pub fn replicate_dir(&self, index: u64) -> PathBuf {
        self.dir.join(format!("rep_{index:06}"))
    }
}

/// An SBC: a simulator, a sampler and the options, checked against each other.
pub struct Sbc<'a> {
    simulator: &'a Simulator,
    sampler: &'a dyn PosteriorSampler,
    options: SbcOptions,
}

impl<'a> Sbc<'a> {
    /// Check that the sampler gives at least L samples and L ≥ 1.
    pub fn new(
        simulator: &'a Simulator,
        sampler: &'a dyn PosteriorSampler,
        options: SbcOptions,
    ) -> Result<Self, SbcError> {
        if options.draws < 1 {
            return Err(SbcError::Invalid("draws L must be at least 1".into()));
        }
        let n = sampler.n_samples();
        if options.draws > n {
            return Err(SbcError::Invalid(format!(
                "the truth is ranked among L = {} posterior draws, but the sampler gives {n} samples; give fewer draws or \
                 more samples",
                options.draws
            )));
        }
        Ok(Sbc { simulator, sampler, options })
    }

    /// The options.
    pub fn options(&self) -> SbcOptions {
        self.options
    }

    /// Run replicate `index` (resumable in `workspace`, whose checkpoint it removes when done).
    pub fn replicate(&self, index: u64, workspace: Option<&Workspace>) -> Result<Replicate, SbcError> {
        let mut rng = stream(self.options.seed, index, 0);
        let draw = self.simulator.draw(&mut rng, index)?;
        let post = self.simulator.posterior(draw.data)?;
        let seed = sampler_seed(self.options.seed, index);
        let checkpoint = workspace.map(|w| Checkpointing {
            dir: w.replicate_dir(index),
            fingerprint: format!("{}/{index}", w.fingerprint),
            resume: true,
        });
        let mut rep = Replicate {
            index,
            sampler_seed: seed,
            truth: draw.theta,
            redraws: draw.redraws,
            evaluations: EvalCounts::default(),
            ranks: None,
            failure: None,
        };
        match self.sampler.sample(&post, seed, checkpoint.as_ref()) {
            Ok(result) => {
                rep.evaluations = result.counts;
                let samples = &result.posterior.samples;
                if samples.len() < self.options.draws {
                    return Err(SbcError::Invalid(format!(
                        "replicate {index}: the sampler gave {} samples, fewer than the L = {} draws",
                        samples.len(),
                        self.options.draws
                    )));
                }
                rep.ranks = Some(rank_truth(&rep.truth, samples, self.options.draws));
            }
            Err(SamplerError::Failed(reason)) => {
                rep.evaluations = post.counts();
                rep.failure = Some(reason);
            }
            Err(source) => return Err(SbcError::Sampler { replicate: index, source }),
        }
        Ok(rep)
    }

    /// Run the replicates `indices` in parallel; `done` sees each as it finishes (e.g. to
    /// save it), after which its checkpoint in `workspace` is removed. Returned in the
    /// order of `indices`. The first error stops the replicates not yet started.
    pub fn run(
        &self,
        indices: &[u64],
        workspace: Option<&Workspace>,
        done: &(dyn Fn(&Replicate) -> Result<(), String> + Sync),
    ) -> Result<Vec<Replicate>, SbcError> {
        indices
            .par_iter()
            .with_max_len(1)
            .map(|&i| {
                let rep = self.replicate(i, workspace)?;
                done(&rep).map_err(|reason| SbcError::Report { replicate: i, reason })?;
                if let Some(w) = workspace {
                    let dir = w.replicate_dir(i);
                    if dir.exists() {
                        std::fs::remove_dir_all(&dir).map_err(|e| SbcError::Report {
                            replicate: i,
                            reason: format!("cannot remove {}: {e}", dir.display()),
                        })?;
                    }
                }
                Ok(rep)
            })
            .collect()
    }
}

/// The calibration of one parameter.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ParameterCalibration {
    pub name: String,
    /// Replicates per rank bin (bin b holds ranks b·(L + 1)/B .. (b + 1)·(L + 1)/B − 1).
    pub histogram: Vec<u64>,
    /// Pearson's chi-square statistic against equal bins (`None` with fewer than 2 bins).
    pub chi_square: Option<f64>,
    /// Its degrees of freedom, B − 1.
    pub dof: usize,
    /// P(χ²_dof ≥ chi_square): small when the ranks are not uniform.
    pub p_value: Option<f64>,
    /// Fraction of replicates whose truth lies in the central 50 % posterior interval.
    pub coverage_50: f64,
    /// The same for the central 90 % interval.
    pub coverage_90: f64,
    /// Mean of rank / L (0.5 when calibrated; above: the posterior sits too low).
    pub mean_rank: f64,
}

/// The calibration of every parameter over the ranked replicates.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    /// Replicates with ranks (failed ones are left out).
    pub replicates: usize,
    /// L.
    pub draws: usize,
    /// B.
    pub bins: usize,
    /// R/B: replicates per bin when calibrated.
    pub expected_per_bin: f64,
    /// The central 99 % interval of one bin's count when calibrated (Binomial(R, 1/B)).
    pub band_99: [u64; 2],
    /// Standard errors of the coverages of a calibrated sampler: sqrt(p(1 − p)/R).
    pub coverage_50_se: f64,
    pub coverage_90_se: f64,
    pub parameters: Vec<ParameterCalibration>,
}

impl Calibration {
    /// The smallest p-value over the parameters (`None` without a test).
    pub fn min_p_value(&self) -> Option<f64> {
        self.parameters.iter().filter_map(|p| p.p_value).reduce(f64::min)
    }

    /// Why this calibration fails the test at level `alpha` (empty: it passes): per
    /// parameter, ranks not uniform (p < `alpha`), or a 50 % or 90 % coverage more than
    /// `k_se` of its standard errors from its nominal value, or no uniformity test at all
    /// (fewer than 2 bins).
    pub fn failures(&self, alpha: f64, k_se: f64) -> Vec<String> {
        let mut out = Vec::new();
        for p in &self.parameters {
            match p.p_value {
                None => out.push(format!("`{}`: no uniformity test (fewer than 2 bins)", p.name)),
                Some(pv) if pv < alpha => {
                    out.push(format!("`{}`: ranks not uniform, p = {pv:.2e} < {alpha}: {:?}", p.name, p.histogram))
                }
                Some(_) => {}
            }
            for (cover, nominal, se) in
                [(p.coverage_50, 0.5, self.coverage_50_se), (p.coverage_90, 0.9, self.coverage_90_se)]
            {
                // A NaN coverage (no replicate ranked) fails too.
                let off = (cover - nominal).abs();
                if off.is_nan() || off > k_se * se {
                    out.push(format!(
                        "`{}`: {:.0} % coverage {cover:.3}, more than {k_se} se ({se:.3}) from {nominal}",
                        p.name,
                        nominal * 100.0
                    ));
                }
            }
        }
        out
    }

    /// A few lines for a log: R, L, B and per parameter p-value, coverages and histogram.
    pub fn report(&self, label: &str) -> String {
        let mut s = format!("{label}: R = {}, L = {}, B = {}\n", self.replicates, self.draws, self.bins);
        for p in &self.parameters {
            s += &format!(
                "  {:<10} p = {}  50% cover {:.3} ± {:.3}  90% cover {:.3} ± {:.3}  histogram {:?}\n",
                p.name,
                p.p_value.map_or("-".to_string(), |v| format!("{v:.4}")),
                p.coverage_50,
                self.coverage_50_se,
                p.coverage_90,
                self.coverage_90_se,
                p.histogram
            );
        }
        s
    }
}

/// Run replicates 0..`replicates` in memory (no files) and calibrate them with `bins` bins:
/// what a test of a sampler needs. A replicate the sampler failed on is an error here (a
/// test wants every replicate ranked; `pisces sbc` records failures instead).
pub fn calibrate_sampler(
    simulator: &Simulator,
    sampler: &dyn PosteriorSampler,
    options: SbcOptions,
    replicates: u64,
    bins: usize,
) -> Result<Calibration, SbcError> {
    let sbc = Sbc::new(simulator, sampler, options)?;
    let indices: Vec<u64> = (0..replicates).collect();
    let reps = sbc.run(&indices, None, &|_| Ok(()))?;
    if let Some(r) = reps.iter().find(|r| r.failure.is_some()) {
        let failed = reps.iter().filter(|r| r.failure.is_some()).count();
        return Err(SbcError::Invalid(format!(
            "the sampler failed on {failed} of {replicates} replicates, first on {}: {}",
            r.index,
            r.failure.as_deref().unwrap_or_default()
        )));
    }
    calibrate(simulator.names(), &reps, options.draws, bins)
}

/// Check a bin count for L draws: B ≥ 1 dividing L + 1, so that every bin holds as many rank
/// values.
pub fn check_bins(bins: usize, draws: usize) -> Result<(), SbcError> {
    if bins < 1 || bins > draws + 1 || !(draws + 1).is_multiple_of(bins) {
        return Err(SbcError::Invalid(format!(
            "bins B = {bins}: must divide L + 1 = {} (the number of rank values), so that every bin holds as many",
            draws + 1
        )));
    }
    Ok(())
}

/// The default bin count: the largest divisor of L + 1 that is at most 20 and leaves at
/// least 10 replicates per bin (1 for fewer than 20 replicates: no test).
pub fn default_bins(replicates: usize, draws: usize) -> usize {
    let cap = (replicates / 10).clamp(1, 20);
    (1..=cap).rev().find(|&b| (draws + 1).is_multiple_of(b)).unwrap_or(1)
}

/// Bin the ranks of `replicates` (those with ranks), test each parameter's for uniformity and
/// count the interval coverages.
pub fn calibrate(
    names: &[String],
    replicates: &[Replicate],
    draws: usize,
    bins: usize,
) -> Result<Calibration, SbcError> {
    use statrs::distribution::{Binomial, ChiSquared, ContinuousCDF, DiscreteCDF};
    check_bins(bins, draws)?;
    let ranked: Vec<&Ranks> = replicates.iter().filter_map(|r| r.ranks.as_ref()).collect();
    let r = ranked.len();
    let per_bin = (draws + 1) / bins;
    let expected = r as f64 / bins as f64;
    let band_99 = match Binomial::new(1.0 / bins as f64, r as u64) {
        Ok(b) if r > 0 => [b.inverse_cdf(0.005), b.inverse_cdf(0.995)],
        _ => [0, r as u64],
    };
    let dof = bins.saturating_sub(1);
    let chi = ChiSquared::new(dof as f64).ok();
    let mut parameters = Vec::with_capacity(names.len());
    for (p, name) in names.iter().enumerate() {
        let mut histogram = vec![0u64; bins];
        let (mut in50, mut in90, mut rank_sum) = (0usize, 0usize, 0.0);
        for k in &ranked {
            histogram[k.ranks[p] as usize / per_bin] += 1;
            let u = k.fraction_below[p];
            in50 += usize::from((0.25..=0.75).contains(&u));
            in90 += usize::from((0.05..=0.95).contains(&u));
            rank_sum += k.ranks[p] as f64 / draws as f64;
        }
        let (chi_square, p_value) = match &chi {
            Some(c) if r > 0 && bins >= 2 => {
                let x: f64 = histogram.iter().map(|&h| (h as f64 - expected).powi(2) / expected).sum();
                (Some(x), Some(c.sf(x)))
            }
            _ => (None, None),
        };
        let frac = |n: usize| if r > 0 { n as f64 / r as f64 } else { f64::NAN };
        parameters.push(ParameterCalibration {
            name: name.clone(),
            histogram,
            chi_square,
            dof,
            p_value,
            coverage_50: frac(in50),
            coverage_90: frac(in90),
            mean_rank: if r > 0 { rank_sum / r as f64 } else { f64::NAN },
        });
    }
    let se = |p: f64| (p * (1.0 - p) / r.max(1) as f64).sqrt();
    Ok(Calibration {
        replicates: r,
        draws,
        bins,
        expected_per_bin: expected,
        band_99,
        coverage_50_se: se(0.5),
        coverage_90_se: se(0.9),
        parameters,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_verdict_names_what_fails() {
        let names = vec!["x".to_string()];
        // Ranks 0..=9 ten times each; fraction below 0.03, 0.13, .., 0.93: coverages exactly
        // 0.5 and 0.9. Passes.
        let flat: Vec<Replicate> = (0..100).map(|i| replicate(i % 10, 0.1 * (i % 10) as f64 + 0.03)).collect();
        let c = calibrate(&names, &flat, 9, 5).unwrap();
        assert_eq!((c.parameters[0].coverage_50, c.parameters[0].coverage_90), (0.5, 0.9));
        assert!(c.failures(1e-3, 4.0).is_empty(), "{:?}", c.failures(1e-3, 4.0));
        // The same ranks, every truth at the posterior median (a posterior far too wide):
        // 50 % coverage 1.0 (10 se off) fails, 90 % coverage 1.0 (3.3 se) passes at 4 se.
        let wide: Vec<Replicate> = (0..100).map(|i| replicate(i % 10, 0.5)).collect();
        let f = calibrate(&names, &wide, 9, 5).unwrap().failures(1e-3, 4.0);
        assert_eq!(f.len(), 1, "{f:?}");
        assert!(f[0].contains("50 % coverage"), "{f:?}");
        // Every rank 0: not uniform, and both coverages 0.
        let piled: Vec<Replicate> = (0..100).map(|_| replicate(0, 0.0)).collect();
        let f = calibrate(&names, &piled, 9, 5).unwrap().failures(1e-3, 4.0);
        assert!(f[0].contains("ranks not uniform"), "{f:?}");
        assert_eq!(f.len(), 3, "uniformity and both coverages: {f:?}");
        let one_bin = calibrate(&names, &flat, 9, 1).unwrap().failures(1e-3, 4.0);
        assert!(one_bin[0].contains("no uniformity test"), "{one_bin:?}");
    }

    #[test]
    fn ranks_count_the_thinned_draws_below() {
        let samples: Vec<Vec<f64>> = (0..10).map(|i| vec![i as f64, -(i as f64)]).collect();
        // L = 5 draws: indices 1, 3, 5, 7, 9.
        let r = rank_truth(&[4.5, -4.5], &samples, 5);
        assert_eq!(r.ranks, vec![2, 3]);
        assert_eq!(r.fraction_below, vec![0.5, 0.5]);
        assert_eq!(r.posterior_mean, vec![4.5, -4.5]);
        assert_eq!(rank_truth(&[-1.0, 100.0], &samples, 10).ranks, vec![0, 10]);
    }

    #[test]
    fn bins_divide_the_rank_values() {
        assert!(check_bins(10, 99).is_ok());
        assert!(check_bins(7, 99).is_err());
        assert!(check_bins(0, 99).is_err());
        assert_eq!(default_bins(100, 99), 10);
        assert_eq!(default_bins(1000, 99), 20);
        assert_eq!(default_bins(50, 99), 5);
        assert_eq!(default_bins(5, 99), 1);
        assert_eq!(default_bins(100, 96), 1, "97 rank values: prime, no equal bins");
    }

    fn replicate(rank: u32, below: f64) -> Replicate {
        Replicate {
            index: 0,
            sampler_seed: 0,
            truth: vec![0.0],
            redraws: 0,
            evaluations: EvalCounts::default(),
            ranks: Some(Ranks {
                ranks: vec![rank],
                fraction_below: vec![below],
                posterior_mean: vec![0.0],
                posterior_sd: vec![1.0],
                n_samples: 10,
            }),
            failure: None,
        }
    }

    #[test]
    fn uniform_ranks_pass_and_piled_up_ranks_fail() {
        let names = vec!["x".to_string()];
        // Ranks 0..=9 ten times each: a perfectly flat histogram, chi-square 0, p = 1.
        let flat: Vec<Replicate> = (0..100).map(|i| replicate(i % 10, (i % 10) as f64 / 9.0)).collect();
        let c = calibrate(&names, &flat, 9, 5).unwrap();
        assert_eq!(c.parameters[0].histogram, vec![20; 5]);
        assert_eq!(c.parameters[0].chi_square, Some(0.0));
        assert!((c.parameters[0].p_value.unwrap() - 1.0).abs() < 1e-12);
        // Half the ranks at 0 and half at L (a posterior far too narrow): p ≈ 0, coverage 0.
        let u: Vec<Replicate> =
            (0..100).map(|i| if i % 2 == 0 { replicate(0, 0.0) } else { replicate(9, 1.0) }).collect();
        let c = calibrate(&names, &u, 9, 5).unwrap();
        assert!(c.parameters[0].p_value.unwrap() < 1e-20);
        assert_eq!(c.parameters[0].coverage_90, 0.0);
        assert!(c.band_99[0] < 20 && c.band_99[1] > 20, "{:?}", c.band_99);
    }
}
