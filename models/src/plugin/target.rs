//! `[target] type = "plugin"` and `[target] type = "program"`: a log-likelihood the user
//! already has, in a shared library of the C ABI of `include/pisces_likelihood.h` or in an
//! external program speaking the protocol of `[model] type = "program"`. See docs/plugins.md.
//!
//! ```toml
//! [target]
//! type = "plugin"
//! library = "plugins/libbanana_lnl.so"   # relative to the configuration file
//! settings = { a = 1.0, b = 1.5, c = 1.0 }   # or a string; a table is passed as JSON
//! serial = false                         # true: one call at a time (global state)
//!
//! [target]
//! type = "program"
//! command = ["python3", "banana_lnl.py", "1.0", "1.5", "1.0"]
//! names = ["x", "y"]
//! mode = "persistent"                    # or "per_evaluation"
//! timeout = 10.0
//! ```
//!
//! The loader and the processes are the model plug-ins' (`super::library`, `super::program`):
//! the same version check, error rules, failure counting and `external_code`. The value is
//! ln L: −∞ is a zero likelihood, NaN or +∞ a failed evaluation.

use super::Settings;
use super::library::{Abi, CountFn, Instance, Lifecycle, Loaded, NameFn, library_code};
use super::program::{FailureCounts, Program, ProgramMode, Reason, check_names, default_timeout, program_code};
use pisces_core::model::ExternalCode;
use pisces_core::{BuildContext, Likelihood, ModelError, TargetConfig};
use serde::{Deserialize, Serialize};
use std::ffi::{c_char, c_void};
use std::path::{Path, PathBuf};

/// The ABI version of `include/pisces_likelihood.h` this host speaks.
pub const LIKELIHOOD_ABI_VERSION: u32 = 1;

/// The log-likelihood ABI of `include/pisces_likelihood.h`.
const LIKELIHOOD_ABI: Abi = Abi {
    kind: "log-likelihood plug-in",
    header: "include/pisces_likelihood.h",
    version_symbol: "pisces_likelihood_abi_version",
    version: LIKELIHOOD_ABI_VERSION,
    other: (
        "pisces_abi_version",
        "a model plug-in (include/pisces_model.h)",
        "use it as [model] type = \"plugin\" with [noise] and [data]",
    ),
};

type LnLikelihoodFn =
    unsafe extern "C" fn(*const c_void, *mut c_void, *const f64, usize, *mut f64, *mut c_char, usize) -> i32;

/// ln L as a likelihood takes it: −∞ is a zero likelihood, NaN or +∞ a failed evaluation.
fn checked(v: f64, who: impl FnOnce() -> String) -> Result<f64, ModelError> {
    if v.is_nan() || v == f64::INFINITY {
        return Err(ModelError::Evaluation(format!("{}: log-likelihood is {v}", who())));
    }
    Ok(v)
}

/// The `[target]` table of `type = "plugin"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PluginTargetConfig {
    /// Path of the shared library, relative to the configuration file.
    pub library: PathBuf,
    /// Settings handed to `pisces_likelihood_create`: a string, or a table passed as JSON.
    #[serde(default)]
    pub settings: Settings,
    /// Make one call into the library at a time (for codes with global mutable state).
    #[serde(default)]
    pub serial: bool,
}

#[typetag::serde(name = "plugin")]
impl TargetConfig for PluginTargetConfig {
    fn build(&self, ctx: &BuildContext) -> Result<Box<dyn Likelihood>, ModelError> {
        Ok(Box::new(PluginTarget::load(self, ctx)?))
    }

    fn external_code(&self, ctx: &BuildContext) -> Option<ExternalCode> {
        Some(library_code(&self.library, ctx, "log-likelihood plug-in library"))
    }
}

/// A log-likelihood loaded from a shared library (C ABI version [`LIKELIHOOD_ABI_VERSION`]).
#[derive(Debug)]
pub struct PluginTarget {
    inst: Instance,
    ln_likelihood: LnLikelihoodFn,
    names: Vec<String>,
}

impl PluginTarget {
    /// Load the library, check its ABI version, create the likelihood from the settings and
    /// read its parameter names; errors name the configuration field.
    pub fn load(c: &PluginTargetConfig, ctx: &BuildContext) -> Result<Self, ModelError> {
        let lib = Loaded::open(ctx.resolve(&c.library), &LIKELIHOOD_ABI)?;
        let life = Lifecycle {
            create: lib.symbol("pisces_likelihood_create")?,
            state_create: lib.symbol("pisces_likelihood_state_create")?,
            state_destroy: lib.symbol("pisces_likelihood_state_destroy")?,
            destroy: lib.symbol("pisces_likelihood_destroy")?,
        };
        let param_count: CountFn = lib.symbol("pisces_likelihood_param_count")?;
        let param_name: NameFn = lib.symbol("pisces_likelihood_param_name")?;
        let ln_likelihood: LnLikelihoodFn = lib.symbol("pisces_ln_likelihood")?;
        // From here on `inst` owns the handle: its Drop destroys it.
        let inst = Instance::create(lib, life, &c.settings, c.serial)?;
        let names = inst.param_names(param_count, param_name)?;
        inst.check_state()?;
        Ok(PluginTarget { inst, ln_likelihood, names })
    }

    /// The library's path.
    pub fn path(&self) -> &Path {
        self.inst.path()
    }
}

impl Likelihood for PluginTarget {
    fn param_names(&self) -> Vec<String> {
        self.names.clone()
    }

    fn ln_likelihood(&self, theta: &[f64]) -> Result<f64, ModelError> {
        if theta.len() != self.names.len() {
            return Err(ModelError::Dimension { expected: self.names.len(), got: theta.len() });
        }
        let mut v = f64::NAN;
        let f = self.ln_likelihood;
        self.inst.call(|handle, state, msg, msg_len| {
            // SAFETY: handle is live, `state` is used by this thread alone, theta holds
            // n_params values, `v` is one writable double, msg msg_len writable bytes.
            unsafe { f(handle, state, theta.as_ptr(), theta.len(), &mut v, msg, msg_len) }
        })?;
        checked(v, || format!("plug-in {}", self.path().display()))
    }
}

/// The `[target]` table of `type = "program"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProgramTargetConfig {
    /// Program and arguments; run in the configuration's directory, where a program
    /// path containing `/` is resolved.
    pub command: Vec<String>,
    /// Parameter names, in the order of `params` in a request.
    pub names: Vec<String>,
    /// `persistent` (default) or `per_evaluation`.
    #[serde(default)]
    pub mode: ProgramMode,
    /// Seconds one evaluation may take (default 60).
    #[serde(default = "default_timeout")]
    pub timeout: f64,
}

#[typetag::serde(name = "program")]
impl TargetConfig for ProgramTargetConfig {
    fn build(&self, ctx: &BuildContext) -> Result<Box<dyn Likelihood>, ModelError> {
        Ok(Box::new(ProgramTarget::new(self, ctx)?))
    }

    fn external_code(&self, ctx: &BuildContext) -> Option<ExternalCode> {
        program_code(&self.command, ctx, "log-likelihood program")
    }
}

/// A log-likelihood evaluated by an external program.
#[derive(Debug)]
pub struct ProgramTarget {
    program: Program,
    names: Vec<String>,
}

impl ProgramTarget {
    /// Validate the configuration and start one process (which checks the command runs).
    pub fn new(c: &ProgramTargetConfig, ctx: &BuildContext) -> Result<Self, ModelError> {
        check_names(&c.names, "the target")?;
        let program = Program::start(&c.command, c.mode, c.timeout, ctx)?;
        Ok(ProgramTarget { program, names: c.names.clone() })
    }

    /// Failed evaluations so far, by reason.
    pub fn failures(&self) -> FailureCounts {
        self.program.failures()
    }
}

/// The `ln_likelihood` of a reply: a number, or `null` for −∞ (JSON has no infinities).
fn read_ln_likelihood(reply: &serde_json::Value, short: &str) -> Result<f64, (Reason, String)> {
    match reply.get("ln_likelihood") {
        Some(serde_json::Value::Null) => Ok(f64::NEG_INFINITY),
        Some(v) => v.as_f64().ok_or_else(|| (Reason::Malformed, format!("`ln_likelihood` is `{v}`, not a number"))),
        None => Err((
            Reason::Malformed,
            format!("malformed reply `{short}`: expected {{\"ln_likelihood\": number}} or {{\"error\": \"...\"}}"),
        )),
    }
}

impl Likelihood for ProgramTarget {
    fn param_names(&self) -> Vec<String> {
        self.names.clone()
    }

    fn ln_likelihood(&self, theta: &[f64]) -> Result<f64, ModelError> {
        if theta.len() != self.names.len() {
            return Err(ModelError::Dimension { expected: self.names.len(), got: theta.len() });
        }
        self.program.evaluate(theta, read_ln_likelihood)
    }
}
