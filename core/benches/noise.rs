//! ln_likelihood per evaluation: iid Gaussian vs AR(1) at 10 000 outputs (interleaved
//! repetitions), and the covariance model at n = 1000 and 2000 with its one-off build.
//!
//! Run: `cargo bench -p pisces-core --bench noise`. Measured on a shared 2-core AMD EPYC
//! (L3 16 MiB, load average about 5), two runs, median (best) per evaluation:
//! - n = 10 000: gaussian 126 (92) / 139 (132) µs, ar1 15.9 (10.1) / 17.8 (16.0) µs: ratio 0.13.
//! - gaussian_covariance: n = 1000: 189 (178) / 294 (272) µs; n = 2000: 3484 (3022) / 2059
//!   (1924) µs: 7–18× for 4× the entries, as the 16 MB packed factor at n = 2000 no longer
//!   fits the L3 cache. Build (read, parse, check, factor) 364 / 362 ms at n = 1000, 2079 /
//!   1536 ms at n = 2000; of that the faer Cholesky and inverse 86 / 99 ms and 819 / 483 ms.

use pisces_core::noise::{Ar1, CovarianceFiles, Factor, Gaussian, GaussianCovariance};
use pisces_core::{BuildContext, Dataset, DatasetMeta, NoiseConfig, NoiseModel};
use std::hint::black_box;
use std::time::Instant;

const REPS: usize = 31;

/// A data set of `n` outputs in one channel, and predictions.
fn problem(n: usize) -> (Dataset, Vec<f64>) {
    let values = (0..n).map(|i| (0.37 * i as f64).sin()).collect();
    let d = Dataset::new(values, vec!["x".into(); n], DatasetMeta::default()).unwrap();
    (d, (0..n).map(|i| 0.9 * (0.37 * i as f64).sin()).collect())
}

/// Seconds per call of `f`, over `calls` calls.
fn per_call(calls: usize, mut f: impl FnMut() -> f64) -> f64 {
    let t = Instant::now();
    for _ in 0..calls {
        black_box(f());
    }
    t.elapsed().as_secs_f64() / calls as f64
}

/// Median and best of `times`.
fn summary(times: &mut [f64]) -> (f64, f64) {
    times.sort_by(f64::total_cmp);
    (times[times.len() / 2], times[0])
}

/// Seconds per ln_likelihood call of `model` at `noise`, `calls` calls per repetition.
fn rep(model: &dyn NoiseModel, problem: &(Dataset, Vec<f64>), noise: &[f64], calls: usize) -> f64 {
    let (d, p) = problem;
    per_call(calls, || model.ln_likelihood(black_box(&d.values), black_box(p), black_box(noise)))
}

fn iid_vs_ar1() {
    let pb = problem(10_000);
    let ctx = BuildContext::new(".");
    let iid = Gaussian::default().build(&pb.0, &ctx).unwrap();
    let ar1 = Ar1::default().build(&pb.0, &ctx).unwrap();
    let (mut a, mut b) = (Vec::new(), Vec::new());
    for _ in 0..REPS {
        a.push(rep(iid.as_ref(), &pb, &[0.5], 200));
        b.push(rep(ar1.as_ref(), &pb, &[0.5, 0.6], 200));
    }
    let ((ma, ba), (mb, bb)) = (summary(&mut a), summary(&mut b));
    println!("n = 10000, {REPS} reps of 200 calls, interleaved:");
    println!("  gaussian (iid, σ estimated): median {:8.2} µs, best {:8.2} µs", ma * 1e6, ba * 1e6);
    println!("  ar1 (σ, φ estimated):        median {:8.2} µs, best {:8.2} µs", mb * 1e6, bb * 1e6);
    println!("  ratio ar1/iid: median {:.2}, best {:.2}", mb / ma, bb / ba);
}

/// The AR(1) correlation matrix φ^|i−j| (φ = 0.9) of n outputs, row-major.
fn matrix(n: usize) -> Vec<f64> {
    (0..n * n).map(|k| 0.9f64.powi((k / n).abs_diff(k % n) as i32)).collect()
}

fn covariance(n: usize, dir: &std::path::Path) {
    let a = matrix(n);
    let rows: Vec<String> = a.chunks(n).map(|r| r.iter().map(f64::to_string).collect::<Vec<_>>().join(",")).collect();
    let file = dir.join(format!("cov{n}.csv"));
    std::fs::write(&file, rows.join("\n")).unwrap();
    let pb = problem(n);
    let cfg = GaussianCovariance { covariance: CovarianceFiles::All(file), groups: Default::default(), scaled: true };
    let ctx = BuildContext::new(".");
    let mut build: Vec<f64> = (0..3).map(|_| per_call(1, || cfg.build(&pb.0, &ctx).map(|_| 0.0).unwrap())).collect();
    let mut factor: Vec<f64> = (0..3).map(|_| per_call(1, || Factor::new(&a, n).unwrap().ln_det)).collect();
    let model = cfg.build(&pb.0, &ctx).unwrap();
    let mut eval: Vec<f64> = (0..REPS).map(|_| rep(model.as_ref(), &pb, &[0.5], 5)).collect();
    let ((me, be), (mb, _), (mf, _)) = (summary(&mut eval), summary(&mut build), summary(&mut factor));
    println!(
        "gaussian_covariance, n = {n}: ln_likelihood median {:8.1} µs, best {:8.1} µs ({REPS} reps of 5 calls)",
        me * 1e6,
        be * 1e6
    );
    println!(
        "  build (read, parse, check, factor; median of 3) {:7.1} ms, of which faer Cholesky + inverse {:7.1} ms",
        mb * 1e3,
        mf * 1e3
    );
}

fn main() {
    iid_vs_ar1();
    let dir = tempfile::tempdir().unwrap();
    for n in [1000, 2000] {
        covariance(n, dir.path());
    }
}
