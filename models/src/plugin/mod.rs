//! Models and log-likelihoods from outside the binary: shared libraries speaking the C ABI
//! of `include/pisces_model.h` ([`library`], `[model] type = "plugin"`) and external programs
//! speaking newline-delimited JSON ([`program`], `[model] type = "program"`); the same two
//! ways for a log-likelihood ([`target`], `[target] type = "plugin"` with
//! `include/pisces_likelihood.h`, and `[target] type = "program"`). See `docs/plugins.md`.

pub mod library;
pub mod program;
pub mod target;

pub use library::{PluginConfig, PluginModel};
pub use program::{FailureCounts, ProgramConfig, ProgramMode, ProgramModel};
pub use target::{PluginTarget, PluginTargetConfig, ProgramTarget, ProgramTargetConfig};

use serde::{Deserialize, Serialize};

/// Most outputs a plug-in or program model may have (its channel names alone take about
/// 24 bytes each, before any data): larger counts are refused as configuration errors.
pub const MAX_OUTPUTS: usize = 100_000_000;

/// Refuse an output count above [`MAX_OUTPUTS`] as a configuration error on `field`, with
/// the memory one evaluation's channel names and values would need (`what` starts the message).
pub fn check_output_count(field: &str, what: &str, n: usize) -> Result<(), pisces_core::ModelError> {
    if n <= MAX_OUTPUTS {
        return Ok(());
    }
    let gb = n as f64 * (std::mem::size_of::<String>() + std::mem::size_of::<f64>()) as f64 / 1e9;
    Err(pisces_core::ModelError::config(
        field,
        format!(
            "{what} {n} outputs, more than the {MAX_OUTPUTS} a model may have \
             (about {gb:.1} GB of memory for one evaluation's channel names and values)"
        ),
    ))
}

/// Plug-in settings: a string passed as it is, or a table passed as JSON text.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Settings {
    Text(String),
    Table(toml::Table),
}

impl Default for Settings {
    fn default() -> Self {
        Settings::Text(String::new())
    }
}

impl Settings {
    /// The text handed to the plug-in (a table becomes a JSON object).
    pub fn text(&self) -> String {
        match self {
            Settings::Text(s) => s.clone(),
            Settings::Table(t) => serde_json::to_string(t).unwrap_or_else(|_| "{}".to_string()),
        }
    }
}
