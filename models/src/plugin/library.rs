//! `[model] type = "plugin"`: a model in a shared library that implements the C ABI of
//! `include/pisces_model.h`, loaded with libloading.
//!
//! ```toml
//! [model]
//! type = "plugin"
//! library = "plugins/liboscillator.so"   # relative to the configuration file
//! settings = { t_final = 10.0, n_obs = 40 }   # or a string; a table is passed as JSON
//! serial = false                         # true: one call at a time (global state)
//! nominal = [2.0, 0.1]                   # optional, for `pisces synth`
//! ```
//!
//! A crash inside the library cannot be contained (it ends the process); use
//! `type = "program"` ([`super::program`]) for codes that may crash or hang.

use super::Settings;
use pisces_core::model::{CodeFile, ExternalCode};
use pisces_core::{BuildContext, ForwardModel, ModelConfig, ModelError, OutputLayout};
use serde::{Deserialize, Serialize};
use std::ffi::{CStr, CString, c_char, c_void};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// The ABI version of `include/pisces_model.h` this host speaks.
pub const ABI_VERSION: u32 = 1;

/// Bytes of the message buffer handed to the plug-in.
const MSG_LEN: usize = 1024;

/// The `[model]` table of `type = "plugin"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PluginConfig {
    /// Path of the shared library, relative to the configuration file.
    pub library: PathBuf,
    /// Settings handed to `pisces_model_create`: a string, or a table passed as JSON.
    #[serde(default)]
    pub settings: Settings,
    /// Make one call into the library at a time (for codes with global mutable state).
    #[serde(default)]
    pub serial: bool,
    /// Nominal parameter values (for synthetic data).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub nominal: Option<Vec<f64>>,
}

#[typetag::serde(name = "plugin")]
impl ModelConfig for PluginConfig {
    fn build(&self, ctx: &BuildContext) -> Result<Box<dyn ForwardModel>, ModelError> {
        Ok(Box::new(PluginModel::load(self, ctx)?))
    }

    fn external_code(&self, ctx: &BuildContext) -> Option<ExternalCode> {
        let path = ctx.resolve(&self.library);
        let shown = std::path::absolute(&path).unwrap_or_else(|_| path.clone());
        Some(ExternalCode {
            description: format!("loading plug-in library {}", shown.display()),
            files: vec![CodeFile { role: "library".into(), name: self.library.display().to_string(), path }],
        })
    }
}

type AbiVersionFn = unsafe extern "C" fn() -> u32;
type ModelCreateFn = unsafe extern "C" fn(*const c_char, *mut c_char, usize) -> *mut c_void;
type CountFn = unsafe extern "C" fn(*const c_void) -> usize;
type NameFn = unsafe extern "C" fn(*const c_void, usize) -> *const c_char;
type StateCreateFn = unsafe extern "C" fn(*const c_void, *mut c_char, usize) -> *mut c_void;
type EvaluateFn =
    unsafe extern "C" fn(*const c_void, *mut c_void, *const f64, usize, *mut f64, usize, *mut c_char, usize) -> i32;
type StateDestroyFn = unsafe extern "C" fn(*const c_void, *mut c_void);
type ModelDestroyFn = unsafe extern "C" fn(*mut c_void);

/// The library's entry points (plain function pointers, valid while the library is loaded).
#[derive(Debug, Clone, Copy)]
struct Api {
    param_count: CountFn,
    param_name: NameFn,
    output_count: CountFn,
    channel_name: NameFn,
    state_create: StateCreateFn,
    evaluate: EvaluateFn,
    state_destroy: StateDestroyFn,
    model_destroy: ModelDestroyFn,
}

/// A per-thread state handle of the plug-in.
#[derive(Debug)]
struct StatePtr(*mut c_void);

// SAFETY: the ABI lets a state move between threads as long as one thread uses it at a
// time; the pool hands each state to one evaluation at a time.
unsafe impl Send for StatePtr {}

/// A model loaded from a shared library (C ABI version [`ABI_VERSION`]).
#[derive(Debug)]
pub struct PluginModel {
    path: PathBuf,
    api: Api,
    handle: *mut c_void,
    names: Vec<String>,
    channels: Vec<String>,
    nominal: Option<Vec<f64>>,
    /// Idle states; an evaluation takes one (or creates one) and gives it back.
    states: Mutex<Vec<StatePtr>>,
    /// Held around every call when the configuration says `serial = true`.
    serial: Option<Mutex<()>>,
    /// Declared last: dropped after the model and its states are destroyed.
    _library: libloading::Library,
}

// SAFETY: by the ABI the model handle is only read after creation (shared by all threads),
// and states are used by one thread at a time (the pool); `serial` serialises all calls
// for libraries that cannot even do that.
unsafe impl Send for PluginModel {}
// SAFETY: as for Send: `&PluginModel` only reads the handle and takes states from a mutex.
unsafe impl Sync for PluginModel {}

fn message(buf: &[u8]) -> String {
    let end = buf.iter().position(|&b| b == 0).unwrap_or(buf.len());
    String::from_utf8_lossy(&buf[..end]).trim().to_string()
}

fn symbol<T: Copy>(lib: &libloading::Library, path: &Path, name: &str) -> Result<T, ModelError> {
    // SAFETY: the type T of each symbol is the signature declared in include/pisces_model.h;
    // a library that exports the name with another signature breaks the ABI contract.
    let sym = unsafe { lib.get::<T>(name) }.map_err(|e| {
        ModelError::config("library", format!("{}: missing symbol `{name}` of the plug-in ABI: {e}", path.display()))
    })?;
    Ok(*sym)
}

/// Read a name returned by the plug-in; `what` names it in messages.
fn read_name(p: *const c_char, path: &Path, what: &str) -> Result<String, ModelError> {
    if p.is_null() {
        return Err(ModelError::config("library", format!("{}: {what} is NULL", path.display())));
    }
    // SAFETY: the ABI requires a NUL-terminated string valid until the model is destroyed;
    // it is copied at once.
    let s = unsafe { CStr::from_ptr(p) };
    let s =
        s.to_str().map_err(|_| ModelError::config("library", format!("{}: {what} is not UTF-8", path.display())))?;
    if s.trim().is_empty() {
        return Err(ModelError::config("library", format!("{}: {what} is empty", path.display())));
    }
    Ok(s.to_string())
}

impl PluginModel {
    /// Load the library, check its ABI version, create the model from the settings and
    /// read its parameter and channel names; errors name the configuration field.
    pub fn load(c: &PluginConfig, ctx: &BuildContext) -> Result<Self, ModelError> {
        let path = ctx.resolve(&c.library);
        if !path.is_file() {
            return Err(ModelError::config("library", format!("{}: no such file", path.display())));
        }
        // SAFETY: loading runs the library's initialisers; the configuration names the
        // library, and running its code is what a plug-in is for.
        let library = unsafe { libloading::Library::new(&path) }
            .map_err(|e| ModelError::config("library", format!("cannot load {}: {e}", path.display())))?;
        let abi_version: AbiVersionFn = symbol(&library, &path, "pisces_abi_version")?;
        // SAFETY: a function of no arguments, declared in the header.
        let version = unsafe { abi_version() };
        if version != ABI_VERSION {
            return Err(ModelError::config(
                "library",
                format!(
                    "{}: plug-in ABI version {version}, but this Pisces speaks version {ABI_VERSION} \
                     (rebuild the plug-in against include/pisces_model.h)",
                    path.display()
                ),
            ));
        }
        let model_create: ModelCreateFn = symbol(&library, &path, "pisces_model_create")?;
        let api = Api {
            param_count: symbol(&library, &path, "pisces_model_param_count")?,
            param_name: symbol(&library, &path, "pisces_model_param_name")?,
            output_count: symbol(&library, &path, "pisces_model_output_count")?,
            channel_name: symbol(&library, &path, "pisces_model_channel_name")?,
            state_create: symbol(&library, &path, "pisces_state_create")?,
            evaluate: symbol(&library, &path, "pisces_evaluate")?,
            state_destroy: symbol(&library, &path, "pisces_state_destroy")?,
            model_destroy: symbol(&library, &path, "pisces_model_destroy")?,
        };
        let settings =
            CString::new(c.settings.text()).map_err(|_| ModelError::config("settings", "contains a NUL character"))?;
        let mut msg = [0u8; MSG_LEN];
        // SAFETY: settings is NUL-terminated; msg is a writable buffer of MSG_LEN bytes.
        let handle = unsafe { model_create(settings.as_ptr(), msg.as_mut_ptr().cast(), MSG_LEN) };
        if handle.is_null() {
            return Err(ModelError::config(
                "settings",
                format!("the plug-in {} rejected its settings: {}", path.display(), message(&msg)),
            ));
        }
        // From here on `model` owns the handle: its Drop destroys it.
        let mut model = PluginModel {
            path,
            api,
            handle,
            names: Vec::new(),
            channels: Vec::new(),
            nominal: None,
            states: Mutex::new(Vec::new()),
            serial: c.serial.then(|| Mutex::new(())),
            _library: library,
        };
        let p = &model.path;
        // SAFETY: handle is a live model of this library.
        let n_params = unsafe { (api.param_count)(handle) };
        // SAFETY: as above.
        let n_out = unsafe { (api.output_count)(handle) };
        if n_params == 0 || n_params > 10_000 {
            return Err(ModelError::config("library", format!("{}: reports {n_params} parameters", p.display())));
        }
        if n_out == 0 {
            return Err(ModelError::config("library", format!("{}: reports {n_out} outputs", p.display())));
        }
        super::check_output_count("library", &format!("{}: reports", p.display()), n_out)?;
        let mut names = Vec::with_capacity(n_params);
        for i in 0..n_params {
            // SAFETY: i < param count, as the ABI requires.
            let s = read_name(unsafe { (api.param_name)(handle, i) }, p, &format!("the name of parameter {i}"))?;
            if names.contains(&s) {
                return Err(ModelError::config("library", format!("{}: parameter `{s}` is named twice", p.display())));
            }
            names.push(s);
        }
        let mut channels = Vec::with_capacity(n_out);
        for i in 0..n_out {
            // SAFETY: i < output count, as the ABI requires.
            channels.push(read_name(unsafe { (api.channel_name)(handle, i) }, p, &format!("channel of output {i}"))?);
        }
        if let Some(nom) = &c.nominal
            && nom.len() != n_params
        {
            return Err(ModelError::config(
                "nominal",
                format!("{} values, but the plug-in has {n_params} parameters ({})", nom.len(), names.join(", ")),
            ));
        }
        model.names = names;
        model.channels = channels;
        model.nominal = c.nominal.clone();
        // Create one state now: a plug-in that cannot make one is a configuration problem.
        let state = model.new_state().map_err(|e| ModelError::config("settings", e.to_string()))?;
        model.give_back(state);
        Ok(model)
    }

    /// The library's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn new_state(&self) -> Result<StatePtr, ModelError> {
        let mut msg = [0u8; MSG_LEN];
        // SAFETY: handle is live; msg is a writable buffer of MSG_LEN bytes.
        let s = unsafe { (self.api.state_create)(self.handle, msg.as_mut_ptr().cast(), MSG_LEN) };
        if s.is_null() {
            return Err(ModelError::Evaluation(format!(
                "plug-in {}: cannot create a state: {}",
                self.path.display(),
                message(&msg)
            )));
        }
        Ok(StatePtr(s))
    }

    fn take_state(&self) -> Result<StatePtr, ModelError> {
        let idle = self.states.lock().ok().and_then(|mut v| v.pop());
        match idle {
            Some(s) => Ok(s),
            None => self.new_state(),
        }
    }

    fn give_back(&self, s: StatePtr) {
        match self.states.lock() {
            Ok(mut v) => v.push(s),
            // SAFETY: a state of this model, no longer used by anyone.
            Err(_) => unsafe { (self.api.state_destroy)(self.handle, s.0) },
        }
    }
}

impl Drop for PluginModel {
    fn drop(&mut self) {
        let states = match self.states.get_mut() {
            Ok(v) => std::mem::take(v),
            Err(p) => std::mem::take(p.into_inner()),
        };
        for s in states {
            // SAFETY: every pooled state was made by this model and is idle (we are in drop).
            unsafe { (self.api.state_destroy)(self.handle, s.0) };
        }
        // SAFETY: the handle came from pisces_model_create and all its states are gone.
        unsafe { (self.api.model_destroy)(self.handle) };
    }
}

impl ForwardModel for PluginModel {
    fn param_names(&self) -> Vec<String> {
        self.names.clone()
    }

    fn layout(&self) -> OutputLayout {
        OutputLayout { channels: self.channels.clone() }
    }

    fn evaluate(&self, params: &[f64]) -> Result<Vec<f64>, ModelError> {
        if params.len() != self.names.len() {
            return Err(ModelError::Dimension { expected: self.names.len(), got: params.len() });
        }
        let _guard = match &self.serial {
            Some(m) => Some(m.lock().map_err(|_| ModelError::Evaluation("plug-in lock poisoned".into()))?),
            None => None,
        };
        let state = self.take_state()?;
        let n_out = self.channels.len();
        let mut out = vec![f64::NAN; n_out];
        let mut msg = [0u8; MSG_LEN];
        // SAFETY: handle is live, `state` is used by this thread alone, params holds
        // n_params values and out n_out writable values, msg MSG_LEN writable bytes.
        let status = unsafe {
            (self.api.evaluate)(
                self.handle,
                state.0,
                params.as_ptr(),
                params.len(),
                out.as_mut_ptr(),
                n_out,
                msg.as_mut_ptr().cast(),
                MSG_LEN,
            )
        };
        self.give_back(state);
        if status != 0 {
            let m = message(&msg);
            let m = if m.is_empty() { "no message".to_string() } else { m };
            return Err(ModelError::Evaluation(format!("plug-in {}: status {status}: {m}", self.path.display())));
        }
        Ok(out)
    }

    fn nominal(&self) -> Option<Vec<f64>> {
        self.nominal.clone()
    }
}
