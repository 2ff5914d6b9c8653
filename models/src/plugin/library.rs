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
//!
//! The loading, version check, state pool and error rules here (`Loaded`, `Instance`) are
//! shared with the log-likelihood plug-ins of `include/pisces_likelihood.h` ([`super::target`]).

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
        Some(library_code(&self.library, ctx, "plug-in library"))
    }
}

/// The external code of a plug-in library: the notice (`loading WHAT /abs/path`) and its file.
pub(crate) fn library_code(library: &Path, ctx: &BuildContext, what: &str) -> ExternalCode {
    let path = ctx.resolve(library);
    let shown = std::path::absolute(&path).unwrap_or_else(|_| path.clone());
    ExternalCode {
        description: format!("loading {what} {}", shown.display()),
        files: vec![CodeFile { role: "library".into(), name: library.display().to_string(), path }],
    }
}

type AbiVersionFn = unsafe extern "C" fn() -> u32;
/// `*_create(settings, msg, msg_len)`: the same signature in both ABIs.
pub(crate) type CreateFn = unsafe extern "C" fn(*const c_char, *mut c_char, usize) -> *mut c_void;
pub(crate) type CountFn = unsafe extern "C" fn(*const c_void) -> usize;
pub(crate) type NameFn = unsafe extern "C" fn(*const c_void, usize) -> *const c_char;
pub(crate) type StateCreateFn = unsafe extern "C" fn(*const c_void, *mut c_char, usize) -> *mut c_void;
type EvaluateFn =
    unsafe extern "C" fn(*const c_void, *mut c_void, *const f64, usize, *mut f64, usize, *mut c_char, usize) -> i32;
pub(crate) type StateDestroyFn = unsafe extern "C" fn(*const c_void, *mut c_void);
pub(crate) type DestroyFn = unsafe extern "C" fn(*mut c_void);

/// One C ABI of Pisces plug-ins: what its header is and how a library tells its version.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Abi {
    /// What such a library is, in messages.
    pub kind: &'static str,
    pub header: &'static str,
    pub version_symbol: &'static str,
    pub version: u32,
    /// The other ABI's version symbol, what such a library is and where it belongs: to name
    /// a library configured in the wrong place.
    pub other: (&'static str, &'static str, &'static str),
}

/// The model ABI of `include/pisces_model.h`.
pub(crate) const MODEL_ABI: Abi = Abi {
    kind: "model plug-in",
    header: "include/pisces_model.h",
    version_symbol: "pisces_abi_version",
    version: ABI_VERSION,
    other: (
        "pisces_likelihood_abi_version",
        "a log-likelihood plug-in (include/pisces_likelihood.h)",
        "use it as [target] type = \"plugin\"",
    ),
};

/// The entry points that create, use and destroy an instance and its states.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Lifecycle {
    pub create: CreateFn,
    pub state_create: StateCreateFn,
    pub state_destroy: StateDestroyFn,
    pub destroy: DestroyFn,
}

/// A per-thread state handle of the plug-in.
#[derive(Debug)]
struct StatePtr(*mut c_void);

// SAFETY: the ABIs let a state move between threads as long as one thread uses it at a
// time; the pool hands each state to one evaluation at a time.
unsafe impl Send for StatePtr {}

fn message(buf: &[u8]) -> String {
    let end = buf.iter().position(|&b| b == 0).unwrap_or(buf.len());
    String::from_utf8_lossy(&buf[..end]).trim().to_string()
}

/// A shared library of one of the plug-in ABIs, its version checked.
#[derive(Debug)]
pub(crate) struct Loaded {
    path: PathBuf,
    library: libloading::Library,
}

impl Loaded {
    /// Load `path` (resolved) and check that it speaks `abi`; errors are configuration
    /// errors on `library`, naming the file.
    pub fn open(path: PathBuf, abi: &Abi) -> Result<Self, ModelError> {
        if !path.is_file() {
            return Err(ModelError::config("library", format!("{}: no such file", path.display())));
        }
        // SAFETY: loading runs the library's initialisers; the configuration names the
        // library, and running its code is what a plug-in is for.
        let library = unsafe { libloading::Library::new(&path) }
            .map_err(|e| ModelError::config("library", format!("cannot load {}: {e}", path.display())))?;
        let loaded = Loaded { path, library };
        let abi_version: AbiVersionFn = match loaded.symbol(abi.version_symbol) {
            Ok(f) => f,
            Err(_) if loaded.symbol::<AbiVersionFn>(abi.other.0).is_ok() => {
                let (p, (other, what, fix)) = (loaded.path.display(), abi.other);
                let (kind, own) = (abi.kind, abi.version_symbol);
                let why = format!("{p}: {what}, exporting `{other}`, not a {kind} (no `{own}`): {fix}");
                return Err(ModelError::config("library", why));
            }
            Err(e) => return Err(e),
        };
        // SAFETY: a function of no arguments, declared in the header.
        let version = unsafe { abi_version() };
        if version != abi.version {
            return Err(ModelError::config(
                "library",
                format!(
                    "{}: {} ABI version {version}, but this Pisces speaks version {} (rebuild the plug-in \
                     against {})",
                    loaded.path.display(),
                    abi.kind,
                    abi.version,
                    abi.header
                ),
            ));
        }
        Ok(loaded)
    }

    /// The entry point `name`, of the signature `T` the header declares.
    pub fn symbol<T: Copy>(&self, name: &str) -> Result<T, ModelError> {
        // SAFETY: the type T of each symbol is the signature declared in the ABI's header;
        // a library that exports the name with another signature breaks the ABI contract.
        let sym = unsafe { self.library.get::<T>(name) }.map_err(|e| {
            let p = self.path.display();
            ModelError::config("library", format!("{p}: missing symbol `{name}` of the plug-in ABI: {e}"))
        })?;
        Ok(*sym)
    }
}

/// Read a name returned by the plug-in; `what` names it in messages.
fn read_name(p: *const c_char, path: &Path, what: &str) -> Result<String, ModelError> {
    if p.is_null() {
        return Err(ModelError::config("library", format!("{}: {what} is NULL", path.display())));
    }
    // SAFETY: the ABI requires a NUL-terminated string valid until the instance is
    // destroyed; it is copied at once.
    let s = unsafe { CStr::from_ptr(p) };
    let s =
        s.to_str().map_err(|_| ModelError::config("library", format!("{}: {what} is not UTF-8", path.display())))?;
    if s.trim().is_empty() {
        return Err(ModelError::config("library", format!("{}: {what} is empty", path.display())));
    }
    Ok(s.to_string())
}

/// A model or likelihood created by a plug-in library, with a pool of per-thread states:
/// the ownership, threading and error rules both ABIs share.
#[derive(Debug)]
pub(crate) struct Instance {
    path: PathBuf,
    handle: *mut c_void,
    life: Lifecycle,
    /// Idle states; an evaluation takes one (or creates one) and gives it back.
    states: Mutex<Vec<StatePtr>>,
    /// Held around every call when the configuration says `serial = true`.
    serial: Option<Mutex<()>>,
    /// Declared last: dropped after the instance and its states are destroyed.
    _library: libloading::Library,
}

// SAFETY: by the ABIs the handle is only read after creation (shared by all threads), and
// states are used by one thread at a time (the pool); `serial` serialises all calls for
// libraries that cannot even do that.
unsafe impl Send for Instance {}
// SAFETY: as for Send: `&Instance` only reads the handle and takes states from a mutex.
unsafe impl Sync for Instance {}

impl Instance {
    /// Create the instance from the settings (`NULL` is a configuration error on `settings`).
    pub fn create(loaded: Loaded, life: Lifecycle, settings: &Settings, serial: bool) -> Result<Self, ModelError> {
        let settings =
            CString::new(settings.text()).map_err(|_| ModelError::config("settings", "contains a NUL character"))?;
        let mut msg = [0u8; MSG_LEN];
        // SAFETY: settings is NUL-terminated; msg is a writable buffer of MSG_LEN bytes.
        let handle = unsafe { (life.create)(settings.as_ptr(), msg.as_mut_ptr().cast(), MSG_LEN) };
        if handle.is_null() {
            return Err(ModelError::config(
                "settings",
                format!("the plug-in {} rejected its settings: {}", loaded.path.display(), message(&msg)),
            ));
        }
        Ok(Instance {
            path: loaded.path,
            handle,
            life,
            states: Mutex::new(Vec::new()),
            serial: serial.then(|| Mutex::new(())),
            _library: loaded.library,
        })
    }

    /// The library's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// `count()` names from `name(i)`: `what(i)` in messages; `unique` refuses repeats.
    fn names(&self, count: usize, name: NameFn, what: &str, unique: bool) -> Result<Vec<String>, ModelError> {
        let mut names = Vec::with_capacity(count);
        for i in 0..count {
            // SAFETY: the handle is live and i < the count the library reported.
            let s = read_name(unsafe { name(self.handle, i) }, &self.path, &format!("{what} {i}"))?;
            if unique && names.contains(&s) {
                return Err(ModelError::config(
                    "library",
                    format!("{}: parameter `{s}` is named twice", self.path.display()),
                ));
            }
            names.push(s);
        }
        Ok(names)
    }

    /// A count the library reports (`count(handle)`).
    pub fn count(&self, count: CountFn) -> usize {
        // SAFETY: the handle is a live instance of this library.
        unsafe { count(self.handle) }
    }

    /// The parameter names: between 1 and 10 000 of them, each named once.
    pub fn param_names(&self, count: CountFn, name: NameFn) -> Result<Vec<String>, ModelError> {
        let n = self.count(count);
        if n == 0 || n > 10_000 {
            return Err(ModelError::config("library", format!("{}: reports {n} parameters", self.path.display())));
        }
        self.names(n, name, "the name of parameter", true)
    }

    /// Create one state now: a plug-in that cannot make one is a configuration problem.
    pub fn check_state(&self) -> Result<(), ModelError> {
        let state = self.new_state().map_err(|e| ModelError::config("settings", e.to_string()))?;
        self.give_back(state);
        Ok(())
    }

    /// One evaluation: `f(handle, state, msg, msg_len)` with a state of the pool, under the
    /// serial lock where configured; a non-zero status is a failed evaluation.
    pub fn call(
        &self,
        f: impl FnOnce(*const c_void, *mut c_void, *mut c_char, usize) -> i32,
    ) -> Result<(), ModelError> {
        let _guard = match &self.serial {
            Some(m) => Some(m.lock().map_err(|_| ModelError::Evaluation("plug-in lock poisoned".into()))?),
            None => None,
        };
        let state = self.take_state()?;
        let mut msg = [0u8; MSG_LEN];
        let status = f(self.handle, state.0, msg.as_mut_ptr().cast(), MSG_LEN);
        self.give_back(state);
        if status != 0 {
            let m = message(&msg);
            let m = if m.is_empty() { "no message".to_string() } else { m };
            return Err(ModelError::Evaluation(format!("plug-in {}: status {status}: {m}", self.path.display())));
        }
        Ok(())
    }

    fn new_state(&self) -> Result<StatePtr, ModelError> {
        let mut msg = [0u8; MSG_LEN];
        // SAFETY: handle is live; msg is a writable buffer of MSG_LEN bytes.
        let s = unsafe { (self.life.state_create)(self.handle, msg.as_mut_ptr().cast(), MSG_LEN) };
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
            // SAFETY: a state of this instance, no longer used by anyone.
            Err(_) => unsafe { (self.life.state_destroy)(self.handle, s.0) },
        }
    }
}

impl Drop for Instance {
    fn drop(&mut self) {
        let states = match self.states.get_mut() {
            Ok(v) => std::mem::take(v),
            Err(p) => std::mem::take(p.into_inner()),
        };
        for s in states {
            // SAFETY: every pooled state was made by this instance and is idle (we are in drop).
            unsafe { (self.life.state_destroy)(self.handle, s.0) };
        }
        // SAFETY: the handle came from the ABI's create function and all its states are gone.
        unsafe { (self.life.destroy)(self.handle) };
    }
}

/// A model loaded from a shared library (C ABI version [`ABI_VERSION`]).
#[derive(Debug)]
pub struct PluginModel {
    inst: Instance,
    evaluate: EvaluateFn,
    names: Vec<String>,
    channels: Vec<String>,
    nominal: Option<Vec<f64>>,
}

impl PluginModel {
    /// Load the library, check its ABI version, create the model from the settings and
    /// read its parameter and channel names; errors name the configuration field.
    pub fn load(c: &PluginConfig, ctx: &BuildContext) -> Result<Self, ModelError> {
        let lib = Loaded::open(ctx.resolve(&c.library), &MODEL_ABI)?;
        let life = Lifecycle {
            create: lib.symbol("pisces_model_create")?,
            state_create: lib.symbol("pisces_state_create")?,
            state_destroy: lib.symbol("pisces_state_destroy")?,
            destroy: lib.symbol("pisces_model_destroy")?,
        };
        let param_count: CountFn = lib.symbol("pisces_model_param_count")?;
        let param_name: NameFn = lib.symbol("pisces_model_param_name")?;
        let output_count: CountFn = lib.symbol("pisces_model_output_count")?;
        let channel_name: NameFn = lib.symbol("pisces_model_channel_name")?;
        let evaluate: EvaluateFn = lib.symbol("pisces_evaluate")?;
        // From here on `inst` owns the handle: its Drop destroys it.
        let inst = Instance::create(lib, life, &c.settings, c.serial)?;
        let names = inst.param_names(param_count, param_name)?;
        let p = inst.path();
        let n_out = inst.count(output_count);
        if n_out == 0 {
            return Err(ModelError::config("library", format!("{}: reports {n_out} outputs", p.display())));
        }
        super::check_output_count("library", &format!("{}: reports", p.display()), n_out)?;
        let channels = inst.names(n_out, channel_name, "channel of output", false)?;
        if let Some(nom) = &c.nominal
            && nom.len() != names.len()
        {
            let (n, all) = (names.len(), names.join(", "));
            return Err(ModelError::config(
                "nominal",
                format!("{} values, but the plug-in has {n} parameters ({all})", nom.len()),
            ));
        }
        inst.check_state()?;
        Ok(PluginModel { inst, evaluate, names, channels, nominal: c.nominal.clone() })
    }

    /// The library's path.
    pub fn path(&self) -> &Path {
        self.inst.path()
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
        let mut out = vec![f64::NAN; self.channels.len()];
        let (evaluate, n_out) = (self.evaluate, out.len());
        self.inst.call(|handle, state, msg, msg_len| {
            // SAFETY: handle is live, `state` is used by this thread alone, params holds
            // n_params values and out n_out writable values, msg msg_len writable bytes.
            unsafe { evaluate(handle, state, params.as_ptr(), params.len(), out.as_mut_ptr(), n_out, msg, msg_len) }
        })?;
        Ok(out)
    }

    fn nominal(&self) -> Option<Vec<f64>> {
        self.nominal.clone()
    }
}
