//! The Metropolis–Hastings step that every chain takes, in TMCMC's two kernels and in the
//! Metropolis sampler: each chain proposes a move on its own random stream, the moves'
//! log-likelihoods are evaluated as one batch (so the posterior's evaluator can spread
//! them), and each move is accepted or rejected. The kernels differ only in how they
//! propose and in what they record.

use crate::target::{Target, ln_likelihood_where};
use pisces_core::batch::par_map_mut;

/// The random-walk scale 2.38/√d of a d-dimensional Gaussian target's optimal Metropolis
/// proposal (Gelman, Roberts & Gilks 1996: acceptance near 0.23 as d grows); TMCMC's
/// random-walk kernel and adaptive Metropolis start from (2.38²/d)·Σ.
pub const OPTIMAL_RW_SCALE: f64 = 2.38;

/// A chain as the step sees it: its current point.
pub(crate) trait Chain: Send {
    /// (θ, ln L(θ), ln prior(θ)), which an accepted move replaces.
    fn point(&mut self) -> (&mut Vec<f64>, &mut f64, &mut f64);
}

/// A proposed move.
pub(crate) struct Move {
    pub y: Vec<f64>,
    /// ln prior(y), finite (see [`ln_prior_inside`]).
    pub ln_prior: f64,
    /// ln q(x | y) − ln q(y | x): 0 for a symmetric proposal.
    pub ln_q: f64,
    /// The uniform draw that decides the move.
    pub u: f64,
}

/// How an evaluated move was decided.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Decision {
    /// The log acceptance ratio ln π(y) − ln π(x) + ln q(x | y) − ln q(y | x).
    pub log_alpha: f64,
    pub accepted: bool,
}

/// ln prior(y) if y is in the prior's support with a positive density; `None` means the
/// move is rejected without evaluating the likelihood.
pub(crate) fn ln_prior_inside<T: Target + ?Sized>(target: &T, y: &[f64]) -> Option<f64> {
    if !target.in_support(y) {
        return None;
    }
    let lp = target.ln_prior(y);
    (lp > f64::NEG_INFINITY).then_some(lp)
}

/// The tempered log target ln prior + q·ln L; −∞ for a zero likelihood whatever q, so that a
/// failed evaluation is never accepted (at q = 0 too).
fn ln_target(q: f64, ln_l: f64, ln_p: f64) -> f64 {
    if ln_l == f64::NEG_INFINITY { f64::NEG_INFINITY } else { ln_p + q * ln_l }
}

/// One Metropolis–Hastings step of every chain, in lockstep, on the target prior × L^q.
/// `propose(c, chain)` draws chain c's move (`None`: no move this round, or one rejected
/// without evaluation); the moves are evaluated as one batch and accepted when
/// ln u < ln π(y) − ln π(x) + ln q-ratio, which moves the chain's point. Returns each
/// chain's decision (`None` where nothing was evaluated).
pub(crate) fn step<T: Target + ?Sized, C: Chain>(
    target: &T,
    q: f64,
    chains: &mut [C],
    propose: impl Fn(usize, &mut C) -> Option<Move> + Sync + Send,
) -> Vec<Option<Decision>> {
    let moves = par_map_mut(chains, propose);
    let (points, pending): (Vec<_>, Vec<_>) =
        moves.into_iter().map(|m| m.map(|m| (m.y, (m.ln_prior, m.ln_q, m.u))).unzip()).unzip();
    let evaluated = ln_likelihood_where(target, points, &|| {});
    chains
        .iter_mut()
        .zip(evaluated)
        .zip(pending)
        .map(|((chain, e), m)| {
            let (Some((y, lly)), Some((lpy, ln_q, u))) = (e, m) else { return None };
            let (x, ll, lp) = chain.point();
            let log_alpha = ln_target(q, lly, lpy) - ln_target(q, *ll, *lp) + ln_q;
            let accepted = u.ln() < log_alpha;
            if accepted {
                *x = y;
                *ll = lly;
                *lp = lpy;
            }
            Some(Decision { log_alpha, accepted })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zero_likelihoods_are_never_accepted_and_ratios_are_tempered() {
        assert_eq!(ln_target(0.0, f64::NEG_INFINITY, -1.0), f64::NEG_INFINITY);
        assert_eq!(ln_target(0.5, -4.0, -1.0), -3.0);
        assert_eq!(ln_target(1.0, -4.0, -1.0), -5.0);
    }
}
