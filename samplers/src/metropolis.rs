//! Adaptive random-walk Metropolis: several chains from prior draws, each with a Gaussian
//! proposal adapted during burn-in and frozen afterwards, so that the kept draws come
//! from a valid (time-homogeneous) Markov chain.
//!
//! The proposal is the mixture 0.95·N(x, λ·(2.38²/d)·C) + 0.05·N(x, (0.1²/d)·C₀), C₀ the
//! prior covariance (Roberts & Rosenthal 2009).
//! Adaptation (Haario et al. 2001, with the global scale of Andrieu & Thoms 2008,
//! Algorithm 4): the proposal covariance is λ·(2.38²/d)·C, where C is the covariance of
//! the chain's history (the prior covariance for the first `max(20, 2d)` iterations) and
//! ln λ follows a Robbins–Monro recursion ln λ ← ln λ + t^{-0.6}·(α − α*) towards the
//! target acceptance α*. At the end of burn-in the proposal is fixed.
//!
//! Each step runs `block` iterations of every chain (the unit of checkpointing); chain c
//! in block b draws from `stream(seed, b, c)`, so results do not depend on threads. The
//! state holds only the draws kept in the last block: the driver collects every block's
//! ([`Sampler::accumulates`]), so a checkpoint does not grow with the run.

use crate::config::{MemoryEstimate, SamplerConfig, sample_bytes};
use crate::diagnostics::{ParamDiagnostics, param_diagnostics};
use crate::driver::{self, Checkpointing, Observer};
use crate::linalg::{Cholesky, mean_cov};
use crate::mh;
use crate::mh::OPTIMAL_RW_SCALE;
use crate::record::{RunReport, RunSummary, StepReport, StepSummary};
use crate::sampler::{Progress, RunDiagnostics, RunResult, SampleSet, Sampler, SamplerError, StepRecord, null_as_nan};
use crate::target::ln_likelihood_where;
use pisces_core::Posterior;
use pisces_core::batch::par_map_mut;
use pisces_core::rng::{INIT_STAGE, STAGE_STREAM, Stream, stream};
use rand::RngExt;
use serde::{Deserialize, Serialize};

/// Weight of the fixed "safe" component N(x, (0.1²/d)·C₀) of the proposal mixture
/// (Roberts & Rosenthal 2009; C₀ the prior covariance): it keeps a chain moving when the
/// adapted covariance has collapsed during the transient from its prior starting point.
const SAFE_WEIGHT: f64 = 0.05;

/// Options of the `metropolis` sampler (`[sampler] type = "metropolis"`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MetropolisOptions {
    /// Number of independent chains, each started from a prior draw.
    pub chains: usize,
    /// Iterations per chain after burn-in (before thinning).
    pub iterations: usize,
    /// Iterations per chain during which the proposal adapts; these are discarded.
    pub burn_in: usize,
    /// Keep every `thin`-th draw after burn-in.
    pub thin: usize,
    /// Iterations per chain in one step (the unit of checkpoints and progress).
    pub block: usize,
    /// Acceptance rate the proposal scale adapts towards during burn-in.
    pub target_acceptance: f64,
    /// Seed of every random stream of the run.
    pub seed: u64,
}

impl Default for MetropolisOptions {
    fn default() -> Self {
        MetropolisOptions {
            chains: 4,
            iterations: 10_000,
            burn_in: 5_000,
            thin: 1,
            block: 1_000,
            target_acceptance: 0.234,
            seed: 1,
        }
    }
}

impl MetropolisOptions {
    /// Check ranges; errors name the field.
    pub fn validate(&self) -> Result<(), SamplerError> {
        if self.chains < 1 {
            return Err(SamplerError::options("chains", "must be at least 1"));
        }
        if self.iterations < 1 {
            return Err(SamplerError::options("iterations", "must be at least 1"));
        }
        if self.thin < 1 {
            return Err(SamplerError::options("thin", "must be at least 1"));
        }
        if self.thin > self.iterations {
            return Err(SamplerError::options(
                "thin",
                format!("{} is more than `iterations` = {}: no draw would be kept", self.thin, self.iterations),
            ));
        }
        if self.block < 1 {
            return Err(SamplerError::options("block", "must be at least 1"));
        }
        if !(self.target_acceptance > 0.0 && self.target_acceptance < 1.0) {
            return Err(SamplerError::options(
                "target_acceptance",
                format!("must be in (0, 1), got {}", self.target_acceptance),
            ));
        }
        Ok(())
    }
}

/// The adaptive Metropolis sampler.
#[derive(Debug, Clone)]
pub struct Metropolis {
    pub options: MetropolisOptions,
}

impl Metropolis {
    /// A sampler with these options (validated).
    pub fn new(options: MetropolisOptions) -> Result<Self, SamplerError> {
        options.validate()?;
        Ok(Metropolis { options })
    }
}

/// One chain: position, adaptation statistics, and the draws kept in the last block.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ChainState {
    pub x: Vec<f64>,
    pub ln_l: f64,
    pub ln_p: f64,
    /// Running mean of the history (burn-in only).
    pub hist_mean: Vec<f64>,
    /// Running sum of squared deviations (row-major d×d, Welford).
    pub hist_m2: Vec<f64>,
    /// History length.
    pub hist_n: u64,
    /// The unscaled proposal covariance C in use (row-major d×d).
    pub base_cov: Vec<f64>,
    /// ln λ, the adapted global scale.
    pub ln_scale: f64,
    /// Cholesky factor of the current proposal covariance (frozen after burn-in).
    pub chol: Vec<f64>,
    /// Accepted and proposed moves after burn-in.
    pub accepted: u64,
    pub proposed: u64,
    /// The (thinned) draws kept during the last block.
    pub draws: Vec<Vec<f64>>,
    pub draws_ln_l: Vec<f64>,
    pub draws_ln_p: Vec<f64>,
}

/// The state between blocks.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MetropolisState {
    /// Blocks done.
    pub block: usize,
    /// Iterations done per chain (burn-in included).
    pub iteration: usize,
    /// Cholesky factor of the safe component's covariance (0.1²/d)·C₀.
    pub safe_chol: Vec<f64>,
    pub chains: Vec<ChainState>,
}

/// What one block reports.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct MetropolisBlock {
    /// Block index (0, 1, …).
    pub block: usize,
    /// Iterations per chain done after this block (burn-in included).
    pub iteration: usize,
    /// Whether the block lay (partly) in burn-in.
    pub burn_in: bool,
    /// Acceptance rate of each chain in this block.
    #[serde(deserialize_with = "null_as_nan::numbers")]
    pub acceptance: Vec<f64>,
    /// λ·2.38²/d of each chain at the end of the block.
    #[serde(deserialize_with = "null_as_nan::numbers")]
    pub scale: Vec<f64>,
    /// Likelihood evaluations during the block.
    pub evaluations: u64,
    /// Failed evaluations during the block.
    pub failures: u64,
}

/// What a finished Metropolis run reports beside its draws.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MetropolisDiagnostics {
    /// Independent chains.
    pub chains: usize,
    /// Draws kept per chain.
    pub draws_per_chain: usize,
    /// Acceptance rate of each chain after burn-in.
    #[serde(deserialize_with = "null_as_nan::numbers")]
    pub acceptance: Vec<f64>,
    /// Mean, sd, split R-hat and ESS of each parameter.
    pub parameters: Vec<ParamDiagnostics>,
    /// The largest split R-hat and the smallest ESS over the parameters.
    #[serde(deserialize_with = "null_as_nan::number")]
    pub max_rhat: f64,
    #[serde(deserialize_with = "null_as_nan::number")]
    pub min_ess: f64,
}

/// The proposal covariance λ·(2.38²/d)·C; C is taken from the history once it holds
/// `max(20, 2d)` points, and otherwise stays what it was (the prior covariance at first).
fn proposal_cov(ch: &mut ChainState, d: usize) -> Vec<f64> {
    let s = ch.ln_scale.exp() * OPTIMAL_RW_SCALE * OPTIMAL_RW_SCALE / d as f64;
    if ch.hist_n as usize >= (2 * d).max(20) {
        let n1 = ch.hist_n as f64 - 1.0;
        for (b, m) in ch.base_cov.iter_mut().zip(&ch.hist_m2) {
            *b = m / n1;
        }
    }
    ch.base_cov.iter().map(|c| s * c).collect()
}

/// Forget the history (keeping the covariance in use), so that the transient from the
/// starting point does not distort C: done at a quarter and at half of the burn-in.
fn reset_history(ch: &mut ChainState) {
    ch.hist_n = 0;
    ch.hist_mean.iter_mut().for_each(|v| *v = 0.0);
    ch.hist_m2.iter_mut().for_each(|v| *v = 0.0);
}

fn factor(cov: &[f64], d: usize, x: &[f64]) -> Vec<f64> {
    let scale = x.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    Cholesky::new_regularised(cov, d, scale).l
}

fn push_history(ch: &mut ChainState, d: usize) {
    ch.hist_n += 1;
    let n = ch.hist_n as f64;
    let delta: Vec<f64> = (0..d).map(|k| ch.x[k] - ch.hist_mean[k]).collect();
    for k in 0..d {
        ch.hist_mean[k] += delta[k] / n;
    }
    for i in 0..d {
        for j in 0..d {
            ch.hist_m2[i * d + j] += delta[i] * (ch.x[j] - ch.hist_mean[j]);
        }
    }
}

struct BlockOut {
    accepted: u64,
    proposed: u64,
}

/// One chain during a block: its state and stream, and how the iteration's move went.
struct Walker<'a> {
    ch: &'a mut ChainState,
    rng: Stream,
    out: BlockOut,
    use_safe: bool,
    decision: Option<mh::Decision>,
}

impl mh::Chain for Walker<'_> {
    fn point(&mut self) -> (&mut Vec<f64>, &mut f64, &mut f64) {
        (&mut self.ch.x, &mut self.ch.ln_l, &mut self.ch.ln_p)
    }
}

/// `iters` iterations of every chain from iteration `start_iter`, chain c on stream
/// (seed, `block`, c). The chains advance in lockstep, so that each iteration's
/// evaluations form one batch.
#[allow(clippy::too_many_arguments)]
fn run_block(
    o: &MetropolisOptions,
    post: &Posterior,
    safe: &Cholesky,
    chains: &mut [ChainState],
    start_iter: usize,
    iters: usize,
    block: u64,
    progress: &dyn Progress,
) -> Vec<BlockOut> {
    let d = post.dim();
    let mut walkers: Vec<Walker> = chains
        .iter_mut()
        .enumerate()
        .map(|(c, ch)| Walker {
            ch,
            rng: stream(o.seed, block, c as u64),
            out: BlockOut { accepted: 0, proposed: 0 },
            use_safe: false,
            decision: None,
        })
        .collect();
    for it in start_iter..start_iter + iters {
        let adapting = it < o.burn_in;
        let decisions = mh::step(post, 1.0, &mut walkers, |_, w| {
            w.use_safe = w.rng.random::<f64>() < SAFE_WEIGHT;
            let y = if w.use_safe {
                safe.sample(&w.ch.x, &mut w.rng)
            } else {
                Cholesky { dim: d, l: w.ch.chol.clone(), jitter: 0.0 }.sample(&w.ch.x, &mut w.rng)
            };
            let u = w.rng.random();
            let ln_prior = mh::ln_prior_inside(post, &y)?;
            Some(mh::Move { y, ln_prior, ln_q: 0.0, u })
        });
        for (w, dec) in walkers.iter_mut().zip(decisions) {
            w.decision = dec;
        }
        // Count and adapt (α = 0 for a move rejected without evaluation).
        par_map_mut(&mut walkers, |_, w| {
            let (ch, out) = (&mut *w.ch, &mut w.out);
            let (alpha, moved) = match w.decision.take() {
                Some(m) => (if m.log_alpha >= 0.0 { 1.0 } else { m.log_alpha.exp() }, m.accepted),
                None => (0.0, false),
            };
            out.accepted += u64::from(moved);
            out.proposed += 1;
            if adapting {
                if it > 0 && (it == o.burn_in / 4 || it == o.burn_in / 2) {
                    reset_history(ch);
                }
                push_history(ch, d);
                let t = (it + 1) as f64;
                if !w.use_safe {
                    ch.ln_scale += t.powf(-0.6) * (alpha - o.target_acceptance);
                }
                ch.ln_scale = ch.ln_scale.clamp(-30.0, 30.0);
                let cov = proposal_cov(ch, d);
                ch.chol = factor(&cov, d, &ch.x);
            } else {
                ch.accepted += u64::from(moved);
                ch.proposed += 1;
                let k = it - o.burn_in;
                if (k + 1).is_multiple_of(o.thin) {
                    ch.draws.push(ch.x.clone());
                    ch.draws_ln_l.push(ch.ln_l);
                    ch.draws_ln_p.push(ch.ln_p);
                }
            }
        });
        if (it + 1) % 100 == 0 {
            progress.advance(100 * walkers.len() as u64);
        }
    }
    walkers.into_iter().map(|w| w.out).collect()
}

impl Sampler for Metropolis {
    type State = MetropolisState;
    type Diagnostics = MetropolisBlock;

    fn name(&self) -> &'static str {
        "metropolis"
    }

    fn init(&self, post: &Posterior, progress: &dyn Progress) -> Result<MetropolisState, SamplerError> {
        let o = &self.options;
        let d = post.dim();
        // Prior covariance from prior draws (no likelihood evaluations).
        let mut rng = stream(o.seed, INIT_STAGE, STAGE_STREAM);
        let m = (100 * (d + 1)).max(500);
        let draws: Vec<Vec<f64>> = (0..m).map(|_| post.sample_prior(&mut rng)).collect();
        let (_, prior_cov) = mean_cov(&draws);
        progress.begin("metropolis: starting points", o.chains as u64);
        // Up to 100 prior draws per chain (its own stream) until one has a positive
        // likelihood; each round's evaluations are one batch.
        let mut rngs: Vec<Stream> = (0..o.chains).map(|c| stream(o.seed, INIT_STAGE, c as u64)).collect();
        let mut starts: Vec<Option<(Vec<f64>, f64, f64)>> = vec![None; o.chains];
        for _ in 0..100 {
            if starts.iter().all(Option::is_some) {
                break;
            }
            let draws: Vec<Option<(Vec<f64>, f64)>> = par_map_mut(&mut rngs, |c, rng| {
                if starts[c].is_some() {
                    return None;
                }
                let x = post.sample_prior(rng);
                let lp = post.ln_prior(&x);
                (lp > f64::NEG_INFINITY).then_some((x, lp))
            });
            let (points, lps): (Vec<_>, Vec<_>) = draws.into_iter().map(Option::unzip).unzip();
            for ((start, e), lp) in starts.iter_mut().zip(ln_likelihood_where(post, points, &|| {})).zip(lps) {
                if let (Some((x, ll)), Some(lp)) = (e, lp)
                    && ll > f64::NEG_INFINITY
                {
                    progress.advance(1);
                    *start = Some((x, ll, lp));
                }
            }
        }
        progress.end("metropolis: chains started");
        let mut chains = Vec::with_capacity(o.chains);
        for (c, s) in starts.into_iter().enumerate() {
            let (x, ln_l, ln_p) = s.ok_or_else(|| {
                SamplerError::Failed(format!(
                    "chain {c}: 100 prior draws all had zero likelihood (failed evaluations?); first failure: {}",
                    post.first_failure().unwrap_or_else(|| "none".into())
                ))
            })?;
            let ln_scale = (0.1f64).ln() * 2.0;
            let mut ch = ChainState {
                x,
                ln_l,
                ln_p,
                hist_mean: vec![0.0; d],
                hist_m2: vec![0.0; d * d],
                hist_n: 0,
                base_cov: prior_cov.clone(),
                ln_scale,
                chol: vec![],
                accepted: 0,
                proposed: 0,
                draws: vec![],
                draws_ln_l: vec![],
                draws_ln_p: vec![],
            };
            let cov = proposal_cov(&mut ch, d);
            ch.chol = factor(&cov, d, &ch.x);
            chains.push(ch);
        }
        let safe_cov: Vec<f64> = prior_cov.iter().map(|c| c * 0.01 / d as f64).collect();
        let safe_chol = factor(&safe_cov, d, &vec![0.0; d]);
        Ok(MetropolisState { block: 0, iteration: 0, safe_chol, chains })
    }

    fn step(
        &self,
        post: &Posterior,
        mut st: MetropolisState,
        progress: &dyn Progress,
    ) -> Result<(MetropolisState, MetropolisBlock), SamplerError> {
        let o = &self.options;
        let total = o.burn_in + o.iterations;
        let iters = o.block.min(total - st.iteration);
        let before = post.counts();
        let start = st.iteration;
        progress.begin(
            &format!("block {} (iterations {}–{} of {total})", st.block, start + 1, start + iters),
            (iters * o.chains) as u64,
        );
        let block = st.block as u64;
        for ch in &mut st.chains {
            ch.draws.clear();
            ch.draws_ln_l.clear();
            ch.draws_ln_p.clear();
        }
        let safe = Cholesky { dim: post.dim(), l: st.safe_chol.clone(), jitter: 0.0 };
        let outs = run_block(o, post, &safe, &mut st.chains, start, iters, block, progress);
        let spent = post.counts() - before;
        st.iteration += iters;
        let diag = MetropolisBlock {
            block: st.block,
            iteration: st.iteration,
            burn_in: start < o.burn_in,
            acceptance: outs.iter().map(|b| b.accepted as f64 / b.proposed.max(1) as f64).collect(),
            scale: st
                .chains
                .iter()
                .map(|c| c.ln_scale.exp() * OPTIMAL_RW_SCALE * OPTIMAL_RW_SCALE / post.dim() as f64)
                .collect(),
            evaluations: spent.evaluations,
            failures: spent.failures,
        };
        st.block += 1;
        let mean_acc = diag.acceptance.iter().sum::<f64>() / diag.acceptance.len() as f64;
        progress.end(&format!(
            "block {}: {} iterations per chain done, acceptance {mean_acc:.3}{}",
            diag.block,
            st.iteration,
            if diag.burn_in { " (burn-in)" } else { "" }
        ));
        Ok((st, diag))
    }

    fn is_finished(&self, st: &MetropolisState) -> bool {
        st.iteration >= self.options.burn_in + self.options.iterations
    }

    /// The draws kept during the last block, chain after chain.
    fn step_samples(&self, st: &MetropolisState) -> SampleSet {
        let mut s = SampleSet::default();
        for ch in &st.chains {
            s.samples.extend(ch.draws.iter().cloned());
            s.ln_likelihood.extend(&ch.draws_ln_l);
            s.ln_prior.extend(&ch.draws_ln_p);
        }
        s
    }

    fn accumulates(&self) -> bool {
        true
    }

    /// `draws`: every block's [`step_samples`](Sampler::step_samples); the posterior is
    /// every chain's draws, chain after chain.
    fn finish(
        &self,
        post: &Posterior,
        st: &MetropolisState,
        blocks: &[MetropolisBlock],
        draws: &[SampleSet],
    ) -> Result<RunResult, SamplerError> {
        let n_chains = st.chains.len();
        let mut chains: Vec<Vec<Vec<f64>>> = vec![Vec::new(); n_chains];
        let mut posterior = SampleSet::default();
        for (c, chain) in chains.iter_mut().enumerate() {
            for set in draws {
                // Each block kept the same number of draws in every chain.
                let k = set.samples.len() / n_chains;
                let r = c * k..(c + 1) * k;
                chain.extend(set.samples[r.clone()].iter().cloned());
                posterior.ln_likelihood.extend(&set.ln_likelihood[r.clone()]);
                posterior.ln_prior.extend(&set.ln_prior[r]);
            }
            posterior.samples.extend(chain.iter().cloned());
        }
        let params = param_diagnostics(post.names(), &chains);
        let diagnostics = MetropolisDiagnostics {
            chains: n_chains,
            draws_per_chain: chains.first().map_or(0, |c| c.len()),
            acceptance: st.chains.iter().map(|c| c.accepted as f64 / c.proposed.max(1) as f64).collect(),
            max_rhat: params.iter().map(|p| p.rhat).fold(f64::NAN, f64::max),
            min_ess: params.iter().map(|p| p.ess).fold(f64::NAN, f64::min),
            parameters: params,
        };
        Ok(RunResult {
            sampler: self.name().into(),
            names: post.names().to_vec(),
            posterior,
            log_evidence: None,
            steps: blocks.iter().map(StepRecord::new).collect(),
            diagnostics: RunDiagnostics::new(&diagnostics),
            counts: post.counts(),
        })
    }
}

#[typetag::serde(name = "metropolis")]
impl SamplerConfig for MetropolisOptions {
    fn name(&self) -> &'static str {
        "metropolis"
    }
    fn seed(&self) -> u64 {
        self.seed
    }
    fn set_seed(&mut self, seed: u64) {
        self.seed = seed;
    }
    fn validate(&self) -> Result<(), SamplerError> {
        MetropolisOptions::validate(self)
    }
    fn check_checkpoint(&self, cp: &Checkpointing) -> Result<Option<usize>, SamplerError> {
        driver::steps_done(cp, &Metropolis::new(self.clone())?)
    }
    fn run(
        &self,
        post: &Posterior,
        checkpoint: Option<&Checkpointing>,
        progress: &dyn Progress,
        observer: &mut Observer,
    ) -> Result<RunResult, SamplerError> {
        driver::run(&Metropolis::new(self.clone())?, post, checkpoint, progress, observer)
    }
    /// Each chain's state (its covariance and Cholesky factor, d² each) and the draws kept.
    fn memory_estimate(&self, dim: usize) -> MemoryEstimate {
        let (sample, text) = sample_bytes(dim);
        let d = dim as f64;
        let c = self.chains as f64;
        let kept = (self.iterations / self.thin.max(1)) as f64;
        let chain = 3.0 * 8.0 * d * d + 8.0 * 8.0 * d + 400.0;
        let draws = c * kept * (4.0 * sample + text);
        let fields = if c * chain >= draws {
            format!("`chains` = {}", self.chains)
        } else {
            format!("`chains` × `iterations` / `thin` = {} × {} / {}", self.chains, self.iterations, self.thin)
        };
        MemoryEstimate { bytes: c * chain + draws, fields }
    }
    fn distinct_draws(&self) -> usize {
        self.chains * (self.iterations / self.thin.max(1))
    }
    fn clone_box(&self) -> Box<dyn SamplerConfig> {
        Box::new(self.clone())
    }
}

/// The mean acceptance over the chains with a finite rate (none if there is none).
impl StepReport for MetropolisBlock {
    fn summary(&self) -> StepSummary {
        let finite: Vec<f64> = self.acceptance.iter().copied().filter(|a| a.is_finite()).collect();
        StepSummary {
            index: self.block,
            exponent: None,
            acceptance: (!finite.is_empty()).then(|| crate::linalg::mean(&finite)),
            ln_s: None,
            evaluations: self.evaluations,
        }
    }
}

impl RunReport for MetropolisDiagnostics {
    fn summary(&self) -> RunSummary {
        RunSummary { chains: Some(self.chains), max_rhat: Some(self.max_rhat), ..Default::default() }
    }
}

crate::register_records!("metropolis", MetropolisBlock, MetropolisDiagnostics);
