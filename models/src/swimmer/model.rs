//! The swimmer model's configuration (`[model] type = "swimmer"`) and its
//! [`ForwardModel`]: geometry + energy + fluid + Euler + observation.

use super::body::{BodyConfig, StandardBody};
use super::energy::{Body, Elastic, Points, TravelingWave};
use super::geometry::{Layout, Shape};
use super::integrate::{Simulation, State};
use super::kernel::{Brinkmanlet, CodePath, FluidKernel, Stokeslet};
use super::observe::{Distances, Frame, HeadVelocity, Observable, Trajectory};
use pisces_core::{BuildContext, ForwardModel, ModelConfig, ModelError, OutputLayout};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;
use std::fmt::Debug;

// ---------------------------------------------------------------------------------------
// Fluid
// ---------------------------------------------------------------------------------------

/// The fluid of a swimmer model (`[model.fluid]`, `type = "..."`): named real values (which
/// `infer` may name) and a kernel built from them for each evaluation.
#[typetag::serde(tag = "type")]
pub trait FluidConfig: Debug + Send + Sync {
    /// Names of the fluid's real-valued fields, e.g. `["alpha", "delta"]`.
    fn names(&self) -> Vec<&'static str>;
    /// Their configured values, in the order of [`FluidConfig::names`].
    fn values(&self) -> Vec<f64>;
    /// The kernel for these values (in the order of `names`).
    fn build(&self, values: &[f64]) -> Result<Box<dyn FluidKernel>, ModelError>;
    /// A boxed copy.
    fn clone_box(&self) -> Box<dyn FluidConfig>;
}

/// Regularized 2-D Brinkmanlets (spec §1): `type = "brinkmanlet"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BrinkmanletConfig {
    /// Brinkman resistance `α ≥ 0` (0 is Stokes flow). Default 1.
    pub alpha: f64,
    /// Blob width `δ > 0`. Default 0.045.
    pub delta: f64,
}

impl Default for BrinkmanletConfig {
    fn default() -> Self {
        BrinkmanletConfig { alpha: 1.0, delta: 0.045 }
    }
}

#[typetag::serde(name = "brinkmanlet")]
impl FluidConfig for BrinkmanletConfig {
    fn names(&self) -> Vec<&'static str> {
        vec!["alpha", "delta"]
    }
    fn values(&self) -> Vec<f64> {
        vec![self.alpha, self.delta]
    }
    fn build(&self, values: &[f64]) -> Result<Box<dyn FluidKernel>, ModelError> {
        // Brinkmanlet::new validates α and δ (the one place their ranges are stated).
        Ok(Box::new(Brinkmanlet::new(values[0], values[1])?))
    }
    fn clone_box(&self) -> Box<dyn FluidConfig> {
        Box::new(self.clone())
    }
}

/// The closed-form regularized Stokeslet (spec §1, α = 0 exactly): `type = "stokeslet"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StokesletConfig {
    /// Blob width `δ > 0`. Default 0.045.
    pub delta: f64,
}

impl Default for StokesletConfig {
    fn default() -> Self {
        StokesletConfig { delta: 0.045 }
    }
}

#[typetag::serde(name = "stokeslet")]
impl FluidConfig for StokesletConfig {
    fn names(&self) -> Vec<&'static str> {
        vec!["delta"]
    }
    fn values(&self) -> Vec<f64> {
        vec![self.delta]
    }
    fn build(&self, values: &[f64]) -> Result<Box<dyn FluidKernel>, ModelError> {
        let delta = values[0];
        if !(delta.is_finite() && delta > 0.0) {
            return Err(ModelError::config("delta", format!("must be finite and > 0, got {delta}")));
        }
        Ok(Box::new(Stokeslet::new(delta)?))
    }
    fn clone_box(&self) -> Box<dyn FluidConfig> {
        Box::new(self.clone())
    }
}

// ---------------------------------------------------------------------------------------
// Configuration
// ---------------------------------------------------------------------------------------

/// What the model outputs (spec §5).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Observe {
    /// Head-centre velocities `vx, vy` of every swimmer, per observation.
    HeadVelocity,
    /// Tail-end and head-centre distances `tail, head` of every pair of swimmers
    /// (`i < j`), per observation. Needs two swimmers or more.
    Distances,
}

/// `[model] type = "swimmer"`: every number of the spec is a field with the spec's
/// default; `infer` names which of them are the model's parameters.
#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SwimmerConfig {
    /// Inferred parameters by field name, in parameter order. Default `["alpha", "K_C"]`.
    pub infer: Vec<String>,
    /// Observables; default `head_velocity` for one swimmer, `distances` for more.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub observe: Option<Observe>,
    /// Number of swimmers (swimmer i is swimmer 1 shifted by `(0, (i−1) d)`).
    pub swimmers: usize,
    /// Flagellum points `N_F`.
    #[serde(rename = "N_F")]
    pub n_f: usize,
    /// Head points `N_H` (even).
    #[serde(rename = "N_H")]
    pub n_h: usize,
    /// Flagellum bending stiffness.
    #[serde(rename = "K_C")]
    pub k_c: f64,
    /// Flagellum spring stiffness.
    #[serde(rename = "K_T")]
    pub k_t: f64,
    /// Head bending stiffness.
    #[serde(rename = "K_HC")]
    pub k_hc: f64,
    /// Head spring stiffness.
    #[serde(rename = "K_HT")]
    pub k_ht: f64,
    /// Neck spring stiffness.
    #[serde(rename = "K_NT")]
    pub k_nt: f64,
    /// Neck angle stiffness.
    #[serde(rename = "K_NA")]
    pub k_na: f64,
    /// Beat amplitude `a`.
    pub a: f64,
    /// Beat wavenumber `η`.
    pub eta: f64,
    /// Beat angular frequency `ω` (sign included).
    pub omega: f64,
    /// Beat phase `φ` in `sin(ηs − ωt + φ)`; π mirrors the swimmer in y.
    pub phase: f64,
    /// Head radius `H_r`.
    #[serde(rename = "H_r")]
    pub h_r: f64,
    /// Neck gap `d_N`; default `ds = 1/(N_F − 1)`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub neck_gap: Option<f64>,
    /// Separation `d` in y between consecutive swimmers.
    pub d: f64,
    /// Position of swimmer 1's tail end at t = 0.
    pub origin: [f64; 2],
    /// Time step Δt.
    pub dt: f64,
    /// Final time T (a whole multiple of `dt_obs`).
    #[serde(rename = "T")]
    pub t_final: f64,
    /// Observation interval Δ_obs (a whole multiple of `dt`).
    pub dt_obs: f64,
    /// A flagellum length outside `[lo, hi]` fails the run.
    pub length_limits: [f64; 2],
    /// The fluid (`[model.fluid]`), default Brinkmanlets with α = 1, δ = 0.045.
    pub fluid: Box<dyn FluidConfig>,
    /// The constitutive law (`[model.body]`), default the standard sperm body.
    pub body: Box<dyn BodyConfig>,
}

impl Default for SwimmerConfig {
    fn default() -> Self {
        SwimmerConfig {
            infer: vec!["alpha".into(), "K_C".into()],
            observe: None,
            swimmers: 1,
            n_f: 50,
            n_h: 24,
            k_c: 8.0,
            k_t: 10000.0,
            k_hc: 0.8,
            k_ht: 10000.0,
            k_nt: 500.0,
            k_na: 10000.0,
            a: 0.1,
            eta: 2.0 * PI,
            omega: 4.0 * PI,
            phase: 0.0,
            h_r: 0.05,
            neck_gap: None,
            d: 2.0,
            origin: [0.0, 0.0],
            dt: 1e-4,
            t_final: 20.0,
            dt_obs: 0.4,
            length_limits: [0.5, 2.0],
            fluid: Box::new(BrinkmanletConfig::default()),
            body: Box::new(StandardBody::default()),
        }
    }
}

impl Clone for SwimmerConfig {
    fn clone(&self) -> Self {
        SwimmerConfig { infer: self.infer.clone(), fluid: self.fluid.clone_box(), body: self.body.clone_box(), ..*self }
    }
}

#[typetag::serde(name = "swimmer")]
impl ModelConfig for SwimmerConfig {
    fn build(&self, _ctx: &BuildContext) -> Result<Box<dyn ForwardModel>, ModelError> {
        Ok(Box::new(SwimmerModel::new(self)?))
    }
}

// ---------------------------------------------------------------------------------------
// Real-valued fields that `infer` can name
// ---------------------------------------------------------------------------------------

/// Names of the swimmer's own inferable fields, index = position in [`Values`].
const VALUE_NAMES: [&str; 13] =
    ["K_C", "K_T", "K_HC", "K_HT", "K_NT", "K_NA", "a", "eta", "omega", "phase", "H_r", "neck_gap", "d"];
/// Fields that exist but are not real-valued parameters of the physics.
const FIXED_NAMES: [&str; 10] =
    ["infer", "observe", "swimmers", "N_F", "N_H", "origin", "dt", "T", "dt_obs", "length_limits"];

/// The swimmer's real values in [`VALUE_NAMES`] order.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Values([f64; 13]);

impl Values {
    fn from_config(c: &SwimmerConfig, ds: f64) -> Self {
        Values([
            c.k_c,
            c.k_t,
            c.k_hc,
            c.k_ht,
            c.k_nt,
            c.k_na,
            c.a,
            c.eta,
            c.omega,
            c.phase,
            c.h_r,
            c.neck_gap.unwrap_or(ds),
            c.d,
        ])
    }
    fn get(&self, name: &str) -> f64 {
        self.0[VALUE_NAMES.iter().position(|n| *n == name).expect("known value name")]
    }
    /// First offending field and why.
    fn invalid(&self, swimmers: usize) -> Option<(&'static str, String)> {
        for (i, &v) in self.0.iter().enumerate() {
            if !v.is_finite() {
                return Some((VALUE_NAMES[i], format!("must be finite, got {v}")));
            }
        }
        for name in ["K_C", "K_T", "K_HC", "K_HT", "K_NT", "K_NA"] {
            let v = self.get(name);
            if v < 0.0 {
                return Some((name_static(name), format!("must be >= 0, got {v}")));
            }
        }
        for name in ["H_r", "neck_gap"] {
            let v = self.get(name);
            if v <= 0.0 {
                return Some((name_static(name), format!("must be > 0, got {v}")));
            }
        }
        if swimmers > 1 && self.get("d") == 0.0 {
            return Some(("d", "must be non-zero when there is more than one swimmer".into()));
        }
        None
    }
}

fn name_static(name: &str) -> &'static str {
    VALUE_NAMES.iter().find(|n| **n == name).copied().unwrap_or("?")
}

/// Where an inferred parameter goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Slot {
    Swimmer(usize),
    Fluid(usize),
    Body(usize),
}

// ---------------------------------------------------------------------------------------
// The model
// ---------------------------------------------------------------------------------------

/// The micro-swimmer forward model (validated configuration).
#[derive(Debug)]
pub struct SwimmerModel {
    layout: Layout,
    swimmers: usize,
    values: Values,
    fluid: Box<dyn FluidConfig>,
    fluid_values: Vec<f64>,
    body: Box<dyn BodyConfig>,
    body_values: Vec<f64>,
    names: Vec<String>,
    slots: Vec<Slot>,
    observable: Box<dyn Observable>,
    origin: [f64; 2],
    dt: f64,
    dt_obs: f64,
    /// Euler steps per observation.
    obs_every: usize,
    /// Number of observations.
    n_obs: usize,
    length_limits: [f64; 2],
    /// The fluid's pair-loop code path (`Auto` unless [`SwimmerModel::set_code_path`]).
    code_path: CodePath,
    /// The name of the path that runs ("scalar", "avx2", "avx512").
    code_path_name: &'static str,
}

fn whole_ratio(num: f64, den: f64) -> Option<usize> {
    let r = (num / den).round();
    if r >= 1.0 && (r * den - num).abs() <= 1e-9 * num.abs() && r < 1e12 { Some(r as usize) } else { None }
}

impl SwimmerModel {
    /// Validate `c` and build the model; errors name the offending field.
    pub fn new(c: &SwimmerConfig) -> Result<Self, ModelError> {
        if c.swimmers == 0 {
            return Err(ModelError::config("swimmers", "must be at least 1"));
        }
        let layout = Layout::new(c.n_f, c.n_h)?;
        for (name, v) in [("dt", c.dt), ("T", c.t_final), ("dt_obs", c.dt_obs)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(ModelError::config(name, format!("must be finite and > 0, got {v}")));
            }
        }
        let n_obs = whole_ratio(c.t_final, c.dt_obs).ok_or_else(|| {
            ModelError::config("T", format!("T = {} must be a whole multiple of dt_obs = {}", c.t_final, c.dt_obs))
        })?;
        let obs_every = whole_ratio(c.dt_obs, c.dt).ok_or_else(|| {
            ModelError::config("dt_obs", format!("dt_obs = {} must be a whole multiple of dt = {}", c.dt_obs, c.dt))
        })?;
        if !(c.origin[0].is_finite() && c.origin[1].is_finite()) {
            return Err(ModelError::config("origin", "must be finite"));
        }
        let [lo, hi] = c.length_limits;
        if !(lo.is_finite() && hi.is_finite() && 0.0 <= lo && lo < 1.0 && 1.0 < hi) {
            return Err(ModelError::config(
                "length_limits",
                format!("need 0 <= lo < 1 < hi (the flagellum starts at length 1), got [{lo}, {hi}]"),
            ));
        }
        let observe = c.observe.unwrap_or(if c.swimmers == 1 { Observe::HeadVelocity } else { Observe::Distances });
        let observable: Box<dyn Observable> = match observe {
            Observe::HeadVelocity => Box::new(HeadVelocity { swimmers: (0..c.swimmers).collect() }),
            Observe::Distances => {
                if c.swimmers < 2 {
                    return Err(ModelError::config("observe", "`distances` needs at least two swimmers"));
                }
                let pairs = (0..c.swimmers).flat_map(|i| (i + 1..c.swimmers).map(move |j| [i, j])).collect();
                Box::new(Distances { pairs })
            }
        };

        let values = Values::from_config(c, layout.ds());
        if let Some((field, reason)) = values.invalid(c.swimmers) {
            return Err(ModelError::config(field, reason));
        }
        let fluid = c.fluid.clone_box();
        let fluid_names = fluid.names();
        let fluid_values = fluid.values();
        // Building the kernel once validates the fluid's values (set-up is cheap).
        let code_path_name = fluid.build(&fluid_values)?.code_path();
        let body = c.body.clone_box();
        let body_names = body.names();
        let body_values = body.values();
        body.check(&body_values)?;

        let mut slots = Vec::with_capacity(c.infer.len());
        for (k, name) in c.infer.iter().enumerate() {
            if c.infer[..k].contains(name) {
                return Err(ModelError::config("infer", format!("`{name}` is listed twice")));
            }
            let slot = if let Some(i) = VALUE_NAMES.iter().position(|n| n == name) {
                Slot::Swimmer(i)
            } else if let Some(i) = fluid_names.iter().position(|n| n == name) {
                Slot::Fluid(i)
            } else if let Some(i) = body_names.iter().position(|n| n == name) {
                Slot::Body(i)
            } else if FIXED_NAMES.contains(&name.as_str()) {
                return Err(ModelError::config(
                    "infer",
                    format!("`{name}` is a discretisation or layout setting, not an inferable parameter"),
                ));
            } else {
                let mut known: Vec<&str> = VALUE_NAMES.to_vec();
                known.extend(body_names.iter().copied());
                known.extend(fluid_names.iter().copied());
                return Err(ModelError::config(
                    "infer",
                    format!("unknown parameter `{name}`; inferable: {}", known.join(", ")),
                ));
            };
            slots.push(slot);
        }

        Ok(SwimmerModel {
            layout,
            swimmers: c.swimmers,
            values,
            fluid,
            fluid_values,
            body,
            body_values,
            names: c.infer.clone(),
            slots,
            observable,
            origin: c.origin,
            dt: c.dt,
            dt_obs: c.dt_obs,
            obs_every,
            n_obs,
            length_limits: c.length_limits,
            code_path: CodePath::Auto,
            code_path_name,
        })
    }

    /// Run the fluid's pair loop on `path` (for tests and benchmarks: every path gives the
    /// same bits, docs/performance.md). A config error (field `code_path`) when this CPU or
    /// this fluid lacks it.
    pub fn set_code_path(&mut self, path: CodePath) -> Result<(), ModelError> {
        let mut kernel = self.fluid.build(&self.fluid_values)?;
        if !kernel.set_code_path(path) {
            let have: Vec<&str> =
                CodePath::ALL.into_iter().filter(|&p| kernel.set_code_path(p)).map(CodePath::name).collect();
            return Err(ModelError::config(
                "code_path",
                format!("`{path}` is not available with this fluid on this CPU (available: {})", have.join(", ")),
            ));
        }
        self.code_path = path;
        self.code_path_name = kernel.code_path();
        Ok(())
    }

    /// The code path the fluid's pair loop runs on: "scalar", "avx2" or "avx512".
    pub fn code_path(&self) -> &'static str {
        self.code_path_name
    }

    /// Index layout of one swimmer's points (the output layout is
    /// [`ForwardModel::layout`]).
    pub fn point_layout(&self) -> &Layout {
        &self.layout
    }
    /// Number of swimmers.
    pub fn swimmers(&self) -> usize {
        self.swimmers
    }
    /// Time step Δt.
    pub fn dt(&self) -> f64 {
        self.dt
    }
    /// Observation interval Δ_obs.
    pub fn dt_obs(&self) -> f64 {
        self.dt_obs
    }
    /// Euler steps per observation interval.
    pub fn steps_per_observation(&self) -> usize {
        self.obs_every
    }
    /// Number of observation times.
    pub fn observations(&self) -> usize {
        self.n_obs
    }
    /// Total Euler steps of a run.
    pub fn steps(&self) -> usize {
        self.n_obs * self.obs_every
    }
    /// Final time T.
    pub fn t_final(&self) -> f64 {
        self.steps() as f64 * self.dt
    }

    /// Set up a run for `params`: the simulation (bodies, fluid) and the initial state.
    pub fn instance(&self, params: &[f64]) -> Result<(Simulation, State), ModelError> {
        if params.len() != self.slots.len() {
            return Err(ModelError::Dimension { expected: self.slots.len(), got: params.len() });
        }
        let mut values = self.values;
        let mut fluid_values = self.fluid_values.clone();
        let mut body_values = self.body_values.clone();
        for (&slot, &p) in self.slots.iter().zip(params) {
            match slot {
                Slot::Swimmer(i) => values.0[i] = p,
                Slot::Fluid(i) => fluid_values[i] = p,
                Slot::Body(i) => body_values[i] = p,
            }
        }
        self.body.check(&body_values).map_err(|e| match e {
            ModelError::Config { field, reason } => ModelError::Evaluation(format!("parameter `{field}` {reason}")),
            other => other,
        })?;
        if let Some((field, reason)) = values.invalid(self.swimmers) {
            return Err(ModelError::Evaluation(format!("parameter `{field}` {reason}")));
        }
        let mut kernel = self.fluid.build(&fluid_values).map_err(|e| match e {
            ModelError::Config { field, reason } => ModelError::Evaluation(format!("parameter `{field}` {reason}")),
            other => other,
        })?;
        if !kernel.set_code_path(self.code_path) {
            return Err(ModelError::Evaluation(format!("the fluid has no code path `{}` here", self.code_path)));
        }
        let v = |name: &str| values.get(name);
        let shape = Shape {
            layout: self.layout,
            head_radius: v("H_r"),
            neck_gap: v("neck_gap"),
            swimmers: self.swimmers,
            separation: v("d"),
            origin: self.origin,
        };
        let (mut x, mut y) = (Vec::new(), Vec::new());
        shape.initial_points(&mut x, &mut y);
        let elastic = Elastic {
            k_c: v("K_C"),
            k_t: v("K_T"),
            k_hc: v("K_HC"),
            k_ht: v("K_HT"),
            k_nt: v("K_NT"),
            k_na: v("K_NA"),
            head_radius: v("H_r"),
            wave: TravelingWave { amplitude: v("a"), wavenumber: v("eta"), omega: v("omega"), phase: v("phase") },
        };
        let n = self.layout.len();
        let bodies = (0..self.swimmers)
            .map(|i| {
                let rest = Points { x: &x[i * n..(i + 1) * n], y: &y[i * n..(i + 1) * n] };
                Body { terms: self.body.terms(&body_values, &self.layout, &elastic, rest) }
            })
            .collect();
        let sim = Simulation::new(self.layout, bodies, kernel, self.dt, self.length_limits);
        Ok((sim, State { x, y, step: 0 }))
    }

    /// Run for `params`, recording every point every `frame_every` steps (and at t = 0).
    /// Returns the trajectory and the simulation (for forces and flow at any frame).
    pub fn trajectory(&self, params: &[f64], frame_every: usize) -> Result<(Trajectory, Simulation), ModelError> {
        let frame_every = frame_every.max(1);
        let (sim, mut state) = self.instance(params)?;
        let steps = self.steps();
        let mut traj = Trajectory::with_capacity(self.layout, self.swimmers, steps / frame_every + 1);
        traj.push(0.0, &state.x, &state.y);
        sim.run(&mut state, steps, frame_every, |_, t, x, y| traj.push(t, x, y))?;
        Ok((traj, sim))
    }

    /// The model outputs from a trajectory whose frames include every observation time
    /// (frames at multiples of `dt_obs`, matched by time to within Δt/2).
    pub fn outputs_from(&self, traj: &Trajectory) -> Result<Vec<f64>, ModelError> {
        let mut frames = Vec::with_capacity(self.n_obs + 1);
        let mut f = 0;
        for k in 0..=self.n_obs {
            let t = (k * self.obs_every) as f64 * self.dt;
            while f < traj.len() && traj.times[f] < t - 0.5 * self.dt {
                f += 1;
            }
            if f == traj.len() || (traj.times[f] - t).abs() > 0.5 * self.dt {
                return Err(ModelError::Evaluation(format!("trajectory has no frame at observation time {t}")));
            }
            frames.push(f);
        }
        let mut out = Vec::with_capacity(self.n_obs * self.observable.channels().len());
        for w in frames.windows(2) {
            self.observable.observe(traj.frame(w[0]), traj.frame(w[1]), self.dt_obs, &mut out);
        }
        Ok(out)
    }
}

impl ForwardModel for SwimmerModel {
    fn param_names(&self) -> Vec<String> {
        self.names.clone()
    }
    /// The fluid's pair-loop path (every path gives the same bits).
    fn code_path(&self) -> Option<&'static str> {
        Some(self.code_path_name)
    }
    /// `auto`, `scalar`, `avx2` or `avx512` ([`SwimmerModel::set_code_path`]).
    fn select_code_path(&mut self, name: &str) -> Result<(), ModelError> {
        let path: CodePath = name.parse().map_err(|reason| ModelError::config("code_path", reason))?;
        self.set_code_path(path)
    }

    fn layout(&self) -> OutputLayout {
        let per = self.observable.channels();
        let channels = (0..self.n_obs).flat_map(|_| per.iter().cloned()).collect();
        OutputLayout { channels }
    }

    fn evaluate(&self, params: &[f64]) -> Result<Vec<f64>, ModelError> {
        let (sim, mut state) = self.instance(params)?;
        let mut out = Vec::with_capacity(self.n_obs * self.observable.channels().len());
        let (mut px, mut py) = (state.x.clone(), state.y.clone());
        let layout = self.layout;
        let (observable, dt_obs) = (&self.observable, self.dt_obs);
        sim.run(&mut state, self.steps(), self.obs_every, |_, _, x, y| {
            let prev = Frame { layout: &layout, x: &px, y: &py };
            let cur = Frame { layout: &layout, x, y };
            observable.observe(prev, cur, dt_obs, &mut out);
            px.copy_from_slice(x);
            py.copy_from_slice(y);
        })?;
        if let Some(bad) = out.iter().find(|v| !v.is_finite()) {
            return Err(ModelError::Evaluation(format!("non-finite output {bad}")));
        }
        Ok(out)
    }

    fn nominal(&self) -> Option<Vec<f64>> {
        Some(
            self.slots
                .iter()
                .map(|&s| match s {
                    Slot::Swimmer(i) => self.values.0[i],
                    Slot::Fluid(i) => self.fluid_values[i],
                    Slot::Body(i) => self.body_values[i],
                })
                .collect(),
        )
    }
}
