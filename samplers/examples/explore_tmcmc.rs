//! Explorations of TMCMC on linear-Gaussian problems with exact answers (they print, and
//! assert nothing; docs/evidence.md quotes them). Run:
//!
//! `cargo run --release -p pisces-samplers --example explore_tmcmc -- [coverage|stages]`
//!
//! `coverage` reads REPS, N, COV, SCALE, BURN, ADAPT, TACC, MCL, SIGMA, M2, M6 and ADAPTIVE
//! (1: the adaptive kernel instead of the paper's) from the
//! environment (it is a plain program, not library code).

use pisces_harness::{LinearGaussian, moments};
use pisces_samplers::driver::{self, no_observer};
use pisces_samplers::tmcmc::Kernel;
use pisces_samplers::tmcmc::TmcmcDiagnostics;
use pisces_samplers::{Silent, Tmcmc, TmcmcOptions};

fn run(problem: &LinearGaussian, opts: TmcmcOptions) -> pisces_samplers::RunResult {
    let post = problem.posterior();
    driver::run(&Tmcmc::new(opts).unwrap(), &post, None, &Silent, &mut no_observer()).unwrap()
}

fn main() {
    match std::env::args().nth(1).as_deref() {
        None | Some("coverage") => explore_coverage(),
        Some("stages") => explore_stages(),
        Some(other) => eprintln!("unknown exploration `{other}`; give `coverage` or `stages`"),
    }
}

/// Exploration: spread of ln Z over seeds against the reported standard errors.
fn explore_coverage() {
    let reps: u64 = std::env::var("REPS").ok().and_then(|v| v.parse().ok()).unwrap_or(20);
    let env = |k: &str, d: f64| std::env::var(k).ok().and_then(|v| v.parse::<f64>().ok()).unwrap_or(d);
    let base = TmcmcOptions {
        kernel: if env("ADAPTIVE", 0.0) > 0.0 { Kernel::Adaptive } else { Kernel::Paper },
        burn_in: env("BURN", 0.0) as usize,
        scale: env("SCALE", 0.2),
        adapt_scale: env("ADAPT", 0.0) > 0.0,
        target_acceptance: env("TACC", 0.5),
        target_cov: env("COV", 1.0),
        samples: env("N", 2000.0) as usize,
        max_chain_length: if env("MCL", 0.0) > 0.0 { Some(env("MCL", 0.0) as usize) } else { None },
        ..Default::default()
    };
    for (d, m) in [(2usize, env("M2", 10.0) as usize), (6, env("M6", 20.0) as usize)] {
        let p = LinearGaussian::new(d, m, env("SIGMA", 0.5), 3);
        let truth = p.ln_evidence();
        let mut errs = vec![];
        let mut ses = vec![];
        let mut rows = vec![];
        let mut accs = vec![];
        let mut mom = vec![];
        let mut evals = 0;
        for seed in 0..reps {
            let r = run(&p, TmcmcOptions { seed, ..base.clone() });
            let (am, ac) = p.posterior_moments();
            let (sm, sc) = moments(&r.posterior.samples);
            let worst_m = (0..d).map(|k| ((sm[k] - am[k]) / ac[k][k].sqrt()).abs()).fold(0.0, f64::max);
            let worst_v = (0..d).map(|k| (sc[k][k] / ac[k][k] - 1.0).abs()).fold(0.0, f64::max);
            mom.push((worst_m, worst_v));
            evals = r.counts.evaluations;
            let ev = r.log_evidence.unwrap();
            errs.push(ev.value - truth);
            ses.push(ev.std_error);
            let dg: TmcmcDiagnostics = r.diagnostics.detail().expect("a TMCMC run");
            accs.push(dg.acceptance_mean);
            rows.push((dg.std_error_iid, dg.std_error_parent, dg.stages, dg.eve_lineages));
        }
        let n = reps as f64;
        let mean_err = errs.iter().sum::<f64>() / n;
        let sd_err = (errs.iter().map(|e| (e - mean_err).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
        let rms_se = (ses.iter().map(|s| s * s).sum::<f64>() / n).sqrt();
        let cover = errs.iter().zip(&ses).filter(|(e, s)| e.abs() <= 2.0 * **s).count();
        let rms_iid = (rows.iter().map(|r| r.0 * r.0).sum::<f64>() / n).sqrt();
        let rms_par = (rows.iter().map(|r| r.1 * r.1).sum::<f64>() / n).sqrt();
        let cover_iid = errs.iter().zip(&rows).filter(|(e, r)| e.abs() <= 2.0 * r.0).count();
        let cover_par = errs.iter().zip(&rows).filter(|(e, r)| e.abs() <= 2.0 * r.1).count();
        let max_abs = errs.iter().fold(0.0f64, |a, e| a.max(e.abs()));
        println!(
            "d={d}: truth {truth:.4} mean err {mean_err:.4} sd err {sd_err:.4} max|err| {max_abs:.4} | eve se {rms_se:.4} cover {cover}/{reps} | iid se {rms_iid:.4} cover {cover_iid} | parent se {rms_par:.4} cover {cover_par} | stages {} lineages {} acc {:.3}",
            rows[0].2,
            rows[0].3,
            accs.iter().sum::<f64>() / n
        );
        println!(
            "   worst |mean err|/sd: max {:.3}, worst |var ratio - 1|: max {:.3}; evals {}",
            mom.iter().map(|m| m.0).fold(0.0, f64::max),
            mom.iter().map(|m| m.1).fold(0.0, f64::max),
            evals
        );
    }
}

/// One run of a 6-D problem, stage by stage, and its moments against the exact ones.
fn explore_stages() {
    let p = LinearGaussian::new(6, 20, 0.5, 3);
    let r = run(&p, TmcmcOptions { seed: 1, kernel: Kernel::Paper, ..Default::default() });
    for s in &r.steps {
        println!("{}", serde_json::to_string(s).unwrap());
    }
    let (m, c) = p.posterior_moments();
    let (sm, sc) = moments(&r.posterior.samples);
    for k in 0..6 {
        println!("{k}: mean {:.4} vs {:.4}; sd {:.4} vs {:.4}", sm[k], m[k], sc[k][k].sqrt(), c[k][k].sqrt());
    }
}
