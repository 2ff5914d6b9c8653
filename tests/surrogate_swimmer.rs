//! The surrogate sampler on the reduced swimmer problems (examples/surrogate: T = 2,
//! Δ_obs = 0.1, 1 % noise, N = 2000) against an exact reference that shares none of its
//! approximations: tensor Chebyshev interpolation of the model's outputs from exact runs
//! (first on the whole prior to find the posterior's region, then on that region, checked
//! against exact runs off the nodes), and quadrature on a fine grid with the noise
//! parameter s integrated numerically at every grid point. The harness then checks the
//! surrogate's moments (4 batch-means standard errors) and ln Z (4 reported standard errors,
//! at least 0.15; at N = 2000 TMCMC's ln Z has a standard error near 0.1 here), and the exact runs
//! must stay at or below 10 % of what plain TMCMC with the paper's kernel needs for the
//! same N and number of stages, N·(stages + 1).
//!
//! `cargo test --release --test surrogate_swimmer -- --nocapture` prints the reports.

use pisces_core::config::read_table;
use pisces_core::{BuildContext, Dataset, Posterior, ProblemConfig};
use pisces_harness::{Reference, Tolerances, check};
use pisces_models as _;
use pisces_samplers::surrogate::SurrogateDiagnostics;
use pisces_samplers::{SampleSet, SamplerConfig, Silent, StepRecord};
use rayon::prelude::*;
use std::path::{Path, PathBuf};

fn example(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/surrogate").join(format!("{name}.toml"))
}

/// The posterior, sampler, β, data values and data file of `examples/surrogate/NAME.toml`.
fn load(name: &str) -> (Posterior, Box<dyn SamplerConfig>, f64, Vec<f64>, PathBuf) {
    load_with(name, &[])
}

/// [`load`] after `--set`-style overrides.
fn load_with(name: &str, sets: &[&str]) -> (Posterior, Box<dyn SamplerConfig>, f64, Vec<f64>, PathBuf) {
    let path = example(name);
    let mut table = read_table(&path).unwrap();
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    pisces_core::config::apply_overrides(&mut table, &sets).unwrap();
    let sampler: Box<dyn SamplerConfig> = table.remove("sampler").unwrap().try_into().unwrap();
    let problem: ProblemConfig = toml::Value::Table(table).try_into().unwrap();
    let ctx = BuildContext::for_file(&path);
    let built = problem.build(&ctx).unwrap();
    let file = built.data_file.unwrap();
    let data = Dataset::read(&file).unwrap();
    (built.posterior, sampler, data.meta.beta["all"], data.values, file)
}

/// First-kind Chebyshev nodes on [lo, hi] and their barycentric weights.
fn chebyshev(lo: f64, hi: f64, n: usize) -> (Vec<f64>, Vec<f64>) {
    let pi = std::f64::consts::PI;
    let x =
        (0..n).map(|j| 0.5 * (lo + hi) + 0.5 * (hi - lo) * ((2 * j + 1) as f64 * pi / (2 * n) as f64).cos()).collect();
    let w = (0..n)
        .map(|j| (if j % 2 == 0 { 1.0 } else { -1.0 }) * ((2 * j + 1) as f64 * pi / (2 * n) as f64).sin())
        .collect();
    (x, w)
}

/// Barycentric interpolation coefficients of the point t on the nodes.
fn bary(nodes: &[f64], w: &[f64], t: f64) -> Vec<f64> {
    if let Some(j) = nodes.iter().position(|x| *x == t) {
        let mut c = vec![0.0; nodes.len()];
        c[j] = 1.0;
        return c;
    }
    let raw: Vec<f64> = nodes.iter().zip(w).map(|(x, wj)| wj / (t - x)).collect();
    let s: f64 = raw.iter().sum();
    raw.iter().map(|r| r / s).collect()
}

/// The model's outputs interpolated on a tensor grid of Chebyshev nodes.
struct Interpolant {
    axes: Vec<(Vec<f64>, Vec<f64>)>,
    /// Outputs at every tensor node, the last axis fastest.
    values: Vec<Vec<f64>>,
}

impl Interpolant {
    fn build(post: &Posterior, boxes: &[(f64, f64)], n: usize) -> Interpolant {
        let axes: Vec<(Vec<f64>, Vec<f64>)> = boxes.iter().map(|&(lo, hi)| chebyshev(lo, hi, n)).collect();
        let pts = tensor(&axes.iter().map(|a| a.0.clone()).collect::<Vec<_>>());
        let values = pts.par_iter().map(|p| post.model_outputs(p).expect("exact run")).collect();
        Interpolant { axes, values }
    }

    fn eval(&self, p: &[f64]) -> Vec<f64> {
        let coef: Vec<Vec<f64>> = self.axes.iter().zip(p).map(|((x, w), t)| bary(x, w, *t)).collect();
        let mut out = vec![0.0; self.values[0].len()];
        for (k, v) in self.values.iter().enumerate() {
            let mut c = 1.0;
            let mut rem = k;
            for a in (0..coef.len()).rev() {
                let n = coef[a].len();
                c *= coef[a][rem % n];
                rem /= n;
            }
            if c != 0.0 {
                for (o, x) in out.iter_mut().zip(v) {
                    *o += c * x;
                }
            }
        }
        out
    }
}

/// Every combination of the axes' points, the last axis fastest.
fn tensor(axes: &[Vec<f64>]) -> Vec<Vec<f64>> {
    let mut pts = vec![vec![]];
    for a in axes {
        pts = pts.into_iter().flat_map(|p: Vec<f64>| a.iter().map(move |x| [p.clone(), vec![*x]].concat())).collect();
    }
    pts
}

/// ∫ L(m, s) π(s) ds and the first two moments of s at model outputs `g`: midpoint rule in
/// ln s over ±10 widths (1/sqrt(2n)) around the maximising s*, inside the prior [0, 0.5].
fn s_integral(post: &Posterior, g: &[f64], beta: f64, data: &[f64]) -> (f64, f64, f64, f64) {
    let n = g.len() as f64;
    let ssr: f64 = g.iter().zip(data).map(|(a, b)| (a - b) * (a - b)).sum();
    let s_star = (ssr / n).sqrt() / beta;
    let w = 1.0 / (2.0 * n).sqrt();
    let (lo, hi) = ((s_star.ln() - 10.0 * w), (s_star.ln() + 10.0 * w).min(0.5f64.ln()));
    let k = 400;
    let h = (hi - lo) / k as f64;
    let vals: Vec<(f64, f64)> = (0..k)
        .map(|i| {
            let s = (lo + (i as f64 + 0.5) * h).exp();
            (s, post.ln_likelihood_given(g, &[s]) + (s * h).ln() + 2f64.ln())
        })
        .collect();
    let max = vals.iter().map(|v| v.1).fold(f64::NEG_INFINITY, f64::max);
    let (mut z, mut m1, mut m2) = (0.0, 0.0, 0.0);
    for (s, l) in &vals {
        let e = (l - max).exp();
        z += e;
        m1 += e * s;
        m2 += e * s * s;
    }
    (z.ln() + max, m1 / z, m2 / z, max)
}

/// Moments and ln Z of (model parameters, s) from a grid over `boxes` (midpoint rule), the
/// outputs from the interpolant. Also returns the cells' log marginal densities.
fn quadrature(
    post: &Posterior,
    f: &Interpolant,
    boxes: &[(f64, f64)],
    cells: usize,
    beta: f64,
    data: &[f64],
    prior_width: &[f64],
) -> (Reference, Vec<(Vec<f64>, f64)>) {
    let axes: Vec<Vec<f64>> = boxes
        .iter()
        .map(|&(lo, hi)| (0..cells).map(|i| lo + (i as f64 + 0.5) * (hi - lo) / cells as f64).collect())
        .collect();
    let vol: f64 = boxes.iter().zip(prior_width).map(|(b, w)| (b.1 - b.0) / cells as f64 / w).product();
    let pts = tensor(&axes);
    let rows: Vec<(Vec<f64>, (f64, f64, f64, f64))> =
        pts.into_par_iter().map(|p| (p.clone(), s_integral(post, &f.eval(&p), beta, data))).collect();
    let max = rows.iter().map(|r| r.1.0).fold(f64::NEG_INFINITY, f64::max);
    let d = boxes.len() + 1;
    let mut z = 0.0;
    let mut m1 = vec![0.0; d];
    let mut m2 = vec![vec![0.0; d]; d];
    for (p, (lz, es, es2, _)) in &rows {
        let w = (lz - max).exp();
        z += w;
        let mut x = p.clone();
        x.push(*es);
        for i in 0..d {
            m1[i] += w * x[i];
            for j in 0..d {
                // E[s²] is not E[s]²: use the conditional second moment for (s, s).
                m2[i][j] += w * if i == d - 1 && j == d - 1 { *es2 } else { x[i] * x[j] };
            }
        }
    }
    let mean: Vec<f64> = m1.iter().map(|v| v / z).collect();
    let cov = (0..d).map(|i| (0..d).map(|j| m2[i][j] / z - mean[i] * mean[j]).collect()).collect();
    let names = post.names().to_vec();
    let marg = rows.iter().map(|r| (r.0.clone(), r.1.0)).collect();
    (Reference { names, mean, cov, log_evidence: Some(z.ln() + max + vol.ln()), modes: None }, marg)
}

/// The reference for a config whose model parameters have uniform priors `prior`.
fn reference(
    post: &Posterior,
    beta: f64,
    data: &[f64],
    prior: &[(f64, f64)],
    nodes: (usize, usize),
    cells: usize,
) -> Reference {
    let widths: Vec<f64> = prior.iter().map(|p| p.1 - p.0).collect();
    // 1. The whole prior, to find where the posterior lives.
    let coarse = Interpolant::build(post, prior, nodes.0);
    let (_, marg) = quadrature(post, &coarse, prior, cells, beta, data, &widths);
    let max = marg.iter().map(|m| m.1).fold(f64::NEG_INFINITY, f64::max);
    let d = prior.len();
    let mut boxes: Vec<(f64, f64)> = vec![(f64::INFINITY, f64::NEG_INFINITY); d];
    for (p, l) in &marg {
        if *l > max - 30.0 {
            for j in 0..d {
                boxes[j].0 = boxes[j].0.min(p[j]);
                boxes[j].1 = boxes[j].1.max(p[j]);
            }
        }
    }
    // Pad by two coarse cells and clip to the prior.
    for j in 0..d {
        let cell = widths[j] / cells as f64;
        boxes[j] = ((boxes[j].0 - 2.0 * cell).max(prior[j].0), (boxes[j].1 + 2.0 * cell).min(prior[j].1));
    }
    // 2. The posterior's region.
    let fine = Interpolant::build(post, &boxes, nodes.1);
    let (r, marg) = quadrature(post, &fine, &boxes, cells, beta, data, &widths);
    // The region holds the posterior: its edge cells are far below the peak.
    let max = marg.iter().map(|m| m.1).fold(f64::NEG_INFINITY, f64::max);
    for (p, l) in &marg {
        let edge = (0..d).any(|j| {
            let cell = (boxes[j].1 - boxes[j].0) / cells as f64;
            (p[j] - boxes[j].0) < cell || (boxes[j].1 - p[j]) < cell
        });
        let at_prior_edge = (0..d).any(|j| boxes[j].0 == prior[j].0 || boxes[j].1 == prior[j].1);
        assert!(!edge || at_prior_edge || *l < max - 15.0, "the quadrature box cuts the posterior at {p:?}");
    }
    // The interpolant against exact runs between its nodes, at s = the posterior mean.
    let s = r.mean[d];
    for k in 0..3 {
        let p: Vec<f64> = boxes.iter().map(|b| b.0 + (b.1 - b.0) * (0.31 + 0.17 * k as f64)).collect();
        let exact = post.model_outputs(&p).unwrap();
        let approx = fine.eval(&p);
        let de = post.ln_likelihood_given(&exact, &[s]) - post.ln_likelihood_given(&approx, &[s]);
        assert!(de.abs() < 1e-3, "reference interpolation error {de} in ln L at {p:?}");
    }
    println!(
        "reference box {boxes:?}: mean {:?}, sd {:?}, ln Z {:.5}",
        r.mean,
        (0..=d).map(|i| r.cov[i][i].sqrt()).collect::<Vec<_>>(),
        r.log_evidence.unwrap()
    );
    r
}

/// Run configuration `name` with overrides against its quadrature reference, and at most
/// `max_runs` exact runs if given.
fn run_case_with(
    name: &str,
    sets: &[&str],
    prior: &[(f64, f64)],
    nodes: (usize, usize),
    cells: usize,
    max_runs: Option<u64>,
) {
    let (post, sampler, beta, data, _) = load_with(name, sets);
    let t = std::time::Instant::now();
    let reference = reference(&post, beta, &data, prior, nodes, cells);
    println!("{name}: reference in {:.1} s", t.elapsed().as_secs_f64());
    let mut none = |_: usize, _: &SampleSet, _: &StepRecord| Ok(());
    let r = sampler.run(&post, None, &Silent, &mut none).unwrap();
    // ln Z: within 4 of its reported standard errors (whose coverage docs/evidence.md
    // measures), and never tighter than the harness's 0.15.
    let se = r.log_evidence.unwrap().std_error;
    let tol = Tolerances { log_evidence: (4.0 * se).max(0.15), ..Tolerances::for_sampler(&r) };
    let report = check(name, &r, &reference, &tol);
    let cost = r.diagnostics.summary.cost.unwrap();
    let d: SurrogateDiagnostics = r.diagnostics.detail().expect("a surrogate run");
    let stages = d.tempering_stages as u64;
    let n = r.posterior.samples.len() as u64;
    let paper = n * (stages + 1);
    println!(
        "{name}: {} exact runs ({} training, correction {}), plain TMCMC with the paper's kernel and the same {stages} \
         stages: {paper} ({:.1} %); with the surrogate's mutation settings: {} ({:.2} %)",
        cost.exact_runs,
        d.training_runs,
        serde_json::to_string(&d.correction).unwrap(),
        100.0 * cost.exact_runs as f64 / paper as f64,
        cost.plain_tmcmc_runs,
        100.0 * cost.exact_runs as f64 / cost.plain_tmcmc_runs as f64
    );
    report.assert_passed();
    assert!(cost.exact_runs * 10 <= paper, "{} exact runs > 10 % of {paper}", cost.exact_runs);
    if let Some(max) = max_runs {
        assert!(cost.exact_runs <= max, "{} exact runs > {max}", cost.exact_runs);
    }
}

/// Reduced E1 (α and s) with the default, sized correction: at most 120 exact runs (issue
/// 26's goal for one swimmer; measured 58: 10 training, 48 correction).
#[test]
fn surrogate_reduced_e1_matches_quadrature() {
    run_case_with("e1_reduced", &[], &[(0.0, 2.0)], (17, 15), 400, Some(120));
}

/// Reduced E2 (α, K_C and s) with the defaults: at most 120 exact runs (issue 26's goal;
/// measured 97: 49 training, 48 correction; 137 at the training tolerance of 0.1).
#[test]
fn surrogate_reduced_e2_matches_quadrature() {
    run_case_with("e2_reduced", &[], &[(0.0, 2.0), (0.0, 16.0)], (13, 11), 120, Some(120));
}

/// The same with the fixed correction (500 exact runs) and the training tolerance of 0.1, as
/// every run before 2026-12-24.
#[test]
fn fixed_reduced_e1_matches_quadrature() {
    run_case_with("e1_reduced", &FIXED, &[(0.0, 2.0)], (17, 15), 400, None);
}

#[test]
fn fixed_reduced_e2_matches_quadrature() {
    run_case_with("e2_reduced", &FIXED, &[(0.0, 2.0), (0.0, 16.0)], (13, 11), 120, None);
}

const FIXED: [&str; 2] = ["sampler.surrogate.correction=\"fixed\"", "sampler.surrogate.tolerance=0.1"];

/// Committed full-scale runs of docs/results.md (c) (T = 20, Δt = 1e-4, N = 2000) against
/// the same quadrature reference, built here from exact runs of their configuration (about
/// 35 for one model parameter: minutes). `pass` must pass, `fail` must fail (the paper's
/// kernel, whose ln Z is low: the negative control). A run's 2000 posterior samples are drawn
/// from its exactly corrected final samples, so the moments' Monte Carlo errors are those of
/// the distinct corrected samples: the harness's ESS is N / (N / distinct); a plain TMCMC
/// run's (`results/plain/`) is the harness's own for TMCMC (batch means). Tolerances as in
/// `run_case`: moments within 4 s.e., ln Z within 4 reported s.e. (at least 0.15).
fn committed_runs_match(name: &str, prior: &[(f64, f64)], nodes: (usize, usize), pass: &[&str], fail: &[&str]) {
    use pisces::run_dir::samples::read_samples_csv;
    use pisces::run_dir::sha256_hex;
    use pisces::run_dir::summary::Summary;
    use pisces_harness::{EssMethod, Report};
    use pisces_samplers::RunResult;
    let (post, _, beta, data, data_file) = load(name);
    let sha_of = |file: &Path| sha256_hex(&std::fs::read(file).unwrap());
    let data_sha = sha_of(&data_file);
    let t = std::time::Instant::now();
    let reference = reference(&post, beta, &data, prior, nodes, 400);
    println!("{name}: reference in {:.1} s", t.elapsed().as_secs_f64());
    let report = |run: &str| -> Report {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join(run);
        let summary =
            Summary::from_json(&std::fs::read_to_string(dir.join("summary.json")).expect("a finished run")).unwrap();
        // Runs from before summary.json recorded the data's hash: hash the file their config names.
        let run_sha = summary.data_sha256.clone().unwrap_or_else(|| {
            let own = pisces_core::config::read_table(&dir.join("config.toml")).unwrap();
            sha_of(&example(name).parent().unwrap().join(own["data"]["file"].as_str().unwrap()))
        });
        assert_eq!(run_sha, data_sha, "{run} was made on other data than {name}");
        let (names, posterior) = read_samples_csv(&dir.join("samples.csv")).unwrap();
        let own = summary.log_evidence[&summary.sampler];
        let n = posterior.samples.len();
        let r = RunResult {
            sampler: summary.sampler.clone(),
            names,
            posterior,
            log_evidence: Some(own.into()),
            steps: summary.steps.clone(),
            diagnostics: summary.diagnostics.clone(),
            counts: summary.evaluations,
        };
        // A surrogate run's samples are drawn from its distinct corrected samples, unless its
        // sized correction weighted every final sample (TMCMC's samples, in their order);
        // any other run's error is estimated as the harness does for its sampler.
        let base = match summary.diagnostics.detail::<SurrogateDiagnostics>() {
            Ok(d)
                if summary.sampler == "tmcmc_surrogate"
                    && d.correction.as_ref().and_then(|c| c.weighted_all) != Some(true) =>
            {
                let distinct = d.correction.as_ref().expect("an exact correction").distinct_in_posterior;
                Tolerances::new(EssMethod::Inflation(n as f64 / distinct as f64))
            }
            _ => Tolerances::for_sampler(&r),
        };
        let tol = Tolerances { log_evidence: (4.0 * own.std_error).max(0.15), ..base };
        check(run, &r, &reference, &tol)
    };
    let reports: Vec<(Report, bool)> =
        pass.iter().map(|r| (report(r), true)).chain(fail.iter().map(|r| (report(r), false))).collect();
    let mut wrong = Vec::new();
    for (r, should_pass) in &reports {
        println!("{r}");
        if r.passed() != *should_pass {
            wrong.push(format!("{} {}", r.label, if *should_pass { "failed" } else { "passed (a negative control)" }));
        }
    }
    assert!(wrong.is_empty(), "{name}: {}", wrong.join("; "));
}

/// Full-scale E1 1 %: the current default kernel (`results/lookahead_check/e1_01`), the one
/// before the look-ahead proposals (`results/adaptive/e1_01`), the SMC-style setting,
/// plain TMCMC without the surrogate (`results/plain/e1_01`: paper kernel, N = 500) and the
/// sized correction (`results/sized/e1_01`: 58 exact runs) pass;
/// the surrogate run with the paper's kernel (`results/paper_kernel/e1_01`, ln Z 1.5 low) fails.
#[test]
#[ignore = "exact runs at T = 20: about 3 min; docs/results.md (c)"]
fn committed_e1_01_runs_match_quadrature() {
    committed_runs_match(
        "e1_01",
        &[(0.0, 2.0)],
        (17, 15),
        &[
            "results/lookahead_check/e1_01",
            "results/adaptive/e1_01",
            "results/smc_style/e1_01",
            "results/plain/e1_01",
            "results/sized/e1_01",
            "results/sized_t05/e1_01",
        ],
        &["results/paper_kernel/e1_01"],
    );
}

/// Full-scale E3 1 %: two swimmers, α wide and low. Both kernels pass: the default
/// (`results/adaptive/e3_01`) and the paper's (`results/paper_kernel/e3_01`, near the edge:
/// α's mean +2.8 and ln Z −3.1 of their s.e.).
#[test]
#[ignore = "exact runs of two swimmers at T = 20: about 9 min; docs/results.md (c)"]
fn committed_e3_01_runs_match_quadrature() {
    committed_runs_match(
        "e3_01",
        &[(0.0, 2.0)],
        (17, 15),
        &["results/adaptive/e3_01", "results/paper_kernel/e3_01"],
        &[],
    );
}

/// Full-scale E2 1 % (α, K_C and s): the current default kernel (`results/lookahead_check/e2_01`)
/// passes, and so do the sized corrections (`results/sized/e2_01`, and with today's defaults
/// `results/sized_t05/e2_01`); the run made before the look-ahead proposals
/// (`results/adaptive/e2_01`, whose ln Z is 1.95 below it with the same posterior) fails on
/// ln Z, and the paper's kernel (`results/paper_kernel/e2_01`: K_C's mean 4 s.e. off, α's
/// variance 5 s.e. wide) on moments.
#[test]
#[ignore = "290 exact runs at T = 20: about 18 min; docs/results.md (c)"]
fn committed_e2_01_runs_match_quadrature() {
    committed_runs_match(
        "e2_01",
        &[(0.0, 2.0), (0.0, 16.0)],
        (13, 11),
        &["results/lookahead_check/e2_01", "results/sized/e2_01", "results/sized_t05/e2_01"],
        &["results/adaptive/e2_01", "results/paper_kernel/e2_01"],
    );
}
