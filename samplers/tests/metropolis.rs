//! Metropolis mechanics (thinning); accuracy is checked by the shared harness in
//! tests/samplers.rs.
use pisces_harness::LinearGaussian;
use pisces_samplers::driver::{self, no_observer};
use pisces_samplers::{Metropolis, MetropolisOptions, Silent};

#[test]
fn thinning_keeps_every_kth_draw() {
    let p = LinearGaussian::new(2, 4, 1.0, 1);
    let opts =
        MetropolisOptions { chains: 2, iterations: 1000, burn_in: 200, thin: 10, block: 300, ..Default::default() };
    let r = driver::run(&Metropolis::new(opts).unwrap(), &p.posterior(), None, &Silent, &mut no_observer()).unwrap();
    assert_eq!(r.posterior.samples.len(), 200);
    assert_eq!(r.posterior.ln_likelihood.len(), 200);
    assert_eq!(r.counts.evaluations as usize, 2 * 1200 + 2);
    let e = MetropolisOptions { thin: 0, ..Default::default() }.validate().unwrap_err();
    assert!(e.to_string().contains("`thin`"));
}
