//! Batch evaluation: the one seam between the samplers and whatever runs the model.
//!
//! Every sampler hands its likelihood evaluations to [`Posterior`](crate::Posterior) in
//! batches (a TMCMC stage's prior draws, one Metropolis sweep over the chains, a batch of
//! exact runs for an emulator); the posterior passes them to its [`Evaluator`]. The
//! default, [`Threads`], runs them in the current rayon pool; the `pisces` binary's MPI
//! backend sends them to other processes. A backend only decides *where* each point is
//! evaluated: results come back in input order and each is a pure function of its point,
//! so the output does not depend on the backend, the number of threads or of processes.
//! Counting evaluations and turning failures into ln L = −∞ stay in the posterior.

use crate::{Likelihood, ModelError};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// What a batch asks for at each point.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Quantity {
    /// ln L(θ) of the full parameter vector: one value.
    LnLikelihood,
    /// The expensive part at the model parameters: [`Factored::outputs`](crate::Factored::outputs),
    /// or `[ln L]` for a likelihood without a split.
    ModelOutputs,
}

/// One point's raw result: its values (one for ln L), or why the evaluation failed.
pub type Outcome = Result<Vec<f64>, ModelError>;

/// Evaluate `what` at `x` in this process. A panicking model is a failed evaluation (its
/// message kept), never the end of the run.
pub fn evaluate(lik: &dyn Likelihood, what: Quantity, x: &[f64]) -> Outcome {
    let run = || match what {
        Quantity::LnLikelihood => lik.ln_likelihood(x).map(|v| vec![v]),
        Quantity::ModelOutputs => match lik.factored() {
            Some(f) => f.outputs(x),
            None => lik.ln_likelihood(x).map(|v| vec![v]),
        },
    };
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(run)).unwrap_or_else(|p| {
        let msg = p
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| p.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "no message".into());
        Err(ModelError::Evaluation(format!("the model panicked: {msg}")))
    })
}

/// What an [`Evaluator`] calls as each point finishes: its index in the batch and its outcome.
pub type Done<'a> = dyn Fn(usize, &Outcome) + Sync + 'a;

/// Runs batches of evaluations: the backend behind [`Posterior`](crate::Posterior).
pub trait Evaluator: Send + Sync + std::fmt::Debug {
    /// [`evaluate`] `what` at every point, results in input order; `done(i, outcome)` is
    /// called once per finished point (from any thread) with its index in `points`, for
    /// progress and the [run journal](crate::journal). A backend may evaluate copies of
    /// `lik` built from the same configuration (other processes).
    fn evaluate_batch(&self, lik: &dyn Likelihood, what: Quantity, points: &[Vec<f64>], done: &Done) -> Vec<Outcome>;
}

/// The default backend: the current rayon pool.
#[derive(Debug, Clone, Copy, Default)]
pub struct Threads;

impl Evaluator for Threads {
    fn evaluate_batch(&self, lik: &dyn Likelihood, what: Quantity, points: &[Vec<f64>], done: &Done) -> Vec<Outcome> {
        points
            .par_iter()
            .enumerate()
            .map(|(i, x)| {
                let o = evaluate(lik, what, x);
                done(i, &o);
                o
            })
            .collect()
    }
}

/// `f(i)` for i in 0..n in the current rayon pool, collected in index order: for a
/// sampler's own work that runs no model (emulator predictions).
pub fn par_map<T: Send, F: Fn(usize) -> T + Sync + Send>(n: usize, f: F) -> Vec<T> {
    (0..n).into_par_iter().map(f).collect()
}

/// `f(i, &mut items[i])` for every item in the current rayon pool, results in index order
/// (per-chain proposals and acceptances, each chain with its own random stream).
pub fn par_map_mut<T: Send, R: Send, F: Fn(usize, &mut T) -> R + Sync + Send>(items: &mut [T], f: F) -> Vec<R> {
    items.par_iter_mut().enumerate().map(|(i, t)| f(i, t)).collect()
}
