//! The sampler of `my_sampler`, tested like Pisces's own (docs/toy-models.md, "Testing your
//! own sampler"): the harness checks it on the shipped toy problems — moments within 4 Monte
//! Carlo standard errors (batch means), ln Z within 0.15, mode weights within 0.05 — and, as
//! the negative control, rejects the same sampler with a bug.

use my_sampler::{PriorImportance, PriorImportanceOptions};
use pisces_harness::{Setup, Tolerances, check};

fn options() -> PriorImportanceOptions {
    PriorImportanceOptions { draws: 200_000, samples: 2000, seed: 1 }
}

/// The correct sampler passes on the 2-D linear-Gaussian posterior (means, covariances,
/// ln Z) and on the bimodal mixture (also each mode's mass).
#[test]
fn own_sampler_passes_the_harness() {
    for problem in ["linear_gaussian_2d", "mixture"] {
        let s = Setup::example(problem, &[]);
        let run = s.run_sampler(&PriorImportance::new(options()).unwrap());
        let report = check(&s.label, &run, &s.reference, &Tolerances::for_sampler(&run));
        println!("{report}");
        report.assert_passed();
    }
}

/// Negative control: the same sampler with a bug (weights L^0.5, a posterior twice as wide
/// in variance) fails on the same problem, in its variances and its ln Z.
#[test]
fn own_sampler_with_a_bug_fails_the_harness() {
    let s = Setup::example("linear_gaussian_2d", &[]);
    let run = s.run_sampler(&PriorImportance::tempered(options(), 0.5).unwrap());
    let report = check(&s.label, &run, &s.reference, &Tolerances::for_sampler(&run));
    report.assert_failed();
    for name in ["var a", "var b", "ln Z"] {
        assert!(!report.get(name).passed(), "{name} should fail:\n{report}");
    }
}
