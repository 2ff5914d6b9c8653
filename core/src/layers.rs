//! Evaluation as layers: what happens to a batch between a sampler and the backend that
//! runs the model, one [`Evaluator`] decorator per idea.
//!
//! [`Posterior`](crate::Posterior) stacks them over its backend ([`Stack`]):
//!
//! ```text
//! Counted        counts every point, checks each result (error, panic, NaN ln L, non-finite
//!                output) and tallies failures by reason; notes an unavailable model
//!  └ Journaled   answers points of the run journal, records slow new ones as they finish
//!     └ Contained  a panicking model is a failed evaluation, never the end of the run
//!        └ backend  Threads, Concurrent, Whole, MPI ranks (batch.rs, the binary's mpi)
//! ```
//!
//! Each layer passes the batch on in input order and leaves every result a function of its
//! point alone, so the stack keeps the backend's determinism contract.

use crate::batch::{Done, Evaluator, Outcome, Quantity};
use crate::failures::Failures;
use crate::journal::Journal;
use crate::{EvalCounts, Factored, Likelihood, ModelError};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, RwLock};
use std::time::Instant;

/// The posterior's layers over a backend.
pub type Stack = Counted<Journaled<Contained<Box<dyn Evaluator>>>>;

/// The layers over `backend`, with nothing counted and no journal attached.
pub fn stack(backend: Box<dyn Evaluator>) -> Stack {
    Counted::new(Journaled::new(Contained(backend)))
}

impl Evaluator for Box<dyn Evaluator> {
    fn evaluate_batch(&self, lik: &dyn Likelihood, what: Quantity, points: &[Vec<f64>], done: &Done) -> Vec<Outcome> {
        self.as_ref().evaluate_batch(lik, what, points, done)
    }
}

/// The inner evaluator's results, checked to be one per point (a backend's bug, not a
/// model's failure: it ends the run).
fn one_per_point(outs: Vec<Outcome>, points: &[Vec<f64>]) -> Vec<Outcome> {
    assert_eq!(outs.len(), points.len(), "the evaluator returned a result per point");
    outs
}

// ---------------------------------------------------------------------------------------
// Contained

/// Panic containment: the backend sees the likelihood through [`PanicSafe`], so a model
/// that panics gives a failed evaluation with its message.
#[derive(Debug)]
pub struct Contained<E>(pub E);

impl<E: Evaluator> Evaluator for Contained<E> {
    fn evaluate_batch(&self, lik: &dyn Likelihood, what: Quantity, points: &[Vec<f64>], done: &Done) -> Vec<Outcome> {
        one_per_point(self.0.evaluate_batch(&PanicSafe::new(lik), what, points, done), points)
    }
}

/// A likelihood whose panics are failed evaluations (`ModelError::Evaluation("the model
/// panicked: …")`); everything else is the wrapped one's. For a process that evaluates
/// points outside a [`Stack`] (an MPI worker).
pub struct PanicSafe<'a> {
    lik: &'a dyn Likelihood,
    factored: Option<PanicSafeFactored<'a>>,
}

struct PanicSafeFactored<'a>(&'a dyn Factored);

impl<'a> PanicSafe<'a> {
    pub fn new(lik: &'a dyn Likelihood) -> Self {
        PanicSafe { lik, factored: lik.factored().map(PanicSafeFactored) }
    }
}

impl std::fmt::Debug for PanicSafe<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_tuple("PanicSafe").field(&self.lik).finish()
    }
}

/// `run()`, or its panic as a failed evaluation.
fn contain<T>(run: impl FnOnce() -> Result<T, ModelError>) -> Result<T, ModelError> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(run)).unwrap_or_else(|p| Err(panicked(p)))
}

/// `run()` for a batch of `n`, or its panic as the failure of every point.
fn contain_batch(n: usize, run: impl FnOnce() -> Vec<Outcome>) -> Vec<Outcome> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(run)).unwrap_or_else(|p| vec![Err(panicked(p)); n])
}

fn panicked(p: Box<dyn std::any::Any + Send>) -> ModelError {
    let msg = p
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| p.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "no message".into());
    ModelError::Evaluation(format!("the model panicked: {msg}"))
}

impl Likelihood for PanicSafe<'_> {
    fn param_names(&self) -> Vec<String> {
        self.lik.param_names()
    }
    fn ln_likelihood(&self, theta: &[f64]) -> Result<f64, ModelError> {
        contain(|| self.lik.ln_likelihood(theta))
    }
    fn factored(&self) -> Option<&dyn Factored> {
        self.factored.as_ref().map(|f| f as &dyn Factored)
    }
    fn concurrency(&self) -> Option<usize> {
        self.lik.concurrency()
    }
    fn batched(&self) -> bool {
        self.lik.batched()
    }
    fn code_path(&self) -> Option<&'static str> {
        self.lik.code_path()
    }
    /// A panic of the batch fails every point of it.
    fn evaluate_batch(&self, what: Quantity, points: &[Vec<f64>]) -> Vec<Outcome> {
        contain_batch(points.len(), || self.lik.evaluate_batch(what, points))
    }
}

impl Factored for PanicSafeFactored<'_> {
    fn n_model(&self) -> usize {
        self.0.n_model()
    }
    fn n_outputs(&self) -> usize {
        self.0.n_outputs()
    }
    fn outputs(&self, model_params: &[f64]) -> Result<Vec<f64>, ModelError> {
        contain(|| self.0.outputs(model_params))
    }
    fn outputs_batch(&self, model_params: &[Vec<f64>]) -> Vec<Result<Vec<f64>, ModelError>> {
        contain_batch(model_params.len(), || self.0.outputs_batch(model_params))
    }
    fn ln_likelihood_given(&self, outputs: &[f64], rest: &[f64]) -> f64 {
        self.0.ln_likelihood_given(outputs, rest)
    }
    fn ln_likelihood_error(&self, outputs: &[f64], sd: &[f64], rest: &[f64]) -> f64 {
        self.0.ln_likelihood_error(outputs, sd, rest)
    }
}

// ---------------------------------------------------------------------------------------
// Journaled

/// Evaluations are journaled while a batch takes at least this long per finished point
/// (wall time): a write costs a few microseconds, so cheap models are not journaled.
const JOURNAL_MIN_SECONDS: f64 = 1e-4;

/// The run journal: while one is attached, journaled points are answered from it (an
/// evaluation is a pure function of its point) and the rest go to the inner evaluator,
/// each successful one recorded as it finishes if the batch is slow enough to be worth it.
#[derive(Debug)]
pub struct Journaled<E> {
    inner: E,
    journal: RwLock<Option<Arc<Journal>>>,
}

impl<E> Journaled<E> {
    pub fn new(inner: E) -> Self {
        Journaled { inner, journal: RwLock::new(None) }
    }
    /// Attach `journal` (`None`: detach).
    pub fn set_journal(&self, journal: Option<Arc<Journal>>) {
        *self.journal.write().unwrap_or_else(|p| p.into_inner()) = journal;
    }
    pub fn inner_mut(&mut self) -> &mut E {
        &mut self.inner
    }
}

impl<E: Evaluator> Evaluator for Journaled<E> {
    fn evaluate_batch(&self, lik: &dyn Likelihood, what: Quantity, points: &[Vec<f64>], done: &Done) -> Vec<Outcome> {
        let journal = self.journal.read().unwrap_or_else(|p| p.into_inner()).clone();
        let Some(journal) = journal else {
            return one_per_point(self.inner.evaluate_batch(lik, what, points, done), points);
        };
        let mut outs: Vec<Option<Outcome>> = if journal.is_empty() {
            (0..points.len()).map(|_| None).collect()
        } else {
            points.iter().map(|x| journal.get(what, x).map(Ok)).collect()
        };
        let missing: Vec<usize> = (0..points.len()).filter(|&i| outs[i].is_none()).collect();
        for (i, o) in outs.iter().enumerate() {
            if let Some(o) = o {
                done(i, o);
            }
        }
        if !missing.is_empty() {
            let picked: Vec<Vec<f64>>;
            let xs: &[Vec<f64>] = if missing.len() == points.len() {
                points
            } else {
                picked = missing.iter().map(|&i| points[i].clone()).collect();
                &picked
            };
            let start = Instant::now();
            let finished = AtomicU64::new(0);
            let new = self.inner.evaluate_batch(lik, what, xs, &|i, o| {
                let k = finished.fetch_add(1, Ordering::Relaxed) + 1;
                if let Ok(v) = o
                    && start.elapsed().as_secs_f64() >= JOURNAL_MIN_SECONDS * k as f64
                {
                    journal.record(what, &xs[i], v);
                }
                done(missing[i], o);
            });
            for (i, o) in missing.into_iter().zip(one_per_point(new, xs)) {
                outs[i] = Some(o);
            }
        }
        outs.into_iter().map(|o| o.expect("every point answered")).collect()
    }
}

// ---------------------------------------------------------------------------------------
// Counted

/// Counting and checking: every point is an evaluation; a result that is an error, a NaN
/// or wrong-length ln L, or a model output that is not finite is a failure, tallied by
/// reason and passed on as an `Err`. The first [`ModelError::Unavailable`] is kept: the
/// sampler driver stops the run on it.
#[derive(Debug)]
pub struct Counted<E> {
    inner: E,
    evaluations: AtomicU64,
    failures: AtomicU64,
    failed: Mutex<Failures>,
    unavailable: Mutex<Option<String>>,
}

impl<E> Counted<E> {
    pub fn new(inner: E) -> Self {
        Counted {
            inner,
            evaluations: AtomicU64::new(0),
            failures: AtomicU64::new(0),
            failed: Mutex::new(Failures::default()),
            unavailable: Mutex::new(None),
        }
    }
    pub fn inner(&self) -> &E {
        &self.inner
    }
    pub fn inner_mut(&mut self) -> &mut E {
        &mut self.inner
    }
    /// Evaluations and failures so far.
    pub fn counts(&self) -> EvalCounts {
        EvalCounts {
            evaluations: self.evaluations.load(Ordering::Relaxed),
            failures: self.failures.load(Ordering::Relaxed),
        }
    }
    /// Restore counts (when resuming from a checkpoint).
    pub fn set_counts(&self, c: EvalCounts) {
        self.evaluations.store(c.evaluations, Ordering::Relaxed);
        self.failures.store(c.failures, Ordering::Relaxed);
    }
    /// The failures of this process so far: the first one's message and a count per reason.
    pub fn failures(&self) -> Failures {
        self.failed.lock().unwrap_or_else(|p| p.into_inner()).clone()
    }
    /// Why the model was unavailable, if an evaluation found it so.
    pub fn unavailable(&self) -> Option<String> {
        self.unavailable.lock().unwrap_or_else(|p| p.into_inner()).clone()
    }

    /// Count one failure with message `msg`.
    fn record(&self, msg: &str) {
        self.failures.fetch_add(1, Ordering::Relaxed);
        self.failed.lock().unwrap_or_else(|p| p.into_inner()).record(msg);
    }

    fn fail(&self, msg: String) -> Outcome {
        self.record(&msg);
        Err(ModelError::Evaluation(msg))
    }

    /// One result checked: a good one passes, a bad one is counted and becomes an `Err`.
    fn check(&self, what: Quantity, o: Outcome) -> Outcome {
        match (what, o) {
            (Quantity::LnLikelihood, Ok(v)) if v.len() == 1 && !v[0].is_nan() => Ok(v),
            (Quantity::LnLikelihood, Ok(v)) if v.len() == 1 => self.fail("log-likelihood is NaN".into()),
            (Quantity::LnLikelihood, Ok(v)) => {
                self.fail(format!("{} values where one log-likelihood was expected", v.len()))
            }
            (Quantity::ModelOutputs, Ok(v)) => match v.iter().find(|x| !x.is_finite()) {
                None => Ok(v),
                Some(bad) => self.fail(format!("non-finite value {bad}")),
            },
            (_, Err(e)) => {
                if let ModelError::Unavailable(m) = &e {
                    let mut u = self.unavailable.lock().unwrap_or_else(|p| p.into_inner());
                    if u.is_none() {
                        *u = Some(m.clone());
                    }
                }
                self.record(&e.to_string());
                Err(e)
            }
        }
    }
}

impl<E: Evaluator> Evaluator for Counted<E> {
    fn evaluate_batch(&self, lik: &dyn Likelihood, what: Quantity, points: &[Vec<f64>], done: &Done) -> Vec<Outcome> {
        self.evaluations.fetch_add(points.len() as u64, Ordering::Relaxed);
        let outs = one_per_point(self.inner.evaluate_batch(lik, what, points, done), points);
        outs.into_iter().map(|o| self.check(what, o)).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::batch::{Concurrent, Threads, Whole};

    /// ln L = −x; x = 3 panics, x = 5 fails, x = 7 is NaN, x = 9 is unavailable.
    #[derive(Debug)]
    struct Picky {
        batched: bool,
    }

    impl Likelihood for Picky {
        fn param_names(&self) -> Vec<String> {
            vec!["x".into()]
        }
        fn ln_likelihood(&self, t: &[f64]) -> Result<f64, ModelError> {
            match t[0] {
                3.0 => panic!("three"),
                5.0 => Err(ModelError::Evaluation("five".into())),
                7.0 => Ok(f64::NAN),
                9.0 => Err(ModelError::Unavailable("gone".into())),
                x => Ok(-x),
            }
        }
        fn batched(&self) -> bool {
            self.batched
        }
    }

    fn points() -> Vec<Vec<f64>> {
        (0..12).map(|i| vec![i as f64]).collect()
    }

    /// Every backend under the layers gives the same results, counts and tally: the
    /// panic contained with its message, NaN and errors failures, unavailability noted.
    #[test]
    fn the_stack_contains_checks_and_counts_on_every_backend() {
        let backends: Vec<(Box<dyn Evaluator>, bool)> =
            vec![(Box::new(Threads), false), (Box::new(Concurrent { workers: 3 }), false), (Box::new(Whole), true)];
        for (backend, batched) in backends {
            let name = format!("{backend:?}");
            let s = stack(backend);
            let lik = Picky { batched };
            let done = AtomicU64::new(0);
            let outs = s.evaluate_batch(&lik, Quantity::LnLikelihood, &points(), &|_, _| {
                done.fetch_add(1, Ordering::Relaxed);
            });
            assert_eq!(done.load(Ordering::Relaxed), 12, "{name}");
            for (i, o) in outs.iter().enumerate() {
                match (i, o) {
                    (3, Err(ModelError::Evaluation(m))) if !batched => assert!(m.contains("panicked: three"), "{m}"),
                    (5 | 7 | 9, Err(_)) => {}
                    (_, Err(ModelError::Evaluation(m))) if batched => assert!(m.contains("panicked: three"), "{m}"),
                    (_, Ok(v)) => assert_eq!(v, &vec![-(i as f64)], "{name}"),
                    _ => panic!("{name}: point {i}: {o:?}"),
                }
            }
            let c = s.counts();
            assert_eq!(c.evaluations, 12, "{name}");
            assert_eq!(s.unavailable().as_deref(), if batched { None } else { Some("gone") }, "{name}");
            let f = s.failures();
            if !batched {
                assert_eq!(c.failures, 4, "{name}");
                assert_eq!(f.total(), 4, "{name}: {f}");
                assert!(f.by_reason.contains_key("log-likelihood is NaN"), "{name}: {f}");
            } else {
                // The default batch loops over the points; its panic at x = 3 fails all 12.
                assert_eq!(c.failures, 12, "{name}");
            }
        }
    }

    #[test]
    fn counts_are_restored_and_non_finite_outputs_fail() {
        let s = stack(Box::new(Threads));
        s.set_counts(EvalCounts { evaluations: 40, failures: 2 });
        let outs =
            s.evaluate_batch(&Picky { batched: false }, Quantity::ModelOutputs, &[vec![1.0], vec![7.0]], &|_, _| {});
        assert_eq!(outs[0], Ok(vec![-1.0]));
        assert!(matches!(&outs[1], Err(ModelError::Evaluation(m)) if m == "non-finite value NaN"), "{outs:?}");
        assert_eq!(s.counts(), EvalCounts { evaluations: 42, failures: 3 });
    }

    /// A journaled point is answered without running the model; a new slow one recorded.
    #[test]
    fn the_journal_answers_and_records() {
        let dir = tempfile::tempdir().unwrap();
        let j = Arc::new(Journal::open(&dir.path().join("j"), "fp", false).unwrap());
        j.record(Quantity::LnLikelihood, &[3.0], &[-30.0]);
        let s = stack(Box::new(Threads));
        s.inner().set_journal(Some(j.clone()));
        let seen = Mutex::new(vec![]);
        let outs =
            s.evaluate_batch(&Picky { batched: false }, Quantity::LnLikelihood, &[vec![1.0], vec![3.0]], &|i, _| {
                seen.lock().unwrap().push(i)
            });
        // x = 3 would panic: the journal's value is used instead.
        assert_eq!(outs, vec![Ok(vec![-1.0]), Ok(vec![-30.0])]);
        let mut seen = seen.into_inner().unwrap();
        seen.sort();
        assert_eq!(seen, vec![0, 1], "done is called with batch indices, journaled ones too");
        assert_eq!(s.counts().evaluations, 2, "journaled points are counted");
        s.inner().set_journal(None);
        let outs = s.evaluate_batch(&Picky { batched: false }, Quantity::LnLikelihood, &[vec![3.0]], &|_, _| {});
        assert!(outs[0].is_err(), "detached: the model runs (and panics)");
    }
}
