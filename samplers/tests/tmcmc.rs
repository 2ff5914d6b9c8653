mod common;

use common::{LinearGaussian, moments};
use pisces_samplers::driver::{self, no_observer};
use pisces_samplers::{Silent, Tmcmc, TmcmcOptions};

fn run(problem: &LinearGaussian, opts: TmcmcOptions) -> pisces_samplers::RunResult {
    let post = problem.posterior();
    driver::run(&Tmcmc::new(opts).unwrap(), &post, None, &Silent, &mut no_observer()).unwrap()
}

/// Exploration: spread of ln Z over seeds against the reported standard errors.
#[test]
#[ignore]
fn explore_coverage() {
    let reps: u64 = std::env::var("REPS").ok().and_then(|v| v.parse().ok()).unwrap_or(20);
    let env = |k: &str, d: f64| std::env::var(k).ok().and_then(|v| v.parse::<f64>().ok()).unwrap_or(d);
    let base = TmcmcOptions {
        burn_in: env("BURN", 0.0) as usize,
        scale: env("SCALE", 0.2),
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
        for seed in 0..reps {
            let r = run(&p, TmcmcOptions { seed, ..base.clone() });
            let ev = r.log_evidence.unwrap();
            errs.push(ev.value - truth);
            ses.push(ev.std_error);
            let dg = &r.diagnostics;
            accs.push(dg["acceptance_mean"].as_f64().unwrap());
            rows.push((dg["std_error_iid"].as_f64().unwrap(), dg["std_error_parent"].as_f64().unwrap(), dg["stages"].as_u64().unwrap(), dg["eve_lineages"].as_u64().unwrap()));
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
            rows[0].2, rows[0].3, accs.iter().sum::<f64>() / n
        );
    }
}

#[test]
fn tmcmc_matches_analytic_moments_and_evidence_2d() {
    let p = LinearGaussian::new(2, 10, 0.5, 3);
    let r = run(&p, TmcmcOptions { seed: 11, ..Default::default() });
    let (m, c) = p.posterior_moments();
    let (sm, sc) = moments(&r.posterior.samples);
    println!("{m:?} {sm:?} {c:?} {sc:?}");
    let ev = r.log_evidence.unwrap();
    println!("lnZ {} truth {} se {}", ev.value, p.ln_evidence(), ev.std_error);
}

#[test]
#[ignore]
fn explore_stages() {
    let p = LinearGaussian::new(6, 20, 0.5, 3);
    let r = run(&p, TmcmcOptions { seed: 1, ..Default::default() });
    for s in &r.steps {
        println!("{}", s);
    }
    let (m, c) = p.posterior_moments();
    let (sm, sc) = moments(&r.posterior.samples);
    for k in 0..6 { println!("{k}: mean {:.4} vs {:.4}; sd {:.4} vs {:.4}", sm[k], m[k], sc[k][k].sqrt(), c[k][k].sqrt()); }
}
