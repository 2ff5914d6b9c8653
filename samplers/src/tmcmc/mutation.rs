//! The mutation kernels: the adaptive kernel (independent and random-walk proposals per
//! resampled copy, sweeps until decorrelated) and the paper's random-walk chains.

use super::{Kernel, TmcmcOptions, TmcmcState};
use crate::linalg::Cholesky;
use crate::mh;
use crate::mixture::Mixture;
use crate::sampler::Progress;
use crate::target::Target;
use pisces_core::rng::{Stream, stream};
use rand::RngExt;

/// Adaptive kernel: acceptance rate the random-walk scale is steered to between stages.
pub(super) const WALK_ACCEPTANCE: f64 = 0.3;
/// Adaptive kernel, a stage started over with look-ahead proposals: its exponent is chosen
/// for this fraction of `target_cov` (gentler stages give the mutation more sweeps per
/// unit of tempering).
pub(super) const LOOKAHEAD_COV: f64 = 0.7;
/// Adaptive kernel, a stage started over with look-ahead proposals: its sweeps continue to
/// this fraction of `decorrelation` (0.2 at the default 0.25: on the funnel of
/// docs/evidence.md, 0.25 there left ln Z 0.33 low in the ln s parametrisation, 0.2 0.10).
pub(super) const LOOKAHEAD_DECORRELATION: f64 = 0.8;

/// How a stage's mutation went.
pub(super) struct Mixing {
    pub(super) steps: usize,
    pub(super) correlation: f64,
    pub(super) acc_ind: f64,
    pub(super) acc_rw: f64,
}

/// One chain's kept states and its move counts.
pub(super) struct ChainOut {
    pub(super) samples: Vec<Vec<f64>>,
    pub(super) ln_l: Vec<f64>,
    pub(super) ln_p: Vec<f64>,
    pub(super) accepted: u64,
    pub(super) proposed: u64,
    pub(super) outside: u64,
}

/// The proposal scale b of the next stage: with the paper's kernel and `adapt_scale`,
/// ln b ← ln b + 2(acceptance − `target_acceptance`); with the adaptive kernel the
/// random-walk scale follows its acceptance towards `WALK_ACCEPTANCE`.
pub(super) fn next_scale(o: &TmcmcOptions, b: f64, acceptance: f64, mix: &Mixing) -> f64 {
    match o.kernel {
        Kernel::Paper if o.adapt_scale => (b * (2.0 * (acceptance - o.target_acceptance)).exp()).clamp(1e-3, 10.0),
        Kernel::Paper => b,
        Kernel::Adaptive if mix.acc_rw.is_finite() => {
            (b * (2.0 * (mix.acc_rw - WALK_ACCEPTANCE)).exp()).clamp(1e-3, 10.0)
        }
        Kernel::Adaptive => b,
    }
}

/// A resampled copy moved by the adaptive kernel.
struct Chain {
    x: Vec<f64>,
    ll: f64,
    lp: f64,
    rng: Stream,
    /// Proposed and accepted independent moves, proposed and accepted random-walk
    /// moves, moves outside the support.
    counts: [u64; 5],
    /// Where this round's move is counted: 0 independent, 2 random walk.
    slot: usize,
}
impl mh::Chain for Chain {
    fn point(&mut self) -> (&mut Vec<f64>, &mut f64, &mut f64) {
        (&mut self.x, &mut self.ll, &mut self.lp)
    }
}

/// The adaptive kernel: every resampled copy c (starting at `starts[c]`) is its own chain
/// with stream (seed, stage, c). Sweeps of one Metropolis step per chain, each step an
/// independent proposal from the mixture `ind` with probability `independent_fraction`,
/// else a random-walk step with covariance `rw`, until every parameter's correlation
/// between the chains' starts and current states is at most `decorrelation` (the option's,
/// or less on a look-ahead stage), at most `max_steps` sweeps. `Err(acceptance)` if
/// `give_up_below` is given and the first sweep's independent proposals were accepted less
/// often than that.
#[allow(clippy::too_many_arguments)]
pub(super) fn mutate_adaptive<T: Target + ?Sized>(
    post: &T,
    o: &TmcmcOptions,
    (ind, rw): (&Mixture, &Cholesky),
    (q, decorrelation): (f64, f64),
    st: &TmcmcState,
    starts: &[usize],
    stage: u64,
    give_up_below: Option<f64>,
    progress: &dyn Progress,
) -> Result<(Vec<ChainOut>, Mixing), f64> {
    let mut chains: Vec<Chain> = starts
        .iter()
        .enumerate()
        .map(|(c, &k)| Chain {
            x: st.samples[k].clone(),
            ll: st.ln_likelihood[k],
            lp: st.ln_prior[k],
            rng: stream(o.seed, stage, c as u64),
            counts: [0; 5],
            slot: 0,
        })
        .collect();
    let d = post.dim();
    let n = chains.len();
    let x0: Vec<Vec<f64>> = chains.iter().map(|c| c.x.clone()).collect();
    let mut steps = 0;
    let mut corr = 1.0;
    while steps < o.max_steps {
        let decisions = mh::step(post, q, &mut chains, |_, c| {
            let pick: f64 = c.rng.random();
            let independent = pick < o.independent_fraction;
            let (y, ln_q) = if independent {
                let (y, _) = ind.sample(&mut c.rng);
                let ln_q = ind.ln_pdf(&c.x) - ind.ln_pdf(&y);
                (y, ln_q)
            } else {
                (rw.sample(&c.x, &mut c.rng), 0.0)
            };
            let u: f64 = c.rng.random();
            c.slot = if independent { 0 } else { 2 };
            c.counts[c.slot] += 1;
            let Some(ln_prior) = mh::ln_prior_inside(post, &y) else {
                c.counts[4] += 1;
                return None;
            };
            Some(mh::Move { y, ln_prior, ln_q, u })
        });
        for (c, d) in chains.iter_mut().zip(decisions) {
            if d.is_some_and(|d| d.accepted) {
                c.counts[c.slot + 1] += 1;
            }
        }
        steps += 1;
        if let Some(min) = give_up_below
            && steps == 1
        {
            let (p, a) = chains.iter().fold((0u64, 0u64), |(p, a), c| (p + c.counts[0], a + c.counts[1]));
            if p > 0 && (a as f64) < min * p as f64 {
                return Err(a as f64 / p as f64);
            }
        }
        corr = start_correlation(&x0, &chains, d);
        if corr <= decorrelation {
            break;
        }
    }
    progress.advance(n as u64);
    let mut tot = [0u64; 5];
    for c in &chains {
        for (t, v) in tot.iter_mut().zip(&c.counts) {
            *t += v;
        }
    }
    let rate = |a: u64, p: u64| if p > 0 { a as f64 / p as f64 } else { f64::NAN };
    let mix = Mixing { steps, correlation: corr, acc_ind: rate(tot[1], tot[0]), acc_rw: rate(tot[3], tot[2]) };
    let outs = chains
        .into_iter()
        .map(|c| ChainOut {
            samples: vec![c.x],
            ln_l: vec![c.ll],
            ln_p: vec![c.lp],
            accepted: c.counts[1] + c.counts[3],
            proposed: c.counts[0] + c.counts[2],
            outside: c.counts[4],
        })
        .collect();
    Ok((outs, mix))
}

/// Largest |correlation| between start and current value over the `d` parameters.
fn start_correlation(x0: &[Vec<f64>], chains: &[Chain], d: usize) -> f64 {
    let n = chains.len();
    let mut corr = 0.0f64;
    for j in 0..d {
        let (m0, m1) =
            (x0.iter().map(|x| x[j]).sum::<f64>() / n as f64, chains.iter().map(|c| c.x[j]).sum::<f64>() / n as f64);
        let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
        for (a, c) in x0.iter().zip(chains) {
            let (p, r) = (a[j] - m0, c.x[j] - m1);
            sxy += p * r;
            sxx += p * p;
            syy += r * r;
        }
        if sxx > 0.0 && syy > 0.0 {
            corr = corr.max((sxy / (sxx * syy).sqrt()).abs());
        }
    }
    corr
}

/// The paper's kernel: from each start `(k, len)` (chain c with stream (seed, stage, c)) a
/// random-walk Metropolis chain of `burn_in + len` steps with proposal `chol`, keeping the
/// last `len` states. The chains advance in lockstep, one step each per round, so that
/// every round's evaluations form one batch.
#[allow(clippy::too_many_arguments)]
pub(super) fn run_chains<T: Target + ?Sized>(
    post: &T,
    chol: &Cholesky,
    q: f64,
    st: &TmcmcState,
    starts: &[(usize, usize)],
    o: &TmcmcOptions,
    stage: u64,
    progress: &dyn Progress,
) -> Vec<ChainOut> {
    struct Walker {
        x: Vec<f64>,
        ll: f64,
        lp: f64,
        rng: Stream,
        steps: usize,
        out: ChainOut,
    }
    impl mh::Chain for Walker {
        fn point(&mut self) -> (&mut Vec<f64>, &mut f64, &mut f64) {
            (&mut self.x, &mut self.ll, &mut self.lp)
        }
    }
    let mut walkers: Vec<Walker> = starts
        .iter()
        .enumerate()
        .map(|(c, &(k, len))| Walker {
            x: st.samples[k].clone(),
            ll: st.ln_likelihood[k],
            lp: st.ln_prior[k],
            rng: stream(o.seed, stage, c as u64),
            steps: o.burn_in + len,
            out: ChainOut {
                samples: Vec::with_capacity(len),
                ln_l: Vec::with_capacity(len),
                ln_p: Vec::with_capacity(len),
                accepted: 0,
                proposed: 0,
                outside: 0,
            },
        })
        .collect();
    let rounds = walkers.iter().map(|w| w.steps).max().unwrap_or(0);
    for it in 0..rounds {
        let decisions = mh::step(post, q, &mut walkers, |_, w| {
            if it >= w.steps {
                return None;
            }
            let y = chol.sample(&w.x, &mut w.rng);
            let u: f64 = w.rng.random();
            w.out.proposed += 1;
            let Some(ln_prior) = mh::ln_prior_inside(post, &y) else {
                w.out.outside += 1;
                return None;
            };
            Some(mh::Move { y, ln_prior, ln_q: 0.0, u })
        });
        let mut kept = 0;
        for (w, d) in walkers.iter_mut().zip(decisions) {
            if it >= w.steps {
                continue;
            }
            if d.is_some_and(|d| d.accepted) {
                w.out.accepted += 1;
            }
            if it >= o.burn_in {
                w.out.samples.push(w.x.clone());
                w.out.ln_l.push(w.ll);
                w.out.ln_p.push(w.lp);
                kept += 1;
            }
        }
        progress.advance(kept);
    }
    walkers.into_iter().map(|w| w.out).collect()
}
