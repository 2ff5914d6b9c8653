//! Fluid-kernel benchmark (plain binary, medians). Run:
//! `cargo bench -p pisces-models --bench kernel`
//! `-- --path NAME` (scalar, avx2, avx512) forces a code path of the pair loop;
//! `-- --path avx512-rows` times the earlier row-by-row AVX-512 loop instead (kept in
//! `kernel_rows/`, not in the library) and checks it against the library's result;
//! `-- --path avx2-rows` likewise the earlier row-by-row AVX2 loop (`old_avx2/`).
//! Also checks the set-up requirement (median under 10 ms), which a test cannot do
//! reliably on a shared machine.

mod kernel_rows;
mod old_avx2;

use kernel_rows::Rows;
use old_avx2::OldAvx2;
use pisces_models::swimmer::kernel::{Brinkmanlet, CodePath, FluidKernel};
use std::hint::black_box;
use std::time::Instant;

/// CPU time of this thread (s): the machine is shared, so wall time over-states.
fn cpu_now() -> f64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: clock_gettime writes one timespec through a pointer to a live local.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    ts.tv_sec as f64 + 1e-9 * ts.tv_nsec as f64
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    v[v.len() / 2]
}

/// One swimmer (spec §2): 50 flagellum points spacing 1/49, 24 head points radius 0.05.
fn swimmer(dy: f64, x: &mut Vec<f64>, y: &mut Vec<f64>) {
    let ds = 1.0 / 49.0;
    for k in 0..50 {
        x.push(k as f64 * ds);
        y.push(dy);
    }
    let c = (49.0 * ds + 0.05 + ds, dy);
    for m in 0..24 {
        let t = m as f64 * 2.0 * std::f64::consts::PI / 24.0;
        x.push(c.0 + 0.05 * t.cos());
        y.push(c.1 + 0.05 * t.sin());
    }
}

/// Deterministic pseudo-random force-free forces.
fn forces(n: usize) -> (Vec<f64>, Vec<f64>) {
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    let mut next = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    };
    let mut fx: Vec<f64> = (0..n).map(|_| next()).collect();
    let mut fy: Vec<f64> = (0..n).map(|_| next()).collect();
    let (mx, my) = (fx.iter().sum::<f64>() / n as f64, fy.iter().sum::<f64>() / n as f64);
    fx.iter_mut().for_each(|f| *f -= mx);
    fy.iter_mut().for_each(|f| *f -= my);
    (fx, fy)
}

/// The `--path NAME` argument, if given.
fn path_arg() -> Option<String> {
    let args: Vec<String> = std::env::args().collect();
    args.iter().position(|a| a == "--path").and_then(|i| args.get(i + 1).cloned())
}

fn main() {
    let path = path_arg();
    let delta = 0.045;
    // set-up time for 20 values of alpha in (0, 2]
    let mut setup = Vec::new();
    for i in 0..20 {
        let alpha = 0.1 * (i + 1) as f64;
        let t = cpu_now();
        let k = Brinkmanlet::new(alpha, delta).unwrap();
        setup.push(cpu_now() - t);
        black_box(&k);
    }
    let t = cpu_now();
    black_box(Brinkmanlet::new(0.0, delta).unwrap());
    let st0 = cpu_now() - t;
    println!(
        "setup (delta = {delta}, thread cpu time): median over 20 alpha in [0.1, 2]: {:.3} ms (min {:.3}, max {:.3}); alpha = 0: {:.3} ms",
        1e3 * median(setup.clone()),
        1e3 * setup.iter().cloned().fold(f64::INFINITY, f64::min),
        1e3 * setup.iter().cloned().fold(0.0, f64::max),
        1e3 * st0
    );
    // The requirement: set-up under 10 ms per (alpha, delta).
    let med = median(setup.clone());
    println!("setup requirement (median < 10 ms): {}", if med < 0.010 { "met" } else { "NOT MET" });

    let alpha = 1.0;
    let mut kern = Brinkmanlet::new(alpha, delta).unwrap();
    let mut rows = None;
    let mut old = None;
    match path.as_deref() {
        Some("avx2-rows") => match OldAvx2::new(alpha, delta) {
            Some(o) => old = Some(o),
            None => eprintln!("--path avx2-rows: this CPU lacks avx2 or fma; using {}", kern.code_path()),
        },
        Some("avx512-rows") => match Rows::new(alpha, delta) {
            Some(r) => rows = Some(r),
            None => eprintln!("--path avx512-rows: this CPU lacks avx512f; using {}", kern.code_path()),
        },
        Some(p) if !p.parse::<CodePath>().is_ok_and(|c| kern.set_code_path(c)) => {
            eprintln!("--path {p}: unknown, or this CPU lacks it; using {}", kern.code_path())
        }
        _ => {}
    }
    let name = match (&rows, &old) {
        (Some(_), _) => "avx512-rows (bench copy)",
        (None, Some(_)) => "avx2-rows (bench copy)",
        _ => kern.code_path(),
    };
    println!("code path: {name}");
    for nsw in [1usize, 2] {
        let (mut x, mut y) = (Vec::new(), Vec::new());
        for s in 0..nsw {
            swimmer(2.0 * s as f64, &mut x, &mut y);
        }
        let n = x.len();
        let (fx, fy) = forces(n);
        let mut u = vec![0.0; n];
        let mut v = vec![0.0; n];
        let pairs = (n * (n + 1) / 2) as f64;
        // 200 batches of ~0.1 ms; median of thread-CPU time per call, min of wall time
        let reps = (2e5 / pairs).ceil() as usize;
        let mut cpu = Vec::new();
        let mut wall = Vec::new();
        for _ in 0..400 {
            let c = cpu_now();
            let t = Instant::now();
            for _ in 0..reps {
                match (rows.as_mut(), &old) {
                    (Some(r), _) => {
                        r.velocities(black_box(&x), black_box(&y), black_box(&fx), black_box(&fy), &mut u, &mut v)
                    }
                    (None, Some(o)) => {
                        o.velocities(black_box(&x), black_box(&y), black_box(&fx), black_box(&fy), &mut u, &mut v)
                    }
                    _ => kern.velocities(black_box(&x), black_box(&y), black_box(&fx), black_box(&fy), &mut u, &mut v),
                }
                black_box(&u);
            }
            wall.push(t.elapsed().as_secs_f64() / reps as f64);
            cpu.push((cpu_now() - c) / reps as f64);
        }
        let per_call = median(cpu);
        let wall_min = wall.iter().cloned().fold(f64::INFINITY, f64::min);
        let ns_pair = 1e9 * per_call / pairs;
        // accuracy vs the slow exact evaluation
        let mut ue = vec![0.0; n];
        let mut ve = vec![0.0; n];
        for i in 0..n {
            for j in 0..n {
                let (dx, dy) = (x[i] - x[j], y[i] - y[j]);
                let (h1, h2) = kern.coefficients_exact((dx * dx + dy * dy).sqrt());
                let fd = fx[j] * dx + fy[j] * dy;
                ue[i] += h1 * fx[j] + h2 * fd * dx;
                ve[i] += h1 * fy[j] + h2 * fd * dy;
            }
        }
        let scale = ue.iter().chain(&ve).fold(0.0f64, |m, a| m.max(a.abs()));
        let err = u.iter().zip(&ue).chain(v.iter().zip(&ve)).fold(0.0f64, |m, (a, b)| m.max((a - b).abs())) / scale;
        if rows.is_some() || old.is_some() {
            // The bench's copy of an old loop must agree with the library's detected path.
            let (mut ul, mut vl) = (vec![0.0; n], vec![0.0; n]);
            kern.velocities(&x, &y, &fx, &fy, &mut ul, &mut vl);
            let diff =
                u.iter().zip(&ul).chain(v.iter().zip(&vl)).fold(0.0f64, |m, (a, b)| m.max((a - b).abs())) / scale;
            assert!(diff < 1e-13, "{name} differs from the library's {} path by {diff:.2e}", kern.code_path());
        }
        println!(
            "velocities N = {n:3} ({nsw} swimmer(s), alpha = {alpha}): {:.2} us/call (cpu median; wall min {:.2}), {:.3} ns/pair, {:.3e} pairs/s, 200k steps: {:.3} s; max |u - u_exact| / max |u_exact| = {err:.2e}",
            1e6 * per_call,
            1e6 * wall_min,
            ns_pair,
            1e9 / ns_pair,
            2e5 * per_call
        );
    }
}
