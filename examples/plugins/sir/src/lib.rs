//! An SIR epidemic as a Pisces model plug-in (the C ABI of `include/pisces_model.h`).
//!
//! `S' = −β S I / N`, `I' = β S I / N − γ I`, `R' = γ I`, from `I(0) = initial_infected`,
//! integrated with classical Runge–Kutta. Parameters `beta`, `gamma`; outputs: the
//! infected fraction `I/N` at the end of every `every` days up to `days`, channel
//! `infected`. Settings (JSON object, defaults shown):
//! `{"population": 1000, "initial_infected": 1, "days": 60, "every": 2, "steps_per_day": 10}`
//! (`"panic": 1` makes every evaluation panic, to show the guard below at work).
//!
//! Every exported function catches panics: no unwinding crosses the C ABI.

use std::ffi::{CStr, c_char, c_void};
use std::panic::{AssertUnwindSafe, catch_unwind};

const ABI_VERSION: u32 = 1;

/// The configured model behind the opaque `pisces_model *`.
struct Model {
    /// Panic inside `pisces_evaluate` (setting `panic`, to show the guard at work).
    panic: bool,
    population: f64,
    initial_infected: f64,
    days: usize,
    every: usize,
    steps_per_day: usize,
}

/// Per-thread state behind `pisces_state *` (scratch for the daily curve).
struct State {
    curve: Vec<f64>,
}

const PARAM_NAMES: [&CStr; 2] = [c"beta", c"gamma"];
const CHANNEL: &CStr = c"infected";

/// Write `text` into the host's message buffer (truncated, NUL-terminated).
fn write_msg(msg: *mut c_char, len: usize, text: &str) {
    if msg.is_null() || len == 0 {
        return;
    }
    let n = text.len().min(len - 1);
    // SAFETY: the host passes a writable buffer of `len` bytes; n + 1 <= len.
    unsafe {
        std::ptr::copy_nonoverlapping(text.as_ptr(), msg.cast::<u8>(), n);
        *msg.add(n) = 0;
    }
}

/// The number after `"key":` in a flat JSON object, if the key is there.
fn setting(json: &str, key: &str) -> Result<Option<f64>, String> {
    let pat = format!("\"{key}\"");
    let Some(at) = json.find(&pat) else { return Ok(None) };
    let rest = json[at + pat.len()..].trim_start();
    let rest = rest.strip_prefix(':').ok_or_else(|| format!("setting `{key}`: expected `:`"))?.trim_start();
    let end = rest.find(|c: char| !(c.is_ascii_digit() || "+-.eE".contains(c))).unwrap_or(rest.len());
    rest[..end].parse::<f64>().map(Some).map_err(|_| format!("setting `{key}`: not a number"))
}

fn whole(json: &str, key: &str, default: usize, max: usize) -> Result<usize, String> {
    match setting(json, key)? {
        None => Ok(default),
        Some(v) if v >= 1.0 && v <= max as f64 && v.fract() == 0.0 => Ok(v as usize),
        Some(v) => Err(format!("setting `{key}` must be a whole number in [1, {max}], got {v}")),
    }
}

impl Model {
    fn from_settings(json: &str) -> Result<Model, String> {
        let population = setting(json, "population")?.unwrap_or(1000.0);
        let initial_infected = setting(json, "initial_infected")?.unwrap_or(1.0);
        if !(population.is_finite() && population > 0.0) {
            return Err(format!("setting `population` must be > 0, got {population}"));
        }
        if !(initial_infected > 0.0 && initial_infected < population) {
            return Err(format!("setting `initial_infected` must be in (0, population), got {initial_infected}"));
        }
        let days = whole(json, "days", 60, 100_000)?;
        let every = whole(json, "every", 2, days)?;
        let steps_per_day = whole(json, "steps_per_day", 10, 10_000)?;
        if days % every != 0 {
            return Err(format!("setting `days` = {days} must be a multiple of `every` = {every}"));
        }
        let panic = setting(json, "panic")?.unwrap_or(0.0) != 0.0;
        Ok(Model { panic, population, initial_infected, days, every, steps_per_day })
    }

    fn outputs(&self) -> usize {
        self.days / self.every
    }

    /// Infected fraction at the end of every day into `curve` (length `days`).
    fn simulate(&self, beta: f64, gamma: f64, curve: &mut [f64]) -> Result<(), String> {
        if self.panic {
            panic!("a panic inside the model (setting `panic`)");
        }
        if !(beta.is_finite() && beta >= 0.0) {
            return Err(format!("beta must be >= 0, got {beta}"));
        }
        if !(gamma.is_finite() && gamma >= 0.0) {
            return Err(format!("gamma must be >= 0, got {gamma}"));
        }
        let n = self.population;
        let f = |y: [f64; 3]| {
            let inf = beta * y[0] * y[1] / n;
            [-inf, inf - gamma * y[1], gamma * y[1]]
        };
        let mut y = [n - self.initial_infected, self.initial_infected, 0.0];
        let h = 1.0 / self.steps_per_day as f64;
        let add = |y: [f64; 3], k: [f64; 3], s: f64| [y[0] + s * k[0], y[1] + s * k[1], y[2] + s * k[2]];
        for c in curve.iter_mut() {
            for _ in 0..self.steps_per_day {
                let k1 = f(y);
                let k2 = f(add(y, k1, 0.5 * h));
                let k3 = f(add(y, k2, 0.5 * h));
                let k4 = f(add(y, k3, h));
                for i in 0..3 {
                    y[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
                }
            }
            *c = y[1] / n;
        }
        Ok(())
    }
}

/// Run `f`, turning a panic into `fallback` and a message.
fn guarded<T>(msg: *mut c_char, len: usize, fallback: T, f: impl FnOnce() -> T) -> T {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(v) => v,
        Err(_) => {
            write_msg(msg, len, "the plug-in panicked (caught at the ABI boundary)");
            fallback
        }
    }
}

/// The ABI version this plug-in implements.
#[unsafe(no_mangle)]
pub extern "C" fn pisces_abi_version() -> u32 {
    ABI_VERSION
}

/// Create the model from its settings; NULL and a message on failure.
///
/// # Safety
/// `settings` is NULL or a NUL-terminated string; `msg` a writable buffer of `msg_len` bytes.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn pisces_model_create(settings: *const c_char, msg: *mut c_char, msg_len: usize) -> *mut c_void {
    guarded(msg, msg_len, std::ptr::null_mut(), || {
        let text = if settings.is_null() {
            String::new()
        } else {
            // SAFETY: the host passes a NUL-terminated string.
            unsafe { CStr::from_ptr(settings) }.to_string_lossy().into_owned()
        };
        match Model::from_settings(&text) {
            Ok(m) => Box::into_raw(Box::new(m)).cast(),
            Err(e) => {
                write_msg(msg, msg_len, &e);
                std::ptr::null_mut()
            }
        }
    })
}

/// Number of parameters.
#[unsafe(no_mangle)]
pub extern "C" fn pisces_model_param_count(_model: *const c_void) -> usize {
    PARAM_NAMES.len()
}

/// Name of parameter `i`.
#[unsafe(no_mangle)]
pub extern "C" fn pisces_model_param_name(_model: *const c_void, i: usize) -> *const c_char {
    PARAM_NAMES.get(i).map_or(std::ptr::null(), |s| s.as_ptr())
}

/// Number of outputs.
///
/// # Safety
/// `model` came from `pisces_model_create`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn pisces_model_output_count(model: *const c_void) -> usize {
    // SAFETY: the host passes the live model it created.
    guarded(std::ptr::null_mut(), 0, 0, || unsafe { &*model.cast::<Model>() }.outputs())
}

/// Channel name of output `i`.
///
/// # Safety
/// `model` came from `pisces_model_create`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn pisces_model_channel_name(model: *const c_void, i: usize) -> *const c_char {
    // SAFETY: the host passes the live model it created.
    let n = guarded(std::ptr::null_mut(), 0, 0, || unsafe { &*model.cast::<Model>() }.outputs());
    if i < n { CHANNEL.as_ptr() } else { std::ptr::null() }
}

/// Create a per-thread state.
///
/// # Safety
/// `model` came from `pisces_model_create`; `msg` is a writable buffer of `msg_len` bytes.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn pisces_state_create(model: *const c_void, msg: *mut c_char, msg_len: usize) -> *mut c_void {
    guarded(msg, msg_len, std::ptr::null_mut(), || {
        // SAFETY: the host passes the live model it created.
        let m = unsafe { &*model.cast::<Model>() };
        Box::into_raw(Box::new(State { curve: vec![0.0; m.days] })).cast()
    })
}

/// Evaluate at `params` into `out`; 0 on success.
///
/// # Safety
/// As in `include/pisces_model.h`: live model and state, `n_params` readable values,
/// `n_out` writable values, a writable message buffer of `msg_len` bytes.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn pisces_evaluate(
    model: *const c_void,
    state: *mut c_void,
    params: *const f64,
    n_params: usize,
    out: *mut f64,
    n_out: usize,
    msg: *mut c_char,
    msg_len: usize,
) -> i32 {
    guarded(msg, msg_len, 2, || {
        // SAFETY: the host passes its live model and a state used by this thread alone.
        let (m, s) = unsafe { (&*model.cast::<Model>(), &mut *state.cast::<State>()) };
        if n_params != 2 || n_out != m.outputs() {
            write_msg(msg, msg_len, &format!("called with {n_params} parameters and {n_out} outputs"));
            return 1;
        }
        // SAFETY: n_params readable values, n_out writable values (checked above).
        let (p, out) = unsafe { (std::slice::from_raw_parts(params, 2), std::slice::from_raw_parts_mut(out, n_out)) };
        if let Err(e) = m.simulate(p[0], p[1], &mut s.curve) {
            write_msg(msg, msg_len, &e);
            return 1;
        }
        for (k, o) in out.iter_mut().enumerate() {
            *o = s.curve[(k + 1) * m.every - 1];
        }
        0
    })
}

/// Release a state.
///
/// # Safety
/// `state` came from `pisces_state_create` and is not used again.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn pisces_state_destroy(_model: *const c_void, state: *mut c_void) {
    if !state.is_null() {
        // SAFETY: made by Box::into_raw in pisces_state_create, released once.
        drop(unsafe { Box::from_raw(state.cast::<State>()) });
    }
}

/// Release the model.
///
/// # Safety
/// `model` came from `pisces_model_create` and is not used again.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn pisces_model_destroy(model: *mut c_void) {
    if !model.is_null() {
        // SAFETY: made by Box::into_raw in pisces_model_create, released once.
        drop(unsafe { Box::from_raw(model.cast::<Model>()) });
    }
}
