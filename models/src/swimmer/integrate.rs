//! Forward Euler with the no-slip condition (spec §4): `P ← P + Δt · v(P)`, forces at
//! `t_n = nΔt`, and failure detection (non-finite velocities or positions, a flagellum
//! length outside its limits). The step loop allocates nothing.

use super::energy::{Body, Gradient, Points};
use super::geometry::{Layout, flagellum_length};
use super::kernel::FluidKernel;
use pisces_core::ModelError;

/// Positions of every point of every swimmer (structure of arrays) and the step count.
#[derive(Debug, Clone, PartialEq)]
pub struct State {
    pub x: Vec<f64>,
    pub y: Vec<f64>,
    /// Steps taken so far: the state is at `t = step · Δt`.
    pub step: usize,
}

/// Everything a run needs besides the state: the swimmers' bodies, the fluid, Δt.
#[derive(Debug)]
pub struct Simulation {
    layout: Layout,
    /// One elastic body per swimmer (local indices).
    bodies: Vec<Body>,
    kernel: Box<dyn FluidKernel>,
    dt: f64,
    /// Weight of every point's force density (`ds`).
    force_weight: f64,
    /// A flagellum length outside `[lo, hi]` fails the run.
    length_limits: [f64; 2],
}

/// Scratch buffers of one run (allocated once, before the loop).
#[derive(Debug)]
pub struct Workspace {
    pub fx: Vec<f64>,
    pub fy: Vec<f64>,
    pub u: Vec<f64>,
    pub v: Vec<f64>,
}

impl Workspace {
    /// Buffers for `n` points.
    pub fn new(n: usize) -> Self {
        Workspace { fx: vec![0.0; n], fy: vec![0.0; n], u: vec![0.0; n], v: vec![0.0; n] }
    }
}

impl Simulation {
    /// A simulation of `bodies.len()` swimmers of one layout in the fluid `kernel`.
    pub fn new(
        layout: Layout,
        bodies: Vec<Body>,
        kernel: Box<dyn FluidKernel>,
        dt: f64,
        length_limits: [f64; 2],
    ) -> Self {
        let force_weight = layout.ds();
        Simulation { layout, bodies, kernel, dt, force_weight, length_limits }
    }

    /// Points per swimmer.
    pub fn layout(&self) -> &Layout {
        &self.layout
    }
    /// Number of swimmers.
    pub fn swimmers(&self) -> usize {
        self.bodies.len()
    }
    /// Total number of points.
    pub fn points(&self) -> usize {
        self.bodies.len() * self.layout.len()
    }
    /// Time step Δt.
    pub fn dt(&self) -> f64 {
        self.dt
    }
    /// The fluid.
    pub fn kernel(&self) -> &dyn FluidKernel {
        self.kernel.as_ref()
    }
    /// The fluid, to change (e.g. its code path, [`FluidKernel::set_code_path`]).
    pub fn kernel_mut(&mut self) -> &mut dyn FluidKernel {
        self.kernel.as_mut()
    }
    /// Replace the fluid (benchmarks: another implementation of the same kernel).
    pub fn set_kernel(&mut self, kernel: Box<dyn FluidKernel>) {
        self.kernel = kernel;
    }
    /// The swimmers' elastic bodies.
    pub fn bodies(&self) -> &[Body] {
        &self.bodies
    }

    /// Total elastic energy of all swimmers at time `t`.
    pub fn energy(&self, x: &[f64], y: &[f64], t: f64) -> f64 {
        let n = self.layout.len();
        self.bodies
            .iter()
            .enumerate()
            .map(|(i, b)| b.energy(Points { x: &x[i * n..(i + 1) * n], y: &y[i * n..(i + 1) * n] }, t))
            .sum()
    }

    /// The forces put into the fluid: `−ds · ∂E/∂P` for every point of every swimmer.
    pub fn forces(&self, x: &[f64], y: &[f64], t: f64, fx: &mut [f64], fy: &mut [f64]) {
        let n = self.layout.len();
        for (i, body) in self.bodies.iter().enumerate() {
            let r = i * n..(i + 1) * n;
            let p = Points { x: &x[r.clone()], y: &y[r.clone()] };
            let mut g = Gradient { x: &mut fx[r.clone()], y: &mut fy[r] };
            body.gradient(p, t, &mut g);
        }
        let w = -self.force_weight;
        for f in fx.iter_mut() {
            *f *= w;
        }
        for f in fy.iter_mut() {
            *f *= w;
        }
    }

    /// Velocity of every point at `(x, y)`, time `t` (forces then fluid), into `ws.u, ws.v`.
    pub fn velocities(&self, x: &[f64], y: &[f64], t: f64, ws: &mut Workspace) {
        self.forces(x, y, t, &mut ws.fx, &mut ws.fy);
        self.kernel.velocities(x, y, &ws.fx, &ws.fy, &mut ws.u, &mut ws.v);
    }

    /// Check the state: a flagellum length outside the limits (or not a number) fails.
    pub fn check(&self, x: &[f64], y: &[f64], t: f64) -> Result<(), ModelError> {
        let n = self.layout.len();
        let [lo, hi] = self.length_limits;
        for i in 0..self.bodies.len() {
            let r = i * n..(i + 1) * n;
            let len = flagellum_length(&self.layout, &x[r.clone()], &y[r]);
            if !(lo..=hi).contains(&len) {
                return Err(ModelError::Evaluation(format!(
                    "failed run at t = {t:.6}: flagellum of swimmer {} has length {len:.6}, outside [{lo}, {hi}] \
                     (Δt = {} too large for these stiffnesses?)",
                    i + 1,
                    self.dt
                )));
            }
        }
        Ok(())
    }

    /// Take `steps` Euler steps from `state`, calling `on_frame(step, t, x, y)` after every
    /// `every`-th step (counted from step 0, not from `state.step`) and never at the start.
    /// A failed run returns `Err(ModelError::Evaluation)`; `state` then holds the last
    /// good positions or the first bad ones.
    pub fn run<F>(&self, state: &mut State, steps: usize, every: usize, mut on_frame: F) -> Result<(), ModelError>
    where
        F: FnMut(usize, f64, &[f64], &[f64]),
    {
        let n = self.points();
        assert_eq!(state.x.len(), n, "state does not match the simulation");
        assert_eq!(state.y.len(), n, "state does not match the simulation");
        let every = every.max(1);
        let mut ws = Workspace::new(n);
        let dt = self.dt;
        for _ in 0..steps {
            let t = state.step as f64 * dt;
            self.velocities(&state.x, &state.y, t, &mut ws);
            let mut sum = 0.0;
            for ((x, y), (&u, &v)) in state.x.iter_mut().zip(state.y.iter_mut()).zip(ws.u.iter().zip(&ws.v)) {
                *x += dt * u;
                *y += dt * v;
                sum += u.abs() + v.abs();
            }
            state.step += 1;
            let t_new = state.step as f64 * dt;
            if !sum.is_finite() {
                return Err(ModelError::Evaluation(format!(
                    "failed run at t = {t:.6}: non-finite velocities (Δt = {dt} too large, or a blown-up shape)"
                )));
            }
            self.check(&state.x, &state.y, t_new)?;
            if state.step.is_multiple_of(every) {
                on_frame(state.step, t_new, &state.x, &state.y);
            }
        }
        Ok(())
    }
}
