//! Batch evaluation: the one seam between the samplers and whatever runs the model.
//!
//! Every sampler hands its likelihood evaluations to [`Posterior`](crate::Posterior) in
//! batches (a TMCMC stage's prior draws, one Metropolis sweep over the chains, a batch of
//! exact runs for an emulator); the posterior passes them to its [`Evaluator`]. The
//! default, [`Threads`], runs them in the current rayon pool ([`Concurrent`], on threads of
//! its own, for a likelihood that asks for more in flight); the `pisces` binary's MPI
//! backend sends them to other processes. A backend only decides *where* each point is
//! evaluated: results come back in input order and each is a pure function of its point,
//! so the output does not depend on the backend, the number of threads or of processes.
//! Counting, the run journal and panic containment are layers above the backend
//! ([`layers`](crate::layers)); the backend is chosen in one place, [`backend_for`].

use crate::{Likelihood, ModelError};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicUsize, Ordering};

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

/// Evaluate `what` at `x` in this process (what a backend does for each point). A model's
/// panic is not caught here: the [`Contained`](crate::layers::Contained) layer above the
/// backend, or [`PanicSafe`](crate::layers::PanicSafe) for a lone call, turns it into a
/// failed evaluation.
pub fn evaluate(lik: &dyn Likelihood, what: Quantity, x: &[f64]) -> Outcome {
    match what {
        Quantity::LnLikelihood => lik.ln_likelihood(x).map(|v| vec![v]),
        Quantity::ModelOutputs => match lik.factored() {
            Some(f) => f.outputs(x),
            None => lik.ln_likelihood(x).map(|v| vec![v]),
        },
    }
}

/// The backend for `lik`, chosen in this one place: [`Concurrent`] for a likelihood that
/// asks for its own number of evaluations in flight (a remote model), [`Whole`] for one
/// that evaluates whole batches itself (a vectorised or GPU model), else [`Threads`]. A
/// process with other resources (MPI ranks) replaces it with
/// [`Posterior::set_evaluator`](crate::Posterior::set_evaluator).
pub fn backend_for(lik: &dyn Likelihood) -> Box<dyn Evaluator> {
    match lik.concurrency() {
        Some(workers) => Box::new(Concurrent { workers }),
        None if lik.batched() => Box::new(Whole),
        None => Box::new(Threads),
    }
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

/// The whole batch in one call to the likelihood's own
/// [`evaluate_batch`](Likelihood::evaluate_batch), for a model that
/// [evaluates batches](crate::ForwardModel::batched) itself (vectorised over points, on a
/// GPU); `done` is called for every point when the batch is back.
#[derive(Debug, Clone, Copy, Default)]
pub struct Whole;

impl Evaluator for Whole {
    fn evaluate_batch(&self, lik: &dyn Likelihood, what: Quantity, points: &[Vec<f64>], done: &Done) -> Vec<Outcome> {
        let outs = lik.evaluate_batch(what, points);
        for (i, o) in outs.iter().enumerate() {
            done(i, o);
        }
        outs
    }
}

/// A fixed number of evaluations in flight, on scoped threads of their own (not the rayon
/// pool): for models that wait on something else (a server, a cluster) rather than a core,
/// so that more of them can run at once than there are threads. Each worker takes the next
/// point index from a shared counter; results come back in input order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Concurrent {
    /// Most evaluations at once (0 is taken as 1).
    pub workers: usize,
}

impl Evaluator for Concurrent {
    fn evaluate_batch(&self, lik: &dyn Likelihood, what: Quantity, points: &[Vec<f64>], done: &Done) -> Vec<Outcome> {
        let workers = self.workers.clamp(1, points.len().max(1));
        let one = |i: usize| {
            let o = evaluate(lik, what, &points[i]);
            done(i, &o);
            o
        };
        if workers == 1 {
            return (0..points.len()).map(one).collect();
        }
        let next = AtomicUsize::new(0);
        let mut slots: Vec<Option<Outcome>> = (0..points.len()).map(|_| None).collect();
        std::thread::scope(|s| {
            let handles: Vec<_> = (0..workers)
                .map(|_| {
                    s.spawn(|| {
                        let mut mine = Vec::new();
                        loop {
                            let i = next.fetch_add(1, Ordering::Relaxed);
                            if i >= points.len() {
                                return mine;
                            }
                            mine.push((i, one(i)));
                        }
                    })
                })
                .collect();
            for h in handles {
                // A model's panic is caught above the backend (`Contained`); one that
                // reaches here is passed on.
                let mine = h.join().unwrap_or_else(|p| std::panic::resume_unwind(p));
                for (i, o) in mine {
                    slots[i] = Some(o);
                }
            }
        });
        slots.into_iter().map(|o| o.expect("every point is taken by one worker")).collect()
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

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Mutex;
    use std::time::Duration;

    /// ln L = −x after a short wait, recording how many calls overlap; x = 3 panics and
    /// x = 5 fails.
    #[derive(Debug, Default)]
    struct Slow {
        now: AtomicUsize,
        peak: AtomicUsize,
    }

    impl Likelihood for Slow {
        fn param_names(&self) -> Vec<String> {
            vec!["x".into()]
        }
        fn ln_likelihood(&self, t: &[f64]) -> Result<f64, ModelError> {
            let n = self.now.fetch_add(1, Ordering::SeqCst) + 1;
            self.peak.fetch_max(n, Ordering::SeqCst);
            std::thread::sleep(Duration::from_millis(30));
            self.now.fetch_sub(1, Ordering::SeqCst);
            match t[0] {
                3.0 => panic!("three"),
                5.0 => Err(ModelError::Evaluation("five".into())),
                x => Ok(-x),
            }
        }
    }

    #[test]
    fn concurrent_keeps_input_order_and_bounds_what_is_in_flight() {
        let points: Vec<Vec<f64>> = (0..24).map(|i| vec![i as f64]).collect();
        for workers in [1, 4, 8] {
            let lik = Slow::default();
            let calls = Mutex::new(vec![0; points.len()]);
            let outs = crate::layers::Contained(Concurrent { workers }).evaluate_batch(
                &lik,
                Quantity::LnLikelihood,
                &points,
                &|i, o| {
                    assert_eq!(o.is_ok(), i != 3 && i != 5);
                    calls.lock().unwrap()[i] += 1;
                },
            );
            assert_eq!(*calls.lock().unwrap(), vec![1; points.len()], "done once per point");
            for (i, o) in outs.iter().enumerate() {
                match (i, o) {
                    (3, Err(ModelError::Evaluation(m))) => assert!(m.contains("three"), "{m}"),
                    (5, Err(e)) => assert_eq!(e, &ModelError::Evaluation("five".into())),
                    (_, Ok(v)) => assert_eq!(v, &vec![-(i as f64)]),
                    _ => panic!("point {i}: {o:?}"),
                }
            }
            // The workers sleep, not compute: all of them overlap even on one core.
            assert_eq!(lik.peak.load(Ordering::SeqCst), workers, "{workers} workers");
        }
        // An empty batch and more workers than points.
        let lik = Slow::default();
        assert!(Concurrent { workers: 4 }.evaluate_batch(&lik, Quantity::LnLikelihood, &[], &|_, _| {}).is_empty());
        let outs = Concurrent { workers: 9 }.evaluate_batch(&lik, Quantity::ModelOutputs, &points[..2], &|_, _| {});
        assert_eq!(outs, vec![Ok(vec![-0.0]), Ok(vec![-1.0])]);
    }
}
