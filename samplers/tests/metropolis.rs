mod common;

use common::{LinearGaussian, moments};
use pisces_samplers::driver::{self, no_observer};
use pisces_samplers::{Metropolis, MetropolisOptions, Silent};

/// Posterior moments against the analytic ones. Tolerances from Monte Carlo error: the
/// mean's standard error is sd/sqrt(ESS) (ESS from the run's own diagnostics); we allow
/// 4 of them. The variance's relative error is about sqrt(2/ESS); we allow 4 of those.
#[test]
fn metropolis_matches_analytic_moments() {
    for (d, m) in [(2, 10), (4, 12)] {
        let p = LinearGaussian::new(d, m, 0.5, 3);
        let post = p.posterior();
        let opts = MetropolisOptions { chains: 4, iterations: 12_000, burn_in: 4_000, seed: 8, ..Default::default() };
        let r = driver::run(&Metropolis::new(opts).unwrap(), &post, None, &Silent, &mut no_observer()).unwrap();
        assert_eq!(r.posterior.samples.len(), 4 * 12_000);
        assert!(r.log_evidence.is_none());
        let (em, ec) = p.posterior_moments();
        let (sm, sc) = moments(&r.posterior.samples);
        let params = r.diagnostics["parameters"].as_array().unwrap();
        for k in 0..d {
            let ess = params[k]["ess"].as_f64().unwrap();
            let rhat = params[k]["rhat"].as_f64().unwrap();
            assert!(rhat < 1.02, "d {d} k {k}: R-hat {rhat}");
            assert!(ess > 1000.0, "d {d} k {k}: ESS {ess}");
            let sd = ec[k][k].sqrt();
            assert!((sm[k] - em[k]).abs() < 4.0 * sd / ess.sqrt(), "d {d} k {k}: mean {} vs {}", sm[k], em[k]);
            let rel = sc[k][k] / ec[k][k] - 1.0;
            assert!(rel.abs() < 4.0 * (2.0 / ess).sqrt(), "d {d} k {k}: var {} vs {}", sc[k][k], ec[k][k]);
        }
        let acc: Vec<f64> = r.diagnostics["acceptance"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
        assert!(acc.iter().all(|a| *a > 0.15 && *a < 0.5), "acceptance {acc:?}");
        // Per-block records: burn-in blocks flagged.
        assert_eq!(r.steps.len(), 16);
        assert_eq!(r.steps[0]["burn_in"], true);
        assert_eq!(r.steps[15]["burn_in"], false);
    }
}

#[test]
fn thinning_keeps_every_kth_draw() {
    let p = LinearGaussian::new(2, 4, 1.0, 1);
    let opts = MetropolisOptions { chains: 2, iterations: 1000, burn_in: 200, thin: 10, block: 300, ..Default::default() };
    let r = driver::run(&Metropolis::new(opts).unwrap(), &p.posterior(), None, &Silent, &mut no_observer()).unwrap();
    assert_eq!(r.posterior.samples.len(), 200);
    assert_eq!(r.posterior.ln_likelihood.len(), 200);
    assert_eq!(r.counts.evaluations as usize, 2 * 1200 + 2);
    let e = MetropolisOptions { thin: 0, ..Default::default() }.validate().unwrap_err();
    assert!(e.to_string().contains("`thin`"));
}
