//! The core's error type: configuration, data and model failures, each naming what is wrong.

use std::path::PathBuf;

/// Errors raised while building or checking an inference problem.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A configuration field is missing, malformed or inconsistent.
    #[error("`{field}`: {reason}")]
    Config { field: String, reason: String },
    /// A data file is unreadable or does not fit the model.
    #[error("data file {}: {reason}", file.display())]
    Data { file: PathBuf, reason: String },
    /// A file could not be read or written.
    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
    /// The model cannot run on the requested code path ([`BuildContext::with_code_path`](crate::BuildContext::with_code_path)).
    #[error("code path `{path}`: {reason}")]
    CodePath { path: String, reason: String },
    /// The model rejected its configuration or failed.
    #[error(transparent)]
    Model(#[from] crate::ModelError),
}

impl Error {
    /// Shorthand for a configuration error on `field`.
    pub fn config(field: impl Into<String>, reason: impl Into<String>) -> Self {
        Error::Config { field: field.into(), reason: reason.into() }
    }
    /// Shorthand for a data error in `file`.
    pub fn data(file: impl Into<PathBuf>, reason: impl Into<String>) -> Self {
        Error::Data { file: file.into(), reason: reason.into() }
    }
}
