//! Models from outside the binary: shared libraries speaking the C ABI of
//! `include/pisces_model.h` ([`library`], `type = "plugin"`) and external programs
//! speaking newline-delimited JSON ([`program`], `type = "program"`). See `docs/plugins.md`.

pub mod library;
pub mod program;

pub use library::{PluginConfig, PluginModel};
pub use program::{FailureCounts, ProgramConfig, ProgramMode, ProgramModel};

use serde::{Deserialize, Serialize};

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
