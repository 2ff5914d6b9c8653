//! The evaluation seam: every likelihood evaluation of every sampler (and of bridge
//! sampling and the surrogate's exact runs) goes through the posterior's `Evaluator`, and a
//! backend that evaluates each batch in another order gives the same bits. A model that
//! panics is a failed evaluation, as one that returns an error.

use pisces_core::batch::{Done, Evaluator, Outcome, Quantity, evaluate};
use pisces_core::noise::{GaussianNoise, GroupValue};
use pisces_core::{
    DataLikelihood, Dataset, DatasetMeta, ForwardModel, Likelihood, ModelError, OutputLayout, Posterior, ProductPrior,
    Univariate,
};
use pisces_harness::LinearGaussian;
use pisces_samplers::driver::no_observer;
use pisces_samplers::{
    MetropolisOptions, RunResult, SamplerConfig, Silent, SurrogateOptions, TmcmcOptions, bridge_sampling,
};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

/// A backend that evaluates each batch one point at a time, last point first, and counts
/// the points and batches it saw.
#[derive(Debug, Default)]
struct Reversed {
    points: AtomicU64,
    batches: AtomicU64,
}

#[derive(Debug)]
struct Shared(Arc<Reversed>);

impl Evaluator for Shared {
    fn evaluate_batch(&self, lik: &dyn Likelihood, what: Quantity, points: &[Vec<f64>], done: &Done) -> Vec<Outcome> {
        self.0.points.fetch_add(points.len() as u64, Ordering::Relaxed);
        self.0.batches.fetch_add(1, Ordering::Relaxed);
        let mut out: Vec<Outcome> = points
            .iter()
            .enumerate()
            .rev()
            .map(|(i, x)| {
                let o = evaluate(lik, what, x);
                done(i, &o);
                o
            })
            .collect();
        out.reverse();
        out
    }
}

fn same(a: &RunResult, b: &RunResult) {
    assert_eq!(a.posterior, b.posterior);
    assert_eq!(a.log_evidence, b.log_evidence);
    // As JSON text, where the records' NaNs (`null`) compare equal.
    assert_eq!(serde_json::to_string(&a.steps).unwrap(), serde_json::to_string(&b.steps).unwrap());
    assert_eq!(serde_json::to_string(&a.diagnostics).unwrap(), serde_json::to_string(&b.diagnostics).unwrap());
    assert_eq!(a.counts, b.counts);
}

fn problem() -> LinearGaussian {
    // θ_0 > 0.8 fails, so failed evaluations cross the seam too.
    LinearGaussian { fail_above: Some(0.8), ..LinearGaussian::new(2, 6, 0.5, 1) }
}

fn configs() -> Vec<Box<dyn SamplerConfig>> {
    vec![
        (Box::new(TmcmcOptions { samples: 400, seed: 3, ..Default::default() }) as Box<dyn SamplerConfig>),
        (Box::new(TmcmcOptions {
            samples: 300,
            seed: 4,
            kernel: pisces_samplers::tmcmc::Kernel::Paper,
            burn_in: 2,
            max_chain_length: Some(4),
            ..Default::default()
        }) as Box<dyn SamplerConfig>),
        (Box::new(TmcmcOptions {
            samples: 300,
            seed: 5,
            surrogate: Some(SurrogateOptions { correction_samples: 200, ..Default::default() }),
            ..Default::default()
        }) as Box<dyn SamplerConfig>),
        (Box::new(MetropolisOptions { chains: 3, iterations: 400, burn_in: 300, block: 150, ..Default::default() })
            as Box<dyn SamplerConfig>),
    ]
}

/// The likelihood, counting the calls that reach it.
#[derive(Debug, Clone)]
struct Counting(LinearGaussian, Arc<AtomicU64>);

impl Likelihood for Counting {
    fn param_names(&self) -> Vec<String> {
        self.0.param_names()
    }
    fn ln_likelihood(&self, theta: &[f64]) -> Result<f64, ModelError> {
        self.1.fetch_add(1, Ordering::Relaxed);
        self.0.ln_likelihood(theta)
    }
}

#[test]
fn every_evaluation_goes_through_the_evaluator_and_the_order_does_not_matter() {
    let p = problem();
    for cfg in configs() {
        let plain = cfg.run(&p.posterior(), None, &Silent, &mut no_observer()).unwrap();
        assert!(plain.counts.failures > 0, "{}: the test needs failed evaluations", cfg.name());
        let seen = Arc::new(Reversed::default());
        let calls = Arc::new(AtomicU64::new(0));
        let mut post = Posterior::new(Box::new(p.prior()), Box::new(Counting(p.clone(), calls.clone()))).unwrap();
        post.set_evaluator(Box::new(Shared(seen.clone())));
        let other = cfg.run(&post, None, &Silent, &mut no_observer()).unwrap();
        same(&plain, &other);
        // Every call that reached the model came through the evaluator, and was counted.
        assert_eq!(calls.load(Ordering::Relaxed), seen.points.load(Ordering::Relaxed), "{}", cfg.name());
        assert_eq!(seen.points.load(Ordering::Relaxed), other.counts.evaluations, "{}", cfg.name());
        assert!(seen.batches.load(Ordering::Relaxed) > 0);

        // Bridge sampling from the posterior samples, through the same seam.
        let before = seen.points.load(Ordering::Relaxed);
        let a = bridge_sampling(&p.posterior(), &plain.posterior, 7).unwrap();
        let b = bridge_sampling(&post, &other.posterior, 7).unwrap();
        assert_eq!(a, b);
        assert!(seen.points.load(Ordering::Relaxed) > before, "bridge sampling used the evaluator");
    }
}

/// The same likelihood, panicking where `problem()` returns an error.
#[derive(Debug, Clone)]
struct Panicking(LinearGaussian);

impl Likelihood for Panicking {
    fn param_names(&self) -> Vec<String> {
        self.0.param_names()
    }
    fn ln_likelihood(&self, theta: &[f64]) -> Result<f64, ModelError> {
        if theta[0] > 0.8 {
            panic!("deliberate test panic");
        }
        self.0.ln_likelihood(theta)
    }
}

#[test]
fn a_panicking_model_is_a_failed_evaluation() {
    let default_hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        if !info.to_string().contains("deliberate test panic") {
            default_hook(info);
        }
    }));
    let p = problem();
    let post =
        Posterior::new(Box::new(p.prior()), Box::new(Panicking(LinearGaussian { fail_above: None, ..p.clone() })))
            .unwrap();
    for cfg in configs() {
        let a = cfg.run(&p.posterior(), None, &Silent, &mut no_observer()).unwrap();
        let b = cfg.run(&post, None, &Silent, &mut no_observer()).unwrap();
        same(&a, &b);
        assert!(b.counts.failures > 0);
        assert!(post.first_failure().unwrap().contains("the model panicked: deliberate test panic"));
    }
}

/// y_k = θ_0 + k θ_1 at k = 0..8: evaluated only in whole batches (`batched`), so that a
/// point-by-point call would fail the test; or, `batched: false`, point by point.
#[derive(Debug)]
struct Line {
    batched: bool,
    batches: Arc<AtomicU64>,
    points: Arc<AtomicU64>,
}

impl Line {
    fn y(p: &[f64]) -> Vec<f64> {
        (0..8).map(|k| p[0] + k as f64 * p[1]).collect()
    }
    /// The run: failing where a > 1.5.
    fn run(p: &[f64]) -> Result<Vec<f64>, ModelError> {
        if p[0] > 1.5 { Err(ModelError::Evaluation("a > 1.5".into())) } else { Ok(Line::y(p)) }
    }
}

impl ForwardModel for Line {
    fn param_names(&self) -> Vec<String> {
        vec!["a".into(), "b".into()]
    }
    fn layout(&self) -> OutputLayout {
        OutputLayout { channels: vec!["y".into(); 8] }
    }
    fn evaluate(&self, p: &[f64]) -> Result<Vec<f64>, ModelError> {
        assert!(!self.batched, "a batched model is evaluated in batches");
        Line::run(p)
    }
    fn evaluate_batch(&self, ps: &[Vec<f64>]) -> Vec<Result<Vec<f64>, ModelError>> {
        self.batches.fetch_add(1, Ordering::Relaxed);
        self.points.fetch_add(ps.len() as u64, Ordering::Relaxed);
        ps.iter()
            .map(|p| if p[0] > 1.5 { Err(ModelError::Evaluation("a > 1.5".into())) } else { Ok(Line::y(p)) })
            .collect()
    }
    fn batched(&self) -> bool {
        self.batched
    }
}

fn line_posterior(batched: bool) -> (Posterior, Arc<AtomicU64>, Arc<AtomicU64>) {
    let (batches, points) = (Arc::new(AtomicU64::new(0)), Arc::new(AtomicU64::new(0)));
    let model = Line { batched, batches: batches.clone(), points: points.clone() };
    let values: Vec<f64> =
        Line::y(&[0.4, 0.2]).iter().zip([0.1, -0.2, 0.05, 0.3, -0.1, 0.0, 0.15, -0.25]).map(|(y, e)| y + e).collect();
    let data = Dataset::new(values, vec!["y".into(); 8], DatasetMeta::default()).unwrap();
    let noise = GaussianNoise::known(&GroupValue::All(0.2), &Default::default(), &data).unwrap();
    let lik = DataLikelihood::new(Box::new(model), Box::new(noise), data, std::path::Path::new("line")).unwrap();
    let names = lik.param_names();
    let mut tables = std::collections::BTreeMap::new();
    for n in &names {
        tables.insert(n.clone(), Univariate::Uniform { low: -2.0, high: 2.0 });
    }
    let prior = ProductPrior::from_tables(&tables, &names).unwrap();
    (Posterior::new(Box::new(prior), Box::new(lik)).unwrap(), batches, points)
}

/// A model that evaluates whole batches gets them (one call per batch, through the same
/// layers: counted, failures checked) and gives every sampler the bits of the same model
/// evaluated point by point.
#[test]
fn a_batched_model_gets_whole_batches_and_the_same_answer() {
    for cfg in configs() {
        let (plain, _, _) = line_posterior(false);
        let (post, batches, points) = line_posterior(true);
        let a = cfg.run(&plain, None, &Silent, &mut no_observer()).unwrap();
        let b = cfg.run(&post, None, &Silent, &mut no_observer()).unwrap();
        same(&a, &b);
        assert!(b.counts.failures > 0, "{}: the test needs failed evaluations", cfg.name());
        assert_eq!(points.load(Ordering::Relaxed), b.counts.evaluations, "{}: every point in a batch", cfg.name());
        assert!(
            batches.load(Ordering::Relaxed) < points.load(Ordering::Relaxed),
            "{}: batches, not points ({batches:?} for {points:?})",
            cfg.name()
        );
    }
}
