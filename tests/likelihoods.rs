//! The noise models and joint priors of docs/likelihoods.md on problems whose answer is
//! known exactly, through the shared harness (harness/), with default TMCMC and with the
//! surrogate sampler: Poisson counts with exposure under a Gamma prior (conjugate), a
//! negative binomial with its dispersion inferred (2-D quadrature), a line with Student-t
//! errors and two outliers (2-D quadrature), a line with AR(1) errors given as `ar1` and as
//! the same covariance in a file (exact Gaussian posterior and evidence), and a correlated
//! multivariate-normal prior on a linear-Gaussian model (exact). Negative control: the
//! AR(1) run checked against the posterior that ignores the correlation must fail.
//!
//! Tolerances: moments within 4 Monte Carlo standard errors (batch means, harness/src/lib.rs);
//! ln Z within 0.1. At N = 2000 TMCMC's reported ln Z se on these problems is 0.03–0.055
//! (the AR(1) line, whose posterior is 20× narrower than its prior, the largest), so 0.1
//! would be as little as 1.8 se: the runs use N = 6000, where the se is 0.6× that
//! (0.015–0.032) and 0.1 is at least 3 se; the check also requires the error within 4
//! reported se. Every reference is computed here, independently of the code under test:
//! closed forms, dense linear algebra written out below, or midpoint quadrature on a grid
//! fine enough that its error (checked by halving the cell size once, 1e-5 in ln Z) is
//! far below the tolerance. `cargo test --release --test likelihoods -- --nocapture` prints
//! the reports.

use pisces_harness::{Reference, Report, Setup, Tolerances, check};
use pisces_models as _;
use std::fmt::Write as _;
use std::path::Path;

const TMCMC: &str = "[sampler]\ntype = \"tmcmc\"\nsamples = 6000\nseed = 1\n";
const SURROGATE: &str = "sampler.surrogate={}";

fn ln_gamma(x: f64) -> f64 {
    statrs::function::gamma::ln_gamma(x)
}

/// Run `setup`'s sampler and check it with ln Z within 0.1.
fn run_checked(s: &Setup) -> Report {
    run_checked_with(s).0
}

/// [`run_checked`], and the run's ln Z with its reported se.
fn run_checked_with(s: &Setup) -> (Report, Option<(f64, f64)>) {
    let result = s.run();
    let mut tol = Tolerances::for_sampler(&result);
    tol.log_evidence = 0.1;
    let r = check(&s.label, &result, &s.reference, &tol);
    println!("{r}");
    (r, result.log_evidence.as_ref().map(|e| (e.value, e.std_error)))
}

/// Both samplers on one problem: default TMCMC and TMCMC with the surrogate.
fn both(label: &str, toml: &str, dir: &Path, reference: &Reference) {
    for (name, sets) in [("tmcmc", vec![]), ("surrogate", vec![SURROGATE])] {
        let s = Setup::with_reference(&format!("{label} ({name})"), toml, dir, &sets, reference.clone());
        let (report, ln_z) = run_checked_with(&s);
        report.assert_passed();
        let ((z, se), exact) = (ln_z.expect("TMCMC estimates ln Z"), reference.log_evidence.unwrap());
        assert!((z - exact).abs() <= 4.0 * se, "{}: ln Z {z} ± {se} vs exact {exact}", s.label);
    }
}

fn write_data(dir: &Path, name: &str, values: &[f64]) {
    let channels: Vec<&str> = vec!["y"; values.len()];
    let text = serde_json::json!({ "values": values, "channels": channels }).to_string();
    std::fs::write(dir.join(name), text).unwrap();
}

fn design_toml(rows: &[Vec<f64>]) -> String {
    let rows: Vec<String> = rows
        .iter()
        .map(|r| format!("[{}]", r.iter().map(|v| format!("{v:?}")).collect::<Vec<_>>().join(", ")))
        .collect();
    format!("[{}]", rows.join(", "))
}

/// Mean and covariance of a density tabulated on a 2-D grid of log-values; and ln of its
/// integral (cell area `da·db`).
fn grid_moments(names: [&str; 2], a: &[f64], b: &[f64], ln_f: &[Vec<f64>], cell: f64) -> Reference {
    let max = ln_f.iter().flatten().cloned().fold(f64::NEG_INFINITY, f64::max);
    let (mut z, mut m, mut s) = (0.0, [0.0; 2], [[0.0; 2]; 2]);
    for (i, ai) in a.iter().enumerate() {
        for (j, bj) in b.iter().enumerate() {
            let w = (ln_f[i][j] - max).exp();
            let x = [*ai, *bj];
            z += w;
            for k in 0..2 {
                m[k] += w * x[k];
                for l in 0..2 {
                    s[k][l] += w * x[k] * x[l];
                }
            }
        }
    }
    let mean = [m[0] / z, m[1] / z];
    let cov = (0..2).map(|k| (0..2).map(|l| s[k][l] / z - mean[k] * mean[l]).collect()).collect();
    Reference {
        names: names.iter().map(|n| n.to_string()).collect(),
        mean: mean.to_vec(),
        cov,
        log_evidence: Some(max + (z * cell).ln()),
        modes: None,
    }
}

fn midpoints(lo: f64, hi: f64, n: usize) -> (Vec<f64>, f64) {
    let h = (hi - lo) / n as f64;
    ((0..n).map(|i| lo + (i as f64 + 0.5) * h).collect(), h)
}

// ---------------------------------------------------------------- counts

const EXPOSURE: [f64; 8] = [1.0, 2.0, 0.5, 3.0, 1.5, 2.5, 1.0, 2.0];
const COUNTS: [f64; 8] = [3.0, 5.0, 1.0, 7.0, 4.0, 6.0, 2.0, 5.0];

fn counts_config(noise: &str, extra_prior: &str) -> String {
    let design: Vec<Vec<f64>> = EXPOSURE.iter().map(|e| vec![*e]).collect();
    format!(
        "[model]\ntype = \"linear_gaussian\"\nnames = [\"lambda\"]\ndesign = {}\n\n[noise]\n{noise}\n\n\
         [data]\nfile = \"counts.json\"\n\n[prior.lambda]\ntype = \"gamma\"\nshape = 2.0\nrate = 1.0\n{extra_prior}\n{TMCMC}",
        design_toml(&design)
    )
}

/// Poisson counts y_i with means λ·e_i (exposure e_i), λ ~ Gamma(2, rate 1): the posterior
/// is Gamma(2 + Σy, 1 + Σe), and Z = Π e_i^{y_i}/y_i! · b^a Γ(a')/(Γ(a) b'^{a'}).
#[test]
fn poisson_with_gamma_prior_is_conjugate() {
    let dir = tempfile::tempdir().unwrap();
    write_data(dir.path(), "counts.json", &COUNTS);
    let (a, b) = (2.0, 1.0);
    let (a1, b1) = (a + COUNTS.iter().sum::<f64>(), b + EXPOSURE.iter().sum::<f64>());
    let ln_z = COUNTS.iter().zip(&EXPOSURE).map(|(y, e)| y * e.ln() - ln_gamma(y + 1.0)).sum::<f64>() + a * f64::ln(b)
        - ln_gamma(a)
        + ln_gamma(a1)
        - a1 * b1.ln();
    let reference = Reference {
        names: vec!["lambda".into()],
        mean: vec![a1 / b1],
        cov: vec![vec![a1 / (b1 * b1)]],
        log_evidence: Some(ln_z),
        modes: None,
    };
    both("poisson", &counts_config("type = \"poisson\"", ""), dir.path(), &reference);
}

/// Negative binomial counts (mean λ·e_i, dispersion r inferred), λ ~ Gamma(2, 1) and
/// r ~ Gamma(2, rate 0.2): the reference by midpoint quadrature over (λ, r) ∈ (0, 8] × (0, 150]
/// (prior mass beyond r = 150 is 5e-12).
#[test]
fn negative_binomial_against_quadrature() {
    let dir = tempfile::tempdir().unwrap();
    write_data(dir.path(), "counts.json", &COUNTS);
    let (lam, dl) = midpoints(0.0, 8.0, 1200);
    let (r, dr) = midpoints(0.0, 150.0, 1500);
    let ln_prior = |x: f64, k: f64, rate: f64| k * rate.ln() - ln_gamma(k) + (k - 1.0) * x.ln() - rate * x;
    let ln_f: Vec<Vec<f64>> = lam
        .iter()
        .map(|&l| {
            r.iter()
                .map(|&r| {
                    let ll: f64 = COUNTS
                        .iter()
                        .zip(&EXPOSURE)
                        .map(|(y, e)| {
                            let mu = l * e;
                            ln_gamma(y + r) - ln_gamma(r) - ln_gamma(y + 1.0)
                                + r * (r / (r + mu)).ln()
                                + y * (mu / (r + mu)).ln()
                        })
                        .sum();
                    ll + ln_prior(l, 2.0, 1.0) + ln_prior(r, 2.0, 0.2)
                })
                .collect()
        })
        .collect();
    let reference = grid_moments(["lambda", "dispersion"], &lam, &r, &ln_f, dl * dr);
    let prior_r = "[prior.dispersion]\ntype = \"gamma\"\nshape = 2.0\nrate = 0.2\n";
    both("negative binomial", &counts_config("type = \"negative_binomial\"", prior_r), dir.path(), &reference);
}

// ---------------------------------------------------------------- Student-t

/// A line y = a + b x at x = 0, 0.5, ..., 4.5 with Student-t errors (ν = 3, σ = 0.3 known)
/// and two outliers; a, b ~ N(0, 3²). Reference: midpoint quadrature on a 1200² grid of
/// (a, b) ∈ [−1.5, 2.5] × [0, 2.4] (the posterior sd are about 0.15 and 0.06).
#[test]
fn student_t_line_with_outliers_against_quadrature() {
    let dir = tempfile::tempdir().unwrap();
    let x: Vec<f64> = (0..10).map(|i| 0.5 * i as f64).collect();
    let noise = [0.12, -0.25, 0.31, 0.05, -4.0, -0.18, 0.22, 3.5, -0.07, 0.15];
    let y: Vec<f64> = x.iter().zip(&noise).map(|(x, e)| 0.5 + 1.2 * x + e).collect();
    write_data(dir.path(), "line.json", &y);
    let (nu, sigma) = (3.0, 0.3);
    let c = ln_gamma((nu + 1.0) / 2.0) - ln_gamma(nu / 2.0) - 0.5 * (nu * std::f64::consts::PI).ln() - f64::ln(sigma);
    let ln_normal = |v: f64, sd: f64| -0.5 * (v / sd).powi(2) - (sd * (2.0 * std::f64::consts::PI).sqrt()).ln();
    let (a, da) = midpoints(-1.5, 2.5, 1200);
    let (b, db) = midpoints(0.0, 2.4, 1200);
    let ln_f: Vec<Vec<f64>> = a
        .iter()
        .map(|&a| {
            b.iter()
                .map(|&b| {
                    let ll: f64 = x
                        .iter()
                        .zip(&y)
                        .map(|(x, y)| {
                            let z = (y - a - b * x) / sigma;
                            c - (nu + 1.0) / 2.0 * (1.0 + z * z / nu).ln()
                        })
                        .sum();
                    ll + ln_normal(a, 3.0) + ln_normal(b, 3.0)
                })
                .collect()
        })
        .collect();
    let reference = grid_moments(["a", "b"], &a, &b, &ln_f, da * db);
    let design: Vec<Vec<f64>> = x.iter().map(|x| vec![1.0, *x]).collect();
    let toml = format!(
        "[model]\ntype = \"linear_gaussian\"\nnames = [\"a\", \"b\"]\ndesign = {}\n\n\
         [noise]\ntype = \"student_t\"\nnu = 3.0\nsigma = 0.3\n\n[data]\nfile = \"line.json\"\n\n\
         [prior.a]\ntype = \"normal\"\nmean = 0.0\nsd = 3.0\n\n[prior.b]\ntype = \"normal\"\nmean = 0.0\nsd = 3.0\n\n{TMCMC}",
        design_toml(&design)
    );
    both("student-t", &toml, dir.path(), &reference);
}

// ---------------------------------------------------------------- correlated errors

/// Dense symmetric positive definite linear algebra for the exact Gaussian references
/// (written out here, independent of faer and of the code under test).
mod dense {
    /// Lower Cholesky factor of a symmetric positive definite matrix.
    pub fn cholesky(a: &[Vec<f64>]) -> Vec<Vec<f64>> {
        let n = a.len();
        let mut l = vec![vec![0.0; n]; n];
        for i in 0..n {
            for j in 0..=i {
                let s: f64 = a[i][j] - (0..j).map(|k| l[i][k] * l[j][k]).sum::<f64>();
                l[i][j] = if i == j { s.sqrt() } else { s / l[j][j] };
            }
        }
        l
    }

    /// A⁻¹ b for A = L Lᵀ.
    pub fn solve(l: &[Vec<f64>], b: &[f64]) -> Vec<f64> {
        let n = l.len();
        let mut y = vec![0.0; n];
        for i in 0..n {
            y[i] = (b[i] - (0..i).map(|k| l[i][k] * y[k]).sum::<f64>()) / l[i][i];
        }
        let mut x = vec![0.0; n];
        for i in (0..n).rev() {
            x[i] = (y[i] - (i + 1..n).map(|k| l[k][i] * x[k]).sum::<f64>()) / l[i][i];
        }
        x
    }

    pub fn inverse(a: &[Vec<f64>]) -> Vec<Vec<f64>> {
        let l = cholesky(a);
        let n = a.len();
        let cols: Vec<Vec<f64>> =
            (0..n).map(|j| solve(&l, &(0..n).map(|i| f64::from(i == j)).collect::<Vec<_>>())).collect();
        (0..n).map(|i| (0..n).map(|j| cols[j][i]).collect()).collect()
    }

    pub fn ln_det(a: &[Vec<f64>]) -> f64 {
        cholesky(a).iter().enumerate().map(|(i, r)| 2.0 * r[i].ln()).sum()
    }
}

/// The exact posterior and evidence of y = Xθ + e, e ~ N(0, Σ), θ ~ N(m, S).
fn gaussian_linear_reference(
    names: &[&str],
    x: &[Vec<f64>],
    y: &[f64],
    sigma: &[Vec<f64>],
    m: &[f64],
    s: &[Vec<f64>],
) -> Reference {
    let (n, p) = (x.len(), m.len());
    let si = dense::inverse(sigma);
    let s_inv = dense::inverse(s);
    // Posterior precision S⁻¹ + XᵀΣ⁻¹X and mean C (S⁻¹m + XᵀΣ⁻¹y).
    let mut prec = s_inv.clone();
    let mut rhs: Vec<f64> = (0..p).map(|k| (0..p).map(|l| s_inv[k][l] * m[l]).sum()).collect();
    for k in 0..p {
        for i in 0..n {
            for j in 0..n {
                rhs[k] += x[i][k] * si[i][j] * y[j];
                for l in 0..p {
                    prec[k][l] += x[i][k] * si[i][j] * x[j][l];
                }
            }
        }
    }
    let cov = dense::inverse(&prec);
    let mean: Vec<f64> = (0..p).map(|k| (0..p).map(|l| cov[k][l] * rhs[l]).sum()).collect();
    // Evidence: y ~ N(Xm, Σ + X S Xᵀ).
    let marg: Vec<Vec<f64>> = (0..n)
        .map(|i| {
            (0..n)
                .map(|j| {
                    sigma[i][j] + (0..p).map(|k| (0..p).map(|l| x[i][k] * s[k][l] * x[j][l]).sum::<f64>()).sum::<f64>()
                })
                .collect()
        })
        .collect();
    let r: Vec<f64> = (0..n).map(|i| y[i] - (0..p).map(|k| x[i][k] * m[k]).sum::<f64>()).collect();
    let w = dense::solve(&dense::cholesky(&marg), &r);
    let quad: f64 = r.iter().zip(&w).map(|(a, b)| a * b).sum();
    let ln_z = -0.5 * (quad + dense::ln_det(&marg) + n as f64 * (2.0 * std::f64::consts::PI).ln());
    Reference { names: names.iter().map(|s| s.to_string()).collect(), mean, cov, log_evidence: Some(ln_z), modes: None }
}

const PHI: f64 = 0.6;
const SIGMA: f64 = 0.2;

/// A line y = a + b t at t = 0, 1/40, ..., 39/40 with AR(1) errors (φ = 0.6, marginal σ =
/// 0.2), from a fixed seed.
fn ar1_line() -> (Vec<Vec<f64>>, Vec<f64>) {
    let mut rng = pisces_core::rng::stream(7, 0, 0);
    let normal = pisces_core::Univariate::Normal { mean: 0.0, sd: 1.0 };
    let x: Vec<Vec<f64>> = (0..40).map(|i| vec![1.0, i as f64 / 40.0]).collect();
    let mut e = 0.0;
    let y = x
        .iter()
        .enumerate()
        .map(|(i, row)| {
            let z = normal.sample(&mut rng);
            e = if i == 0 { SIGMA * z } else { PHI * e + SIGMA * (1.0 - PHI * PHI).sqrt() * z };
            0.3 + 0.8 * row[1] + e
        })
        .collect();
    (x, y)
}

fn ar1_covariance(n: usize) -> Vec<Vec<f64>> {
    (0..n).map(|i| (0..n).map(|j| SIGMA * SIGMA * PHI.powi((i as i32 - j as i32).abs())).collect()).collect()
}

fn line_config(noise: &str, prior: &str) -> String {
    let (x, _) = ar1_line();
    format!(
        "[model]\ntype = \"linear_gaussian\"\nnames = [\"a\", \"b\"]\ndesign = {}\n\n[noise]\n{noise}\n\n\
         [data]\nfile = \"ar1.json\"\n\n{prior}\n{TMCMC}",
        design_toml(&x)
    )
}

const NORMAL_PRIORS: &str =
    "[prior.a]\ntype = \"normal\"\nmean = 0.0\nsd = 2.0\n\n[prior.b]\ntype = \"normal\"\nmean = 0.0\nsd = 2.0\n";

/// AR(1) errors given as `ar1` and as the same covariance in a file: both against the exact
/// Gaussian answer, and the two spellings' ln Z within their combined Monte Carlo error
/// (4 reported se). Negative control: the AR(1) run against the posterior that treats the
/// errors as independent (same σ) must fail.
#[test]
fn ar1_and_covariance_file_against_exact_gaussian() {
    let dir = tempfile::tempdir().unwrap();
    let (x, y) = ar1_line();
    write_data(dir.path(), "ar1.json", &y);
    let mut csv = String::from("# sigma^2 phi^|i-j|, sigma = 0.2, phi = 0.6\n");
    for row in ar1_covariance(y.len()) {
        writeln!(csv, "{}", row.iter().map(|v| format!("{v:?}")).collect::<Vec<_>>().join(",")).unwrap();
    }
    std::fs::write(dir.path().join("cov.csv"), csv).unwrap();
    let prior_cov = vec![vec![4.0, 0.0], vec![0.0, 4.0]];
    let exact = gaussian_linear_reference(&["a", "b"], &x, &y, &ar1_covariance(y.len()), &[0.0, 0.0], &prior_cov);
    let ar1 = line_config(&format!("type = \"ar1\"\nsigma = {SIGMA}\nphi = {PHI}"), NORMAL_PRIORS);
    let file = line_config("type = \"gaussian_covariance\"\ncovariance = \"cov.csv\"", NORMAL_PRIORS);
    both("ar1", &ar1, dir.path(), &exact);
    both("covariance file", &file, dir.path(), &exact);

    let z = |toml: &str, label: &str| {
        let s = Setup::with_reference(label, toml, dir.path(), &[], exact.clone());
        let e = s.run().log_evidence.expect("TMCMC estimates ln Z");
        (e.value, e.std_error)
    };
    let ((z1, se1), (z2, se2)) = (z(&ar1, "ar1"), z(&file, "file"));
    assert!((z1 - z2).abs() <= 4.0 * (se1 * se1 + se2 * se2).sqrt(), "ln Z {z1} (ar1) vs {z2} (file)");

    let iid: Vec<Vec<f64>> =
        (0..y.len()).map(|i| (0..y.len()).map(|j| if i == j { SIGMA * SIGMA } else { 0.0 }).collect()).collect();
    let wrong = gaussian_linear_reference(&["a", "b"], &x, &y, &iid, &[0.0, 0.0], &prior_cov);
    let s = Setup::with_reference("ar1 vs the iid reference (negative control)", &ar1, dir.path(), &[], wrong);
    run_checked(&s).assert_failed();
}

// ---------------------------------------------------------------- joint priors

/// A correlated normal prior N(m, S) over (a, b) (correlation 0.8) on the 2-D
/// linear-Gaussian toy (examples/toy/linear_gaussian_2d.toml, known σ = 0.5): exact.
#[test]
fn multivariate_normal_prior_on_linear_gaussian() {
    let toy = pisces_harness::examples_dir();
    let text = std::fs::read_to_string(toy.join("linear_gaussian_2d.toml")).unwrap();
    let data: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(toy.join("linear_gaussian_2d.json")).unwrap()).unwrap();
    let y: Vec<f64> = data["values"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    let x: Vec<Vec<f64>> = (0..8).map(|i| vec![1.0, 0.25 * i as f64]).collect();
    let (m, s) = (vec![0.5, -0.2], vec![vec![1.0, 0.8], vec![0.8, 1.0]]);
    let noise: Vec<Vec<f64>> = (0..8).map(|i| (0..8).map(|j| if i == j { 0.25 } else { 0.0 }).collect()).collect();
    let exact = gaussian_linear_reference(&["a", "b"], &x, &y, &noise, &m, &s);
    let prior = "prior={ ab = { type = \"multivariate_normal\", parameters = [\"a\", \"b\"], mean = [0.5, -0.2], \
                 covariance = [[1.0, 0.8], [0.8, 1.0]] } }";
    let n = "sampler.samples=6000";
    for (name, sets) in [("tmcmc", vec![prior, n]), ("surrogate", vec![prior, n, SURROGATE])] {
        let s = Setup::with_reference(&format!("mvn prior ({name})"), &text, &toy, &sets, exact.clone());
        run_checked(&s).assert_passed();
    }
}
