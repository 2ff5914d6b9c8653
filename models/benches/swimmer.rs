//! Swimmer model timings (release, one thread): `cargo bench -p pisces-models --bench swimmer`.
//!
//! For 1 and 2 swimmers: median wall time of a full run (`evaluate` at α = 1, K_C = 8),
//! time per Euler step, the kernel's set-up time, the share of a step spent in
//! `FluidKernel::velocities`, the rest (energy gradient + Euler update + checks), and pair
//! interactions per second. Environment: `SWIMMER_BENCH_T` (final time, default 20),
//! `SWIMMER_BENCH_REPS` (runs per case, default 3).

use pisces_core::ForwardModel;
use pisces_models::swimmer::integrate::Workspace;
use pisces_models::swimmer::kernel::{Brinkmanlet, FluidKernel};
use pisces_models::swimmer::{Observe, SwimmerConfig, SwimmerModel};
use std::hint::black_box;
use std::time::{Duration, Instant};

fn median(mut v: Vec<Duration>) -> Duration {
    v.sort();
    v[v.len() / 2]
}

fn env<T: std::str::FromStr>(name: &str, default: T) -> T {
    std::env::var(name).ok().and_then(|s| s.parse().ok()).unwrap_or(default)
}

fn main() {
    let t_final: f64 = env("SWIMMER_BENCH_T", 20.0);
    let reps: usize = env("SWIMMER_BENCH_REPS", 3).max(1);
    println!("swimmer bench: T = {t_final}, dt = 1e-4, {reps} runs per case, α = 1, K_C = 8, one thread");

    // Kernel set-up.
    let setup = median(
        (0..reps.max(5))
            .map(|_| {
                let t = Instant::now();
                black_box(Brinkmanlet::new(1.0, 0.045).unwrap());
                t.elapsed()
            })
            .collect(),
    );
    println!("kernel set-up (Brinkmanlet::new(1, 0.045)): median {setup:.3?}");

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
        let runs: Vec<Duration> = (0..reps)
            .map(|_| {
                let t = Instant::now();
                black_box(model.evaluate(&[1.0, 8.0]).unwrap());
                t.elapsed()
            })
            .collect();
        let run = median(runs);
        let per_step = run.as_secs_f64() / steps as f64;

        // The parts of a step, timed alone on a representative (mid-run) state.
        let (sim, mut state) = model.instance(&[1.0, 8.0]).unwrap();
        sim.run(&mut state, steps.min(5000), usize::MAX, |_, _, _, _| {}).unwrap();
        let n = state.x.len();
        let mut ws = Workspace::new(n);
        let t_mid = state.step as f64 * sim.dt();
        let k = 20_000;
        let time = |f: &mut dyn FnMut()| {
            let mut v = Vec::new();
            for _ in 0..5 {
                let t = Instant::now();
                for _ in 0..k {
                    f();
                }
                v.push(t.elapsed() / k as u32);
            }
            median(v).as_secs_f64()
        };
        let forces = time(&mut || {
            sim.forces(black_box(&state.x), &state.y, t_mid, &mut ws.fx, &mut ws.fy);
        });
        let kern = time(&mut || {
            sim.kernel().velocities(black_box(&state.x), &state.y, &ws.fx, &ws.fy, &mut ws.u, &mut ws.v);
        });
        let pairs = (n * (n + 1) / 2) as f64; // i ≤ j, self terms included
        println!(
            "{swimmers} swimmer(s), {n} points, {steps} steps: run median {run:.3?} ({:.3} µs/step); \
             kernel velocities {:.3} µs ({:.0} % of a step, {:.2e} pair interactions/s), \
             energy gradient {:.3} µs ({:.0} %), rest {:.3} µs",
            per_step * 1e6,
            kern * 1e6,
            100.0 * kern / per_step,
            pairs / kern,
            forces * 1e6,
            100.0 * forces / per_step,
            (per_step - kern - forces) * 1e6,
        );
    }
}
