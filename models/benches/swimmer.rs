//! Swimmer model timings (release, one thread):
//! `CARGO_TARGET_DIR=... cargo bench -p pisces-models --bench swimmer`.
//!
//! For 1 and 2 swimmers: median time of a full run (`evaluate` at α = 1, K_C = 8), time
//! per Euler step, the kernel's set-up time, the share of a step spent in
//! `FluidKernel::velocities`, the energy gradient's share, and pair interactions per
//! second. Every time is given as wall-clock and as this thread's CPU time (from
//! `/proc/thread-self/schedstat`, Linux): on a shared, loaded machine the CPU time is the
//! better estimate of the time on an idle core. Environment: `SWIMMER_BENCH_T` (final
//! time, default 20), `SWIMMER_BENCH_REPS` (runs per case, default 3).

use pisces_core::ForwardModel;
use pisces_models::swimmer::integrate::Workspace;
use pisces_models::swimmer::kernel::Brinkmanlet;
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

fn main() {
    let t_final: f64 = env("SWIMMER_BENCH_T", 20.0);
    let reps: usize = env("SWIMMER_BENCH_REPS", 3).max(1);
    println!("swimmer bench: T = {t_final}, dt = 1e-4, {reps} runs per case, α = 1, K_C = 8, one thread");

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
        let steps = model.steps();
        let run = median_of(reps, 1.0, &mut || {
            black_box(model.evaluate(&[1.0, 8.0]).unwrap());
        });
        let step = (run.0 / steps as f64, run.1 / steps as f64);

        // The parts of a step, timed alone on a representative (mid-beat) state.
        let (sim, mut state) = model.instance(&[1.0, 8.0]).unwrap();
        sim.run(&mut state, steps.min(5000), usize::MAX, |_, _, _, _| {}).unwrap();
        let n = state.x.len();
        let mut ws = Workspace::new(n);
        let t_mid = state.step as f64 * sim.dt();
        let k = 20_000;
        let forces = median_of(5, k as f64, &mut || {
            for _ in 0..k {
                sim.forces(black_box(&state.x), &state.y, t_mid, &mut ws.fx, &mut ws.fy);
            }
        });
        let kern = median_of(5, k as f64, &mut || {
            for _ in 0..k {
                sim.kernel().velocities(black_box(&state.x), &state.y, &ws.fx, &ws.fy, &mut ws.u, &mut ws.v);
            }
        });
        let pairs = (n * (n + 1) / 2) as f64; // i ≤ j: each pair once, self terms included
        println!("{swimmers} swimmer(s), {n} points, {steps} steps:");
        println!("  run        {:.3} s wall / {:.3} s cpu", run.0, run.1);
        println!("  per step   {}", us(step));
        println!(
            "  kernel     {}  ({:.0} % of a step by cpu; {:.2e} pair interactions/s by cpu)",
            us(kern),
            100.0 * kern.1 / step.1,
            pairs / kern.1
        );
        println!("  forces     {}  ({:.0} % of a step by cpu)", us(forces), 100.0 * forces.1 / step.1);
        println!("  rest       {:.2} µs cpu (Euler update, checks, observation)", (step.1 - kern.1 - forces.1) * 1e6);
    }
}
