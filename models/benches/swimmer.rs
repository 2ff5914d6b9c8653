//! Swimmer model timings (release, one thread):
//! `CARGO_TARGET_DIR=... cargo bench -p pisces-models --bench swimmer`.
//!
//! For 1 and 2 swimmers: best and median time of a full run (set-up and every Euler step
//! at α = 1, K_C = 8), time per Euler step, the kernel's set-up time, the share of a step
//! spent in `FluidKernel::velocities`, the energy gradient's share, and pair interactions
//! per second. `-- --path NAME` (repeatable; default `auto`) picks the pair loop: `auto`,
//! `scalar`, `avx2`, `avx512`, or `avx2-rows`, the earlier AVX2 row loop kept in
//! `old_avx2/` as a baseline; several paths are timed alternately in one run, and each
//! says whether its final positions have the same bits as the first path's. Every time is given as wall-clock and as this thread's CPU time (from
//! `/proc/thread-self/schedstat`, Linux): on a shared, loaded machine the CPU time is the
//! better estimate of the time on an idle core. Environment: `SWIMMER_BENCH_T` (final
//! time, default 20), `SWIMMER_BENCH_REPS` (runs per case, default 3).

mod old_avx2;

use old_avx2::OldAvx2;
use pisces_models::swimmer::integrate::{Simulation, State, Workspace};
use pisces_models::swimmer::kernel::{Brinkmanlet, CodePath};
use pisces_models::swimmer::{Observe, SwimmerConfig, SwimmerModel};
use std::hint::black_box;
use std::time::Instant;

/// This thread's CPU time in seconds, if the OS tells.
fn cpu_time() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    let ns: f64 = s.split_whitespace().next()?.parse().ok()?;
    Some(ns * 1e-9)
}

/// (wall, cpu) seconds of one call of `f`, cpu = wall where unknown.
fn measure(f: &mut dyn FnMut()) -> (f64, f64) {
    let c0 = cpu_time();
    let t0 = Instant::now();
    f();
    let wall = t0.elapsed().as_secs_f64();
    let cpu = match (c0, cpu_time()) {
        (Some(a), Some(b)) => b - a,
        _ => wall,
    };
    (wall, cpu)
}

/// Median (wall, cpu) over `reps` calls, each divided by `per`.
fn median_of(reps: usize, per: f64, f: &mut dyn FnMut()) -> (f64, f64) {
    let mut w = Vec::new();
    let mut c = Vec::new();
    for _ in 0..reps {
        let (a, b) = measure(f);
        w.push(a / per);
        c.push(b / per);
    }
    w.sort_by(f64::total_cmp);
    c.sort_by(f64::total_cmp);
    (w[reps / 2], c[reps / 2])
}

fn env<T: std::str::FromStr>(name: &str, default: T) -> T {
    std::env::var(name).ok().and_then(|s| s.parse().ok()).unwrap_or(default)
}

fn us(x: (f64, f64)) -> String {
    format!("{:.2} µs wall / {:.2} µs cpu", x.0 * 1e6, x.1 * 1e6)
}

/// The `--path NAME` arguments (repeatable; default `auto`): a library code path (auto,
/// scalar, avx2, avx512) or `avx2-rows`, the earlier AVX2 row loop (benches/old_avx2/).
fn path_args() -> Vec<String> {
    let args: Vec<String> = std::env::args().collect();
    let mut paths: Vec<String> = args.windows(2).filter(|w| w[0] == "--path").map(|w| w[1].clone()).collect();
    if paths.is_empty() {
        paths.push("auto".into());
    }
    paths
}

/// A run's simulation on `path`, or why not.
fn simulation(model: &SwimmerModel, params: &[f64], path: &str) -> Result<(Simulation, State), String> {
    let (mut sim, state) = model.instance(params).map_err(|e| e.to_string())?;
    if path == "avx2-rows" {
        let old = OldAvx2::new(params[0], 0.045).ok_or("this CPU lacks avx2 or fma")?;
        sim.set_kernel(Box::new(old));
    } else {
        let p: CodePath = path.parse()?;
        if !sim.kernel_mut().set_code_path(p) {
            return Err(format!("this CPU lacks the {p} path"));
        }
    }
    Ok((sim, state))
}

/// Best and median of a sample.
fn best_median(mut v: Vec<f64>) -> (f64, f64) {
    v.sort_by(f64::total_cmp);
    (v[0], v[v.len() / 2])
}

fn main() {
    let t_final: f64 = env("SWIMMER_BENCH_T", 20.0);
    let reps: usize = env("SWIMMER_BENCH_REPS", 3).max(1);
    let paths = path_args();
    println!(
        "swimmer bench: T = {t_final}, dt = 1e-4, {reps} runs per case and path (paths alternating), α = 1, K_C = 8, \
         one thread; paths: {}",
        paths.join(", ")
    );

    let setup = median_of(9, 1.0, &mut || {
        black_box(Brinkmanlet::new(1.0, 0.045).unwrap());
    });
    println!("kernel set-up, Brinkmanlet::new(1, 0.045): {:.3} ms wall / {:.3} ms cpu", setup.0 * 1e3, setup.1 * 1e3);

    for swimmers in [1usize, 2] {
        let cfg = SwimmerConfig {
            swimmers,
            t_final,
            dt_obs: if t_final >= 0.4 { 0.4 } else { t_final },
            observe: Some(if swimmers == 1 { Observe::HeadVelocity } else { Observe::Distances }),
            ..Default::default()
        };
        let model = SwimmerModel::new(&cfg).unwrap();
        let params = [1.0, 8.0];
        let steps = model.steps();
        let n = model.point_layout().len() * swimmers;
        println!("{swimmers} swimmer(s), {n} points, {steps} steps:");
        let paths: Vec<&String> = paths
            .iter()
            .filter(|p| match simulation(&model, &params, p) {
                Ok(_) => true,
                Err(e) => {
                    println!("  --path {p}: {e}: skipped");
                    false
                }
            })
            .collect();
        // whole runs (set-up, every step, no observation), the paths alternating
        let mut runs: Vec<(Vec<f64>, Vec<f64>, Vec<u64>)> = vec![(Vec::new(), Vec::new(), Vec::new()); paths.len()];
        for _ in 0..reps {
            for (k, p) in paths.iter().enumerate() {
                let mut end = Vec::new();
                let (w, c) = measure(&mut || {
                    let (sim, mut state) = simulation(&model, &params, p).unwrap();
                    sim.run(&mut state, steps, usize::MAX, |_, _, _, _| {}).unwrap();
                    end = state.x;
                });
                runs[k].0.push(w);
                runs[k].1.push(c);
                runs[k].2 = end.iter().map(|x| x.to_bits()).collect();
            }
        }
        for (k, p) in paths.iter().enumerate() {
            let (wb, wm) = best_median(runs[k].0.clone());
            let (cb, cm) = best_median(runs[k].1.clone());
            let step = (wm / steps as f64, cm / steps as f64);
            let same = if runs[k].2 == runs[0].2 { "same bits as" } else { "other bits than" };

            // The parts of a step, timed alone on a representative (mid-beat) state.
            let (sim, mut state) = simulation(&model, &params, p).unwrap();
            sim.run(&mut state, steps.min(5000), usize::MAX, |_, _, _, _| {}).unwrap();
            let mut ws = Workspace::new(n);
            let t_mid = state.step as f64 * sim.dt();
            let k_calls = 20_000;
            let forces = median_of(5, k_calls as f64, &mut || {
                for _ in 0..k_calls {
                    sim.forces(black_box(&state.x), &state.y, t_mid, &mut ws.fx, &mut ws.fy);
                }
            });
            let kern = median_of(5, k_calls as f64, &mut || {
                for _ in 0..k_calls {
                    sim.kernel().velocities(black_box(&state.x), &state.y, &ws.fx, &ws.fy, &mut ws.u, &mut ws.v);
                }
            });
            let pairs = (n * (n + 1) / 2) as f64; // i ≤ j: each pair once, self terms included
            println!("  --path {p} ({}):", sim.kernel().code_path());
            println!(
                "    run        best {cb:.3} s / median {cm:.3} s cpu (wall best {wb:.3} s / median {wm:.3} s); final \
                 positions: {same} --path {}",
                paths[0]
            );
            println!("    per step   {} (median run)", us(step));
            println!(
                "    kernel     {}  ({:.0} % of a step by cpu; {:.2e} pair interactions/s by cpu)",
                us(kern),
                100.0 * kern.1 / step.1,
                pairs / kern.1
            );
            println!("    forces     {}  ({:.0} % of a step by cpu)", us(forces), 100.0 * forces.1 / step.1);
            println!("    rest       {:.2} µs cpu (Euler update, checks)", (step.1 - kern.1 - forces.1) * 1e6);
        }
    }
}
