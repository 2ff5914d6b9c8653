use pisces_core::{Likelihood, ModelError, Posterior, ProductPrior, Univariate};
use pisces_harness::{LinearGaussian, exact_posterior};
use pisces_samplers::evidence::{bridge_sampling, bridge_sampling_detailed};
use rand::RngExt;

#[derive(Debug)]
struct OneNormal {
    y: f64,
    sigma: f64,
}

impl Likelihood for OneNormal {
    fn param_names(&self) -> Vec<String> {
        vec!["x".into()]
    }
    fn ln_likelihood(&self, t: &[f64]) -> Result<f64, ModelError> {
        let z = (self.y - t[0]) / self.sigma;
        Ok(-0.5 * z * z - self.sigma.ln() - 0.5 * (2.0 * std::f64::consts::PI).ln())
    }
}

/// A posterior piled against the prior's bound (U[0, 1] prior, data near 0): the normal
/// proposal spills outside the support; the estimate is still right.
#[test]
fn bridge_sampling_with_a_bounded_prior() {
    let (y, sigma) = (0.05, 0.1);
    let prior = ProductPrior::new(vec![("x".into(), Univariate::Uniform { low: 0.0, high: 1.0 })]).unwrap();
    let post = Posterior::new(Box::new(prior), Box::new(OneNormal { y, sigma })).unwrap();
    // Z = Φ((1−y)/σ) − Φ(−y/σ).
    use statrs::distribution::{ContinuousCDF, Normal};
    let n01 = Normal::standard();
    let truth = (n01.cdf((1.0 - y) / sigma) - n01.cdf(-y / sigma)).ln();
    // Exact posterior draws by rejection from the prior.
    let mut rng = pisces_core::rng::stream(4, 0, 0);
    let mut samples = vec![];
    while samples.len() < 3000 {
        let x: f64 = rng.random();
        let u: f64 = rng.random();
        if u < (-0.5 * ((x - y) / sigma).powi(2)).exp() {
            samples.push(vec![x]);
        }
    }
    let set = pisces_samplers::SampleSet {
        ln_likelihood: samples.iter().map(|s| post.ln_likelihood(s)).collect(),
        ln_prior: samples.iter().map(|s| post.ln_prior(s)).collect(),
        samples,
    };
    let b = bridge_sampling_detailed(&post, &set, 1).unwrap();
    // The fitted normal puts about 3 % of its 3000 draws below 0 (94 with this seed and
    // bridge sampling's own stream; 100-odd when it shared TMCMC's stage-0 stream).
    assert!(b.proposal_outside_support > 50, "{}", b.proposal_outside_support);
    let ev = b.log_evidence;
    assert!((ev.value - truth).abs() < 4.0 * ev.std_error, "{} vs {truth} ± {}", ev.value, ev.std_error);
    assert!(ev.std_error < 0.05);
}

#[test]
fn bridge_sampling_rejects_bad_input() {
    let p = LinearGaussian::new(2, 4, 0.5, 3);
    let post = p.posterior();
    let mut set = exact_posterior(&p, &post, 10, 0);
    assert!(bridge_sampling(&post, &set, 0).unwrap_err().to_string().contains("at least"));
    set = exact_posterior(&p, &post, 100, 0);
    set.ln_prior.pop();
    assert!(bridge_sampling(&post, &set, 0).is_err());
}
