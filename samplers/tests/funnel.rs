//! TMCMC on a noise-level funnel with an exact answer: a cubic y = c0 + c1 τ + c2 τ² + c3 τ³
//! at τ = 0.05, 0.10, …, 1 (20 observations of examples/compare's cubic data), priors
//! c_k ~ N(0, 5²), relative noise σ = s·β with s ~ U(0, 0.5). The conditional sd of c is
//! ∝ s: a funnel whose neck (s ≈ 0.023, c's posterior sd ~1500× below the prior's) the
//! tempered populations must reach. For fixed s the model is linear-Gaussian, so ln Z(β) of
//! every tempered stage and the s marginal are closed form in c and quadrature in s.

use pisces_core::{Likelihood, ModelError, Posterior, ProductPrior, Univariate};
use pisces_samplers::driver::{self, no_observer};
use pisces_samplers::linalg::cholesky_plain;
use pisces_samplers::{RunResult, Silent, Tmcmc, TmcmcOptions};

const Y: [f64; 20] = [
    0.4590396872097502,
    0.34081082865448314,
    0.23307667580240743,
    0.14590460089987584,
    0.07619142584950436,
    0.017447746241975964,
    -0.021091769412661207,
    -0.05839243371395624,
    -0.07731392035555242,
    -0.08855633306189549,
    -0.0895238408937949,
    -0.08540740590432734,
    -0.0765795181339011,
    -0.053877192872979575,
    -0.02976565606293847,
    -0.00356187637749377,
    0.021964396637978625,
    0.0479410246429304,
    0.07386675712228105,
    0.10064470527846871,
];
/// β of the relative noise (the data's mean absolute noise-free output).
const BETA: f64 = 0.10509375000000003;
const PRIOR_SD: f64 = 5.0;
const S_MAX: f64 = 0.5;

fn tau() -> Vec<f64> {
    (1..=20).map(|k| k as f64 / 20.0).collect()
}

/// `log`: the fifth parameter is u = ln s (an experiment: the sampler in unconstrained space).
#[derive(Debug, Clone)]
struct Cubic {
    log: bool,
}

/// The prior of (c, ln s) for s ~ U(0, S_MAX): density e^u / S_MAX for u < ln S_MAX.
#[derive(Debug)]
struct LogPrior {
    names: Vec<String>,
}

impl pisces_core::Prior for LogPrior {
    fn names(&self) -> &[String] {
        &self.names
    }
    fn ln_pdf(&self, x: &[f64]) -> f64 {
        if !self.in_support(x) {
            return f64::NEG_INFINITY;
        }
        let n = |v: f64| -0.5 * (v / PRIOR_SD).powi(2) - (PRIOR_SD * (2.0 * std::f64::consts::PI).sqrt()).ln();
        x[..4].iter().map(|v| n(*v)).sum::<f64>() + x[4] - S_MAX.ln()
    }
    fn sample(&self, rng: &mut pisces_core::Stream) -> Vec<f64> {
        use rand::RngExt;
        use rand_distr::{Distribution, StandardNormal};
        let mut v: Vec<f64> =
            (0..4).map(|_| PRIOR_SD * <StandardNormal as Distribution<f64>>::sample(&StandardNormal, rng)).collect();
        let u: f64 = rng.random();
        v.push((S_MAX * (1.0 - u)).ln());
        v
    }
    fn in_support(&self, x: &[f64]) -> bool {
        x.iter().all(|v| v.is_finite()) && x[4] < S_MAX.ln()
    }
}

impl Likelihood for Cubic {
    fn param_names(&self) -> Vec<String> {
        ["c0", "c1", "c2", "c3", "s"].map(String::from).to_vec()
    }
    fn ln_likelihood(&self, t: &[f64]) -> Result<f64, ModelError> {
        let sigma = if self.log { t[4].exp() } else { t[4] } * BETA;
        let ss: f64 =
            tau().iter().zip(Y).map(|(&x, y)| (y - (t[0] + x * (t[1] + x * (t[2] + x * t[3])))).powi(2)).sum();
        let n = Y.len() as f64;
        Ok(-0.5 * ss / (sigma * sigma) - n * sigma.ln() - 0.5 * n * (2.0 * std::f64::consts::PI).ln())
    }
}

fn posterior(log_s: bool) -> Posterior {
    if log_s {
        let names = ["c0", "c1", "c2", "c3", "s"].map(String::from).to_vec();
        return Posterior::new(Box::new(LogPrior { names }), Box::new(Cubic { log: true })).unwrap();
    }
    let mut f: Vec<(String, Univariate)> =
        (0..4).map(|k| (format!("c{k}"), Univariate::Normal { mean: 0.0, sd: PRIOR_SD })).collect();
    f.push(("s".into(), Univariate::Uniform { low: 0.0, high: S_MAX }));
    Posterior::new(Box::new(ProductPrior::new(f).unwrap()), Box::new(Cubic { log: false })).unwrap()
}

/// ln N(y; 0, v·I + PRIOR_SD²·X Xᵀ).
fn ln_marginal(v: f64) -> f64 {
    let x = tau();
    let n = x.len();
    let mut c = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..n {
            let xx: f64 = (0..4).map(|k| x[i].powi(k) * x[j].powi(k)).sum();
            c[i * n + j] = PRIOR_SD * PRIOR_SD * xx + if i == j { v } else { 0.0 };
        }
    }
    let l = cholesky_plain(&c, n).expect("positive definite");
    let mut z = vec![0.0; n];
    for i in 0..n {
        z[i] = (Y[i] - (0..i).map(|k| l[i * n + k] * z[k]).sum::<f64>()) / l[i * n + i];
    }
    -0.5 * z.iter().map(|v| v * v).sum::<f64>()
        - (0..n).map(|i| l[i * n + i].ln()).sum::<f64>()
        - 0.5 * n as f64 * (2.0 * std::f64::consts::PI).ln()
}

/// The exact tempered path: ln Z(b) = ln ∫ prior · L^b and the s-marginal of prior · L^b on
/// a midpoint grid of `CELLS` cells in s (log-weights of the cells).
struct Exact {
    /// ln of ∫ over each cell's s of p(s) · ∫ p(c) L^b dc, for the b asked.
    cells: Vec<f64>,
}

const CELLS: usize = 2000;

impl Exact {
    fn at(b: f64) -> Exact {
        let n = Y.len() as f64;
        let h = S_MAX / CELLS as f64;
        let cells = (0..CELLS)
            .map(|i| {
                let sig = (i as f64 + 0.5) * h * BETA;
                let var = sig * sig;
                // L^b = (2π var)^{n(1−b)/2} b^{−n/2} N(y; Xc, var/b I).
                0.5 * n * (1.0 - b) * (2.0 * std::f64::consts::PI * var).ln() - 0.5 * n * b.ln()
                    + ln_marginal(var / b)
                    + (h / S_MAX).ln()
            })
            .collect();
        Exact { cells }
    }
    fn ln_z(&self) -> f64 {
        let m = self.cells.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        m + self.cells.iter().map(|v| (v - m).exp()).sum::<f64>().ln()
    }
    /// s-quantiles of the tempered distribution.
    fn s_quantile(&self, p: f64) -> f64 {
        let z = self.ln_z();
        let h = S_MAX / CELLS as f64;
        let mut cum = 0.0;
        for (i, v) in self.cells.iter().enumerate() {
            let w = (v - z).exp();
            if cum + w >= p {
                return (i as f64 + (p - cum) / w) * h;
            }
            cum += w;
        }
        S_MAX
    }
}

fn quantile(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    let x = p * (v.len() - 1) as f64;
    let (i, f) = (x.floor() as usize, x - x.floor());
    if i + 1 < v.len() { v[i] * (1.0 - f) + v[i + 1] * f } else { v[i] }
}

fn run(o: TmcmcOptions, log_s: bool) -> RunResult {
    let post = posterior(log_s);
    driver::run(&Tmcmc::new(o).unwrap(), &post, None, &Silent, &mut no_observer()).unwrap()
}

#[test]
fn exact_reference_matches_the_python_script() {
    // examples/compare/exact_cubic.py (branch issue7b): 62.0818 with 4000 cells.
    let z = Exact::at(1.0).ln_z();
    assert!((z - 62.0818).abs() < 2e-3, "{z}");
}

struct Row {
    errors: Vec<f64>,
    std_errors: Vec<f64>,
    s_median: Vec<f64>,
    s_q95: Vec<f64>,
    evaluations: f64,
}

fn measure(seeds: std::ops::Range<u64>, log_s: bool, opts: &dyn Fn(u64) -> TmcmcOptions) -> Row {
    let z = Exact::at(1.0).ln_z();
    let mut row = Row { errors: vec![], std_errors: vec![], s_median: vec![], s_q95: vec![], evaluations: 0.0 };
    let reps = seeds.end - seeds.start;
    for seed in seeds {
        let r = run(opts(seed), log_s);
        let ev = r.log_evidence.unwrap();
        let mut s: Vec<f64> = r.posterior.samples.iter().map(|x| if log_s { x[4].exp() } else { x[4] }).collect();
        row.errors.push(ev.value - z);
        row.std_errors.push(ev.std_error);
        row.s_median.push(quantile(&mut s, 0.5));
        row.s_q95.push(quantile(&mut s, 0.95));
        row.evaluations += r.counts.evaluations as f64 / reps as f64;
    }
    row
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

fn sd(v: &[f64]) -> f64 {
    let m = mean(v);
    (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() - 1) as f64).sqrt()
}

fn old_default(seed: u64) -> TmcmcOptions {
    TmcmcOptions { seed, samples: 1000, lookahead_acceptance: 0.0, ..Default::default() }
}

fn new_default(seed: u64) -> TmcmcOptions {
    TmcmcOptions { seed, samples: 1000, ..Default::default() }
}

/// The table of docs/evidence.md ("Funnels"), 20 seeds per row:
/// `cargo test --release -p pisces-samplers --test funnel -- --ignored --nocapture`
#[test]
#[ignore = "the funnel table of docs/evidence.md: about a minute in release mode"]
fn funnel_table() {
    let exact = Exact::at(1.0);
    println!(
        "exact: ln Z {:.3}, s median {:.5}, q95 {:.5}",
        exact.ln_z(),
        exact.s_quantile(0.5),
        exact.s_quantile(0.95)
    );
    println!(
        "| kernel | parameter | mean error | sd of error | worst error | mean reported s.e. | s median | s q95 | evaluations |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    let paper = |seed| TmcmcOptions { kernel: pisces_samplers::tmcmc::Kernel::Paper, ..old_default(seed) };
    let target_cov = |seed| TmcmcOptions { target_cov: 0.5, ..old_default(seed) };
    let rows: [(&str, bool, &dyn Fn(u64) -> TmcmcOptions); 6] = [
        ("adaptive, look-ahead (new default)", false, &new_default),
        ("adaptive, `lookahead_acceptance = 0` (old default)", false, &old_default),
        ("adaptive, old default, target_cov = 0.5", false, &target_cov),
        ("adaptive, old default", true, &old_default),
        ("adaptive, look-ahead (new default)", true, &new_default),
        ("paper", false, &paper),
    ];
    for (name, log_s, f) in rows {
        let r = measure(0..20, log_s, f);
        let worst = r.errors.iter().copied().fold(0.0f64, |a, e| if e.abs() > a.abs() { e } else { a });
        println!(
            "| {name} | {} | {:+.3} | {:.3} | {:+.3} | {:.3} | {:.5} | {:.5} | {:.0} |",
            if log_s { "ln s" } else { "s" },
            mean(&r.errors),
            sd(&r.errors),
            worst,
            mean(&r.std_errors),
            mean(&r.s_median),
            mean(&r.s_q95),
            r.evaluations
        );
    }
}

/// The default kernel follows the tempered funnel: over seeds 0–4 (N = 1000) the mean ln Z
/// error and the mean s median and 95 % quantile are within 4.6 standard errors of the
/// exact values (4.6: the two-sided 99.5 % t quantile with 4 degrees of freedom; the
/// standard error is the seeds' sd / √5) and the ln Z error within 0.3. Negative control:
/// with `lookahead_acceptance = 0` (the kernel before look-ahead) ln Z is more than 2 low.
#[test]
#[cfg_attr(debug_assertions, ignore = "10 runs: slow without optimisation; run with --release")]
fn default_kernel_follows_the_funnel() {
    let exact = Exact::at(1.0);
    let t = 4.6 / 5f64.sqrt();
    let r = measure(0..5, false, &new_default);
    let (m, s) = (mean(&r.errors), sd(&r.errors));
    println!("look-ahead: ln Z error {m:+.3} (sd {s:.3}), {:.0} evaluations", r.evaluations);
    assert!(m.abs() <= t * s && m.abs() <= 0.3, "ln Z error {m} (sd {s}): {:?}", r.errors);
    for (v, p) in [(&r.s_median, 0.5), (&r.s_q95, 0.95)] {
        let want = exact.s_quantile(p);
        println!("s quantile {p}: {:.5} (sd {:.5}) vs exact {want:.5}", mean(v), sd(v));
        assert!((mean(v) - want).abs() <= t * sd(v), "s quantile {p}: {v:?} vs {want}");
    }
    let old = measure(0..5, false, &old_default);
    println!("without look-ahead: ln Z error {:+.3}", mean(&old.errors));
    assert!(mean(&old.errors) < -2.0, "the old kernel unexpectedly follows the funnel: {:?}", old.errors);
}
