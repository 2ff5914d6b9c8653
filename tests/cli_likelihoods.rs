//! The open noise models and joint priors end to end through the `pisces` binary: bad
//! input refused (exit code 2, one message naming the file and the field or value),
//! `pisces synth` drawing from non-Gaussian noise models, sequential updating with a
//! `from_run` prior against the exact posterior of all the data, SBC with a
//! `multivariate_normal` prior, and a Student-t run with ν estimated, plotted.
//!
//! Every problem is a straight line y = a + b·x (`linear_gaussian`), so that each run
//! takes milliseconds.

mod cli_common;
use cli_common::*;
use pisces_core::Dataset;
use std::fmt::Write as _;
use std::path::Path;

/// The default design: x = 0, 0.5, 1, ...
fn default_x(n: usize) -> Vec<f64> {
    (0..n).map(|i| 0.5 * i as f64).collect()
}

/// Write `NAME.json` (the data `values`, channel `y`) and `NAME.toml`: y = a + b·x at `x`
/// with the `[noise]` table body `noise`, and the prior tables `priors` (normal N(0, 2²)
/// priors on a and b when empty). Returns the configuration's file name.
fn write_problem(dir: &Path, name: &str, x: &[f64], noise: &str, values: &[f64], priors: &str) -> String {
    let data = serde_json::json!({ "values": values, "channels": vec!["y"; values.len()] });
    std::fs::write(dir.join(format!("{name}.json")), data.to_string()).unwrap();
    let design: Vec<String> = x.iter().map(|x| format!("[1.0, {x:?}]")).collect();
    let priors = if priors.is_empty() {
        "[prior.a]\ntype = \"normal\"\nmean = 0.0\nsd = 2.0\n\n[prior.b]\ntype = \"normal\"\nmean = 0.0\nsd = 2.0\n"
    } else {
        priors
    };
    let text = format!(
        "[model]\ntype = \"linear_gaussian\"\nnames = [\"a\", \"b\"]\ndesign = [{}]\n\n[noise]\n{noise}\n\n\
         [data]\nfile = \"{name}.json\"\n\n{priors}\n[sampler]\ntype = \"tmcmc\"\nsamples = 300\nseed = 7\n",
        design.join(", ")
    );
    let file = format!("{name}.toml");
    std::fs::write(dir.join(&file), text).unwrap();
    file
}

/// Positive data on the default design: y ≈ 0.5 + 0.6 x.
const GOOD: [f64; 6] = [0.52, 0.71, 1.13, 1.42, 1.69, 2.04];

/// `pisces run FILE` must be refused: exit code 2, no panic, one line `error: ...` naming
/// the configuration and every needle, nothing on stdout and no run directory.
fn expect_bad(dir: &Path, file: &str, needles: &[&str]) {
    let out = dir.join(format!("out_{file}"));
    let args = ["run", file, "--out", out.to_str().unwrap(), "--quiet"];
    let o = run_in(dir, &args);
    assert_refused(&o, &args, needles);
    let err = stderr(&o);
    assert!(err.starts_with("error: "), "{file}: {err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{file}: not a one-paragraph message:\n{err}");
    assert!(err.contains(file), "{file}: the message does not name the configuration:\n{err}");
    assert!(stdout(&o).is_empty(), "{file}: something on stdout: {}", stdout(&o));
    assert!(!out.exists(), "{file}: the run directory {} was created", out.display());
}

/// Write a `#`-commented CSV matrix.
fn write_matrix(dir: &Path, name: &str, m: &[Vec<f64>]) {
    let mut text = String::from("# covariance of the test's errors\n");
    for row in m {
        let r: Vec<String> = row.iter().map(|v| format!("{v:?}")).collect();
        let _ = writeln!(text, "{}", r.join(", "));
    }
    std::fs::write(dir.join(name), text).unwrap();
}

/// 0.25·I of size n, with `edit` applied.
fn scaled_identity(n: usize, edit: impl Fn(&mut Vec<Vec<f64>>)) -> Vec<Vec<f64>> {
    let mut m: Vec<Vec<f64>> = (0..n).map(|i| (0..n).map(|j| if i == j { 0.25 } else { 0.0 }).collect()).collect();
    edit(&mut m);
    m
}

#[test]
fn data_that_the_noise_model_cannot_produce_are_refused() {
    let dir = tempdir();
    let d = dir.path();
    let x = default_x(6);
    // The good cases run: the refusals below are about the values alone.
    for (name, noise, values) in [
        ("counts_ok", "type = \"poisson\"", [1.0, 2.0, 2.0, 3.0, 4.0, 4.0]),
        ("lognormal_ok", "type = \"log_normal\"\nsigma = 0.2", GOOD),
    ] {
        let pr = "[prior.a]\ntype = \"uniform\"\nlow = 0.1\nhigh = 3.0\n\n\
                  [prior.b]\ntype = \"uniform\"\nlow = 0.0\nhigh = 2.0\n";
        let f = write_problem(d, name, &x, noise, &values, pr);
        assert_ok(&run_in(d, &["run", &f, "--out", name, "-q"]));
    }

    let f = write_problem(d, "counts_neg", &x, "type = \"poisson\"", &[1.0, 2.0, -1.0, 3.0, 4.0, 4.0], "");
    expect_bad(d, &f, &["counts_neg.json", "value 3", "-1", "non-negative integers"]);
    let f = write_problem(d, "counts_frac", &x, "type = \"poisson\"", &[1.0, 2.0, 2.0, 3.0, 4.5, 4.0], "");
    expect_bad(d, &f, &["counts_frac.json", "value 5", "4.5", "non-negative integers"]);
    let f = write_problem(
        d,
        "nb_frac",
        &x,
        "type = \"negative_binomial\"\ndispersion = 3.0",
        &[0.5, 2.0, 2.0, 3.0, 4.0, 4.0],
        "",
    );
    expect_bad(d, &f, &["nb_frac.json", "value 1", "0.5"]);
    let f = write_problem(d, "ln_zero", &x, "type = \"log_normal\"\nsigma = 0.2", &[0.5, 0.0, 1.0, 1.4, 1.7, 2.0], "");
    expect_bad(d, &f, &["ln_zero.json", "value 2", "is 0", "positive"]);
    let f = write_problem(d, "ln_neg", &x, "type = \"log_normal\"", &[0.5, 0.7, 1.0, 1.4, 1.7, -2.0], "");
    expect_bad(d, &f, &["ln_neg.json", "value 6", "-2", "positive"]);
}

#[test]
fn bad_covariance_files_are_refused() {
    let dir = tempdir();
    let d = dir.path();
    let x = default_x(6);
    let noise = |file: &str| format!("type = \"gaussian_covariance\"\ncovariance = \"{file}\"");
    // The good file runs.
    write_matrix(d, "cov_ok.csv", &scaled_identity(6, |_| {}));
    let f = write_problem(d, "cov_ok", &x, &noise("cov_ok.csv"), &GOOD, "");
    assert_ok(&run_in(d, &["run", &f, "--out", "cov_ok_run", "-q"]));

    write_matrix(d, "cov_small.csv", &scaled_identity(3, |_| {}));
    let f = write_problem(d, "small", &x, &noise("cov_small.csv"), &GOOD, "");
    expect_bad(d, &f, &["noise.covariance", "cov_small.csv", "3×3", "6 outputs"]);
    write_matrix(d, "cov_asym.csv", &scaled_identity(6, |m| (m[1][3], m[3][1]) = (0.1, 0.05)));
    let f = write_problem(d, "asym", &x, &noise("cov_asym.csv"), &GOOD, "");
    expect_bad(d, &f, &["noise.covariance", "cov_asym.csv", "not symmetric", "(4, 2)", "(2, 4)"]);
    // Eigenvalues of the block [[0.25, 0.5], [0.5, 0.25]]: 0.75 and -0.25; the rest 0.25.
    write_matrix(d, "cov_npd.csv", &scaled_identity(6, |m| (m[2][4], m[4][2]) = (0.5, 0.5)));
    let f = write_problem(d, "npd", &x, &noise("cov_npd.csv"), &GOOD, "");
    expect_bad(
        d,
        &f,
        &["noise.covariance", "cov_npd.csv", "not positive definite", "smallest eigenvalue is -2.500e-1"],
    );
    let f = write_problem(d, "nofile", &x, &noise("cov_missing.csv"), &GOOD, "");
    expect_bad(d, &f, &["noise.covariance", "cov_missing.csv"]);
}

#[test]
fn known_noise_parameters_out_of_range_are_refused() {
    let dir = tempdir();
    let d = dir.path();
    let x = default_x(6);
    // In range, they run.
    for (name, noise) in [
        ("phi_ok", "type = \"ar1\"\nsigma = 0.3\nphi = -0.9"),
        ("nu_ok", "type = \"student_t\"\nsigma = 0.3\nnu = 0.5"),
    ] {
        let f = write_problem(d, name, &x, noise, &GOOD, "");
        assert_ok(&run_in(d, &["run", &f, "--out", name, "-q"]));
    }
    for (name, phi) in [("phi_big", "1.2"), ("phi_one", "1.0"), ("phi_minus_one", "-1.0"), ("phi_low", "-3.5")] {
        let f = write_problem(d, name, &x, &format!("type = \"ar1\"\nsigma = 0.3\nphi = {phi}"), &GOOD, "");
        let shown = phi.trim_end_matches(".0");
        expect_bad(d, &f, &["noise.phi", "(−1, 1)", &format!("got {shown}")]);
    }
    for (name, nu) in [("nu_zero", "0.0"), ("nu_neg", "-2.0")] {
        let f = write_problem(d, name, &x, &format!("type = \"student_t\"\nsigma = 0.3\nnu = {nu}"), &GOOD, "");
        let shown = nu.trim_end_matches(".0");
        expect_bad(d, &f, &["noise.nu", "> 0", &format!("got {shown}")]);
    }
    let f = write_problem(d, "disp_zero", &x, "type = \"negative_binomial\"\ndispersion = 0.0", &[1.0; 6], "");
    expect_bad(d, &f, &["noise.dispersion", "> 0"]);
}

/// The `[prior.ab]` multivariate normal over a and b with `covariance`.
fn mvn_prior(parameters: &str, covariance: &str) -> String {
    format!(
        "[prior.ab]\ntype = \"multivariate_normal\"\nparameters = {parameters}\nmean = [0.5, 0.5]\ncovariance = {covariance}\n"
    )
}

#[test]
fn bad_joint_priors_are_refused() {
    let dir = tempdir();
    let d = dir.path();
    let x = default_x(6);
    let known = "type = \"gaussian_known\"\nsigma = 0.3";
    let f = write_problem(d, "mvn_ok", &x, known, &GOOD, &mvn_prior("[\"a\", \"b\"]", "[[1.0, 0.5], [0.5, 1.0]]"));
    assert_ok(&run_in(d, &["run", &f, "--out", "mvn_ok", "-q"]));

    // Eigenvalues 1 ± 1.5: the smallest is -0.5.
    let f = write_problem(d, "mvn_npd", &x, known, &GOOD, &mvn_prior("[\"a\", \"b\"]", "[[1.0, 1.5], [1.5, 1.0]]"));
    expect_bad(d, &f, &["prior.ab", "not positive definite", "smallest eigenvalue is -0.5"]);
    let f = write_problem(d, "mvn_asym", &x, known, &GOOD, &mvn_prior("[\"a\", \"b\"]", "[[1.0, 0.5], [0.2, 1.0]]"));
    expect_bad(d, &f, &["prior.ab", "symmetric"]);
    let f = write_problem(d, "mvn_unknown", &x, known, &GOOD, &mvn_prior("[\"a\", \"c\"]", "[[1.0, 0.5], [0.5, 1.0]]"));
    expect_bad(d, &f, &["prior.ab", "`c`", "not a parameter", "a, b"]);
    // b twice: once in the joint table, once on its own.
    let twice = mvn_prior("[\"a\", \"b\"]", "[[1.0, 0.5], [0.5, 1.0]]")
        + "\n[prior.b]\ntype = \"normal\"\nmean = 0.0\nsd = 1.0\n";
    let f = write_problem(d, "mvn_twice", &x, known, &GOOD, &twice);
    expect_bad(d, &f, &["`b`"]);
    // a has no prior at all.
    let f = write_problem(
        d,
        "mvn_short",
        &x,
        known,
        &GOOD,
        &mvn_prior("[\"b\"]", "[[1.0]]").replace("[0.5, 0.5]", "[0.5]"),
    );
    expect_bad(d, &f, &["`a`"]);
}

#[test]
fn bad_from_run_priors_are_refused() {
    let dir = tempdir();
    let d = dir.path();
    let x = default_x(6);
    let known = "type = \"gaussian_known\"\nsigma = 0.3";
    // An earlier run over c and d (another problem), and one over a and b.
    let other =
        "[prior.c]\ntype = \"normal\"\nmean = 0.0\nsd = 2.0\n\n[prior.d]\ntype = \"normal\"\nmean = 0.0\nsd = 2.0\n";
    let f = write_problem(d, "cd", &x, known, &GOOD, other);
    let text = std::fs::read_to_string(d.join(&f)).unwrap().replace("[\"a\", \"b\"]", "[\"c\", \"d\"]");
    std::fs::write(d.join(&f), text).unwrap();
    assert_ok(&run_in(d, &["run", &f, "--out", "runs/cd", "-q"]));
    let f = write_problem(d, "ab", &x, known, &GOOD, "");
    assert_ok(&run_in(d, &["run", &f, "--out", "runs/ab", "-q"]));
    let from = |run: &str, extra: &str| format!("[prior.prev]\ntype = \"from_run\"\nrun = \"{run}\"\n{extra}");
    let f = write_problem(d, "from_ok", &x, known, &GOOD, &from("runs/ab", ""));
    assert_ok(&run_in(d, &["run", &f, "--out", "from_ok", "-q"]));

    let f = write_problem(d, "from_missing", &x, known, &GOOD, &from("runs/nowhere", ""));
    expect_bad(d, &f, &["prior.prev", "runs/nowhere", "not found"]);
    std::fs::create_dir_all(d.join("runs/empty")).unwrap();
    let f = write_problem(d, "from_empty", &x, known, &GOOD, &from("runs/empty", ""));
    expect_bad(d, &f, &["prior.prev", "runs/empty", "no samples.csv"]);
    // Another parameter set, taken whole or named: the message lists what the run holds.
    let f = write_problem(d, "from_other", &x, known, &GOOD, &from("runs/cd", ""));
    expect_bad(d, &f, &["prior.prev", "runs/cd", "holds parameters c, d", "`c` is not a parameter"]);
    let f = write_problem(d, "from_other_named", &x, known, &GOOD, &from("runs/cd", "parameters = [\"a\", \"b\"]\n"));
    expect_bad(d, &f, &["prior.prev", "runs/cd", "holds parameters c, d", "`a`"]);
}

/// Whether every value is a non-negative integer.
fn counts(values: &[f64]) -> bool {
    values.iter().all(|v| *v >= 0.0 && v.fract() == 0.0)
}

#[test]
fn synth_draws_counts_and_the_run_on_them_succeeds() {
    let dir = tempdir();
    let d = dir.path();
    let x: Vec<f64> = (0..20).map(f64::from).collect();
    let priors = "[prior.a]\ntype = \"uniform\"\nlow = 0.1\nhigh = 6.0\n\n[prior.b]\ntype = \"uniform\"\nlow = 0.0\nhigh = 2.0\n";
    let f = write_problem(d, "counts", &x, "type = \"poisson\"", &[0.0; 20], priors);
    let text = std::fs::read_to_string(d.join(&f)).unwrap().replace("names = ", "nominal = [2.0, 0.5]\nnames = ");
    std::fs::write(d.join(&f), text).unwrap();

    // Poisson has no parameters: no --noise needed.
    let o = run_in(d, &["synth", &f, "--seed", "4", "--out", "counts_data.json"]);
    assert_ok(&o);
    let ds = Dataset::read(&d.join("counts_data.json")).unwrap();
    assert_eq!(ds.values.len(), 20);
    assert!(counts(&ds.values), "not counts: {:?}", ds.values);
    let clean: Vec<f64> = x.iter().map(|x| 2.0 + 0.5 * x).collect();
    assert_ne!(ds.values, clean, "no noise was drawn");
    // Σ d ~ Poisson(Σ μ = 135): within 5 sd.
    let (sum, mu): (f64, f64) = (ds.values.iter().sum(), clean.iter().sum());
    assert!((sum - mu).abs() < 5.0 * mu.sqrt(), "Σ d = {sum}, Σ μ = {mu}");
    assert_eq!(ds.meta.nominal.get("a"), Some(&2.0));
    // Another seed, other counts.
    assert_ok(&run_in(d, &["synth", &f, "--seed", "5", "--out", "counts_other.json", "-q"]));
    assert_ne!(Dataset::read(&d.join("counts_other.json")).unwrap().values, ds.values);

    let o = run_in(d, &["run", &f, "--set", "data.file=\"counts_data.json\"", "--out", "counts_run", "-q"]);
    assert_ok(&o);
    let s = read_json(&d.join("counts_run/summary.json"));
    for (i, truth) in [2.0, 0.5].iter().enumerate() {
        let p = &s["parameters"][i];
        let (mean, sd) = (p["mean"].as_f64().unwrap(), p["sd"].as_f64().unwrap());
        assert!((mean - truth).abs() < 4.0 * sd, "{}: {mean} ± {sd}, truth {truth}", p["name"]);
    }

    // Poisson has no parameters to give.
    let args = ["synth", f.as_str(), "--noise-param", "dispersion=3", "--out", "x.json"];
    assert_refused(&run_in(d, &args), &args, &["--noise-param dispersion", "none"]);
    assert!(!d.join("x.json").exists());
}

#[test]
fn synth_with_ar1_noise_records_phi_and_checks_noise_params() {
    let dir = tempdir();
    let d = dir.path();
    // 400 outputs, so that the residuals' lag-one correlation is known to about ±0.04.
    let n = 400;
    let x: Vec<f64> = (0..n).map(|i| i as f64 / n as f64).collect();
    let priors = "[prior.a]\ntype = \"uniform\"\nlow = 0.0\nhigh = 4.0\n\n[prior.b]\ntype = \"uniform\"\nlow = 0.0\nhigh = 4.0\n\n\
                  [prior.sigma]\ntype = \"uniform\"\nlow = 0.0\nhigh = 1.0\n\n[prior.phi]\ntype = \"uniform\"\nlow = -0.99\nhigh = 0.99\n";
    let f = write_problem(d, "ar", &x, "type = \"ar1\"", &vec![0.0; n], priors);
    let text = std::fs::read_to_string(d.join(&f)).unwrap().replace("names = ", "nominal = [1.0, 2.0]\nnames = ");
    std::fs::write(d.join(&f), text).unwrap();

    let args =
        ["synth", f.as_str(), "--noise", "0.05", "--noise-param", "phi=0.6", "--seed", "3", "--out", "ar_data.json"];
    assert_ok(&run_in(d, &args));
    let ds = Dataset::read(&d.join("ar_data.json")).unwrap();
    let clean: Vec<f64> = x.iter().map(|x| 1.0 + 2.0 * x).collect();
    let beta = clean.iter().map(|v| v.abs()).sum::<f64>() / n as f64;
    assert_eq!(ds.meta.nominal.get("phi"), Some(&0.6), "{:?}", ds.meta.nominal);
    let sigma = ds.meta.nominal.get("sigma").copied().expect("σ recorded");
    assert!((sigma - 0.05 * beta).abs() < 1e-12, "σ = {sigma}, want γβ = {}", 0.05 * beta);
    assert_eq!(ds.meta.noise_level, Some(0.05));
    assert!(ds.meta.description.contains("--noise-param phi=0.6"), "{}", ds.meta.description);
    // The residuals are an AR(1) series of sd σ and lag-one correlation φ.
    let r: Vec<f64> = ds.values.iter().zip(&clean).map(|(v, c)| v - c).collect();
    let var = r.iter().map(|r| r * r).sum::<f64>() / n as f64;
    let lag1 = r.windows(2).map(|w| w[0] * w[1]).sum::<f64>() / (n - 1) as f64 / var;
    assert!((lag1 - 0.6).abs() < 0.15, "lag-one correlation {lag1}, want 0.6");
    assert!((var.sqrt() / sigma - 1.0).abs() < 0.2, "residual sd {} vs σ {sigma}", var.sqrt());
    // The plot shows φ with its nominal value.
    assert_ok(&run_in(d, &["run", &f, "--set", "data.file=\"ar_data.json\"", "--out", "ar_run", "-q"]));
    let o = run_in(d, &["plot", "--table", "ar_run"]);
    assert_ok(&o);
    let row = stdout(&o).lines().find(|l| l.contains(" φ ")).map(str::to_string);
    assert!(row.as_deref().is_some_and(|r| r.contains("0.6000")), "no φ row with nominal 0.6: {}", stdout(&o));

    // φ is estimated, so it needs a value; an unknown name is refused; so is a φ outside (−1, 1).
    let cases: &[(&[&str], &[&str])] = &[
        (&["synth", &f, "--noise", "0.05", "--out", "x.json"], &["`phi`", "--noise-param phi=VALUE"]),
        (
            &[
                "synth",
                &f,
                "--noise",
                "0.05",
                "--noise-param",
                "phi=0.6",
                "--noise-param",
                "rho=0.3",
                "--out",
                "x.json",
            ],
            &["--noise-param rho", "sigma, phi"],
        ),
        (&["synth", &f, "--noise", "0.05", "--noise-param", "phi", "--out", "x.json"], &["NAME=VALUE"]),
        (&["synth", &f, "--noise", "0.05", "--noise-param", "phi=high", "--out", "x.json"], &["`high`"]),
        (&["synth", &f, "--noise", "0.05", "--noise-param", "phi=1.5", "--out", "x.json"], &["phi = 1.5"]),
        (&["synth", &f, "--noise-param", "phi=0.6", "--out", "x.json"], &["`sigma`", "--noise"]),
    ];
    for (args, needles) in cases {
        let o = run_in(d, args);
        assert_refused(&o, args, needles);
        assert_eq!(stderr(&o).trim_end().lines().count(), 1, "{args:?}: {}", stderr(&o));
    }
    assert!(!d.join("x.json").exists(), "bad input left a data file");
    // σ given by --noise-param instead of --noise.
    let args = ["synth", f.as_str(), "--noise-param", "phi=0.6", "--noise-param", "sigma=0.1", "--out", "y.json", "-q"];
    assert_ok(&run_in(d, &args));
    assert_eq!(Dataset::read(&d.join("y.json")).unwrap().meta.nominal.get("sigma"), Some(&0.1));
}

/// A deterministic standard-normal-ish sequence (sum of uniforms from a fixed LCG).
fn noise_sequence(n: usize, seed: u64) -> Vec<f64> {
    let mut s = seed;
    let mut uniform = || {
        s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (s >> 11) as f64 / (1u64 << 53) as f64
    };
    (0..n).map(|_| (0..12).map(|_| uniform()).sum::<f64>() - 6.0).collect()
}

/// The exact posterior N(m, S) of θ = (a, b) for y = a + b x + N(0, σ²) errors and the prior
/// N(m0, S0): mean and covariance.
fn exact_posterior(x: &[f64], y: &[f64], sigma: f64, m0: [f64; 2], s0: [[f64; 2]; 2]) -> ([f64; 2], [[f64; 2]; 2]) {
    let inv = |m: [[f64; 2]; 2]| {
        let det = m[0][0] * m[1][1] - m[0][1] * m[1][0];
        [[m[1][1] / det, -m[0][1] / det], [-m[1][0] / det, m[0][0] / det]]
    };
    let p0 = inv(s0);
    let w = 1.0 / (sigma * sigma);
    let (sx, sxx) = (x.iter().sum::<f64>(), x.iter().map(|x| x * x).sum::<f64>());
    let (sy, sxy) = (y.iter().sum::<f64>(), x.iter().zip(y).map(|(x, y)| x * y).sum::<f64>());
    let p = [[p0[0][0] + w * x.len() as f64, p0[0][1] + w * sx], [p0[1][0] + w * sx, p0[1][1] + w * sxx]];
    let s = inv(p);
    let h = [p0[0][0] * m0[0] + p0[0][1] * m0[1] + w * sy, p0[1][0] * m0[0] + p0[1][1] * m0[1] + w * sxy];
    ([s[0][0] * h[0] + s[0][1] * h[1], s[1][0] * h[0] + s[1][1] * h[1]], s)
}

/// Monte Carlo standard error of the average of the series `g` in sample order: batch means
/// over 20 and over 40 contiguous batches, the larger, and never below the independent-draw
/// value (as harness/src/check.rs: TMCMC writes each lineage's samples next to each other).
fn batch_se(g: &[f64]) -> f64 {
    let mean_var = |v: &[f64]| {
        let m = v.iter().sum::<f64>() / v.len() as f64;
        (m, v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() - 1) as f64)
    };
    let batches = |b: usize| {
        let size = g.len() / b;
        let means: Vec<f64> = (0..b).map(|i| mean_var(&g[i * size..(i + 1) * size]).0).collect();
        (mean_var(&means).1 / b as f64).sqrt()
    };
    batches(20).max(batches(40)).max((mean_var(g).1 / g.len() as f64).sqrt())
}

/// Per parameter of a run directory's samples.csv: the mean, the sd, and the Monte Carlo
/// standard errors of both (the sd's by the delta method from that of the variance).
fn moments_with_errors(run: &Path, n_params: usize) -> Vec<(f64, f64, f64, f64)> {
    let (header, rows) = read_csv(&run.join("samples.csv"));
    assert_eq!(&header[n_params..], ["ln_likelihood", "ln_prior"], "{header:?}");
    (0..n_params)
        .map(|j| {
            let col: Vec<f64> = rows.iter().map(|r| r[j]).collect();
            let n = col.len() as f64;
            let mean = col.iter().sum::<f64>() / n;
            let sq: Vec<f64> = col.iter().map(|v| (v - mean).powi(2)).collect();
            let sd = (sq.iter().sum::<f64>() / (n - 1.0)).sqrt();
            (mean, sd, batch_se(&col), batch_se(&sq) / (2.0 * sd))
        })
        .collect()
}

/// Sequential updating: run 1 on the first half of the data, run 2 on the second with run
/// 1's posterior (a Gaussian fit) as its prior, gives the exact posterior of all the data.
#[test]
fn sequential_updating_gives_the_posterior_of_all_the_data() {
    let dir = tempdir();
    let d = dir.path();
    let sigma = 0.3;
    let x: Vec<f64> = (0..16).map(|i| 0.5 + 0.1 * i as f64).collect();
    let eps = noise_sequence(16, 2024);
    let y: Vec<f64> = x.iter().zip(&eps).map(|(x, e)| 0.4 + 0.9 * x + sigma * e).collect();
    let (x1, x2) = x.split_at(8);
    let (y1, y2) = y.split_at(8);
    let known = format!("type = \"gaussian_known\"\nsigma = {sigma:?}");
    let samples = "--set=sampler.samples=3000";
    let first = write_problem(d, "first", x1, &known, y1, "");
    assert_ok(&run_in(d, &["run", &first, "--out", "first", "-q", samples]));
    // All of run 1's parameters (a and b: its noise is known), fitted by one Gaussian.
    let prior2 = "[prior.ab]\ntype = \"from_run\"\nrun = \"first\"\n";
    let second = write_problem(d, "second", x2, &known, y2, prior2);
    assert_ok(&run_in(d, &["run", &second, "--out", "second", "-q", samples, "--seed", "8"]));

    let prior = ([0.0, 0.0], [[4.0, 0.0], [0.0, 4.0]]);
    let (m, s) = exact_posterior(&x, &y, sigma, prior.0, prior.1);
    let run1 = moments_with_errors(&d.join("first"), 2);
    let run2 = moments_with_errors(&d.join("second"), 2);
    let summary = read_json(&d.join("second/summary.json"));
    // The wrong answers a broken from_run would give: run 2 under the original prior (the
    // first half forgotten), and under a fit without the correlation of a and b.
    let (m_forgot, s_forgot) = exact_posterior(x2, y2, sigma, prior.0, prior.1);
    let (m1, s1) = exact_posterior(x1, y1, sigma, prior.0, prior.1);
    let (m_diag, s_diag) = exact_posterior(x2, y2, sigma, m1, [[s1[0][0], 0.0], [0.0, s1[1][1]]]);
    for i in 0..2 {
        let p = &summary["parameters"][i];
        let name = p["name"].as_str().unwrap();
        let (mean, sd) = (p["mean"].as_f64().unwrap(), p["sd"].as_f64().unwrap());
        let (_, _, se_mean2, se_sd2) = run2[i];
        let (_, _, se_mean1, se_sd1) = run1[i];
        assert!((mean - run2[i].0).abs() < 1e-9 && (sd - run2[i].1).abs() < 1e-9, "summary.json vs samples.csv");
        // Tolerance: 4 Monte Carlo standard errors. Run 2's own (batch means over its
        // samples), and run 1's, which enters through the fitted prior's mean and
        // covariance: the data of run 2 only damp that error, so adding run 1's full
        // standard error in quadrature bounds it.
        let tol_mean = 4.0 * (se_mean2.powi(2) + se_mean1.powi(2)).sqrt();
        let tol_sd = 4.0 * (se_sd2.powi(2) + se_sd1.powi(2)).sqrt();
        let (exact_mean, exact_sd) = (m[i], s[i][i].sqrt());
        eprintln!(
            "{name}: mean {mean:.5} (exact {exact_mean:.5}, tol {tol_mean:.5}), sd {sd:.5} (exact {exact_sd:.5}, tol {tol_sd:.5})"
        );
        assert!((mean - exact_mean).abs() < tol_mean, "{name}: mean {mean} vs exact {exact_mean} (tol {tol_mean})");
        assert!((sd - exact_sd).abs() < tol_sd, "{name}: sd {sd} vs exact {exact_sd} (tol {tol_sd})");
        // The tolerances tell the exact answer from the broken ones.
        assert!(
            (m_forgot[i] - exact_mean).abs() > 3.0 * tol_mean
                || (s_forgot[i][i].sqrt() - exact_sd).abs() > 3.0 * tol_sd
        );
        assert!(
            (m_diag[i] - exact_mean).abs() > 2.0 * tol_mean || (s_diag[i][i].sqrt() - exact_sd).abs() > 2.0 * tol_sd
        );
    }

    // Run 2 plots, its corner plot named by parameter.
    let o = run_in(d, &["plot", "second"]);
    assert_ok(&o);
    for f in ["corner.png", "corner.svg", "stages.png", "stages.svg"] {
        assert!(d.join("second/plots").join(f).is_file(), "no {f}");
    }
    let labels = svg_texts(&d.join("second/plots/corner.svg"));
    assert!(labels.iter().any(|l| l == "a") && labels.iter().any(|l| l == "b"), "corner plot labels: {labels:?}");
}

/// The texts of an SVG picture's `<text>` elements, trimmed.
fn svg_texts(path: &Path) -> Vec<String> {
    let svg = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    svg.split("<text")
        .skip(1)
        .filter_map(|t| Some(t.split_once('>')?.1.split_once("</text>")?.0.trim().to_string()))
        .collect()
}

#[test]
fn sbc_runs_with_a_multivariate_normal_prior() {
    let dir = tempdir();
    let d = dir.path();
    let x = default_x(8);
    let priors = "[prior.ab]\ntype = \"multivariate_normal\"\nparameters = [\"a\", \"b\"]\nmean = [3.0, -2.0]\n\
                  covariance = [[0.04, 0.03], [0.03, 0.04]]\n\n[prior.sigma]\ntype = \"uniform\"\nlow = 0.2\nhigh = 1.0\n";
    let values: Vec<f64> = x.iter().map(|x| 3.0 - 2.0 * x).collect();
    let f = write_problem(d, "lg", &x, "type = \"gaussian\"", &values, priors);
    let o = run_in(d, &["sbc", &f, "-r", "4", "--out", "sbc", "-q"]);
    assert_ok(&o);
    assert!(stdout(&o).contains("failed replicates: 0"), "{}", stdout(&o));
    let ranks = std::fs::read_to_string(d.join("sbc/ranks.csv")).unwrap();
    assert_eq!(ranks.lines().count(), 1 + 4 * 3, "{ranks}");
    // The truths come from the joint prior: a within 5 sd (0.2) of 3, b of −2, and
    // a − b (sd 0.14 by the correlation 0.75) within 5 sd of 5.
    let mut truth = std::collections::BTreeMap::<(String, String), f64>::new();
    for line in ranks.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        truth.insert((f[0].to_string(), f[1].to_string()), f[2].parse().unwrap());
    }
    for r in 0..4 {
        let get = |p: &str| {
            truth
                .iter()
                .find(|((rep, par), _)| rep.parse::<u64>().ok() == Some(r) && par == p)
                .map(|(_, v)| *v)
                .unwrap()
        };
        let (a, b) = (get("a"), get("b"));
        assert!((a - 3.0).abs() < 1.0 && (b + 2.0).abs() < 1.0, "replicate {r}: a = {a}, b = {b}");
        assert!((a - b - 5.0).abs() < 5.0 * 0.02f64.sqrt(), "replicate {r}: a − b = {}", a - b);
    }
}

/// Student-t errors with ν estimated: the run finishes, the plots label σ and ν, and two
/// outliers do not drag the line.
#[test]
fn student_t_with_nu_estimated_runs_and_plots() {
    let dir = tempdir();
    let d = dir.path();
    let x: Vec<f64> = (0..20).map(|i| 0.1 * i as f64).collect();
    let eps = noise_sequence(20, 99);
    let mut y: Vec<f64> = x.iter().zip(&eps).map(|(x, e)| 1.0 + 2.0 * x + 0.1 * e).collect();
    y[5] += 3.0;
    y[14] -= 3.0;
    let priors = "[prior.a]\ntype = \"normal\"\nmean = 0.0\nsd = 5.0\n\n[prior.b]\ntype = \"normal\"\nmean = 0.0\nsd = 5.0\n\n\
                  [prior.sigma]\ntype = \"uniform\"\nlow = 0.01\nhigh = 2.0\n\n[prior.nu]\ntype = \"uniform\"\nlow = 1.0\nhigh = 30.0\n";
    let f = write_problem(d, "t", &x, "type = \"student_t\"", &y, priors);
    assert_ok(&run_in(d, &["run", &f, "--out", "t_run", "-q", "--set", "sampler.samples=1000"]));
    let s = read_json(&d.join("t_run/summary.json"));
    let names: Vec<&str> = s["parameters"].as_array().unwrap().iter().map(|p| p["name"].as_str().unwrap()).collect();
    assert_eq!(names, ["a", "b", "sigma", "nu"]);
    let mean = |i: usize| s["parameters"][i]["mean"].as_f64().unwrap();
    assert!((mean(0) - 1.0).abs() < 0.15 && (mean(1) - 2.0).abs() < 0.15, "the outliers dragged the line: {s}");
    assert!(mean(3) < 10.0, "ν should be small with 10σ outliers: {}", mean(3));

    let o = run_in(d, &["plot", "t_run"]);
    assert_ok(&o);
    for f in ["corner.png", "corner.svg", "stages.png", "stages.svg"] {
        let p = d.join("t_run/plots").join(f);
        assert!(p.is_file(), "no {f}");
        assert!(stdout(&o).contains(f), "plot does not list {f}");
    }
    let labels = svg_texts(&d.join("t_run/plots/corner.svg"));
    for l in ["a", "b", "σ", "ν"] {
        assert!(labels.iter().any(|t| t == l), "corner plot lacks the label {l}: {labels:?}");
    }
    let o = run_in(d, &["plot", "--table", "t_run"]);
    assert_ok(&o);
    let t = stdout(&o);
    assert!(t.lines().any(|l| l.contains(" ν ")) && t.lines().any(|l| l.contains(" σ ")), "{t}");
}
