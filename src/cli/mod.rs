//! One module per subcommand; each has `Args` (clap) and `run(Args)`.
//!
//! Shared pieces: [`config`] (loading a configuration with `--set` overrides, errors
//! naming file and field), [`output`] (the run directory's files), [`summary`]
//! (statistics in `summary.json`), [`progress`] (progress bar or plain lines).

mod app;
pub mod compare;
pub mod config;
pub mod output;
pub mod plot;
pub mod progress;
pub mod run;
pub mod simulate;
pub mod summary;
pub mod synth;

pub use app::{main, run_main};

use std::fmt;

/// Marks an error as the user's input being wrong (exit code 2), as opposed to a
/// runtime failure (exit code 1).
#[derive(Debug)]
pub struct BadInput(pub String);

impl fmt::Display for BadInput {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for BadInput {}

/// Build a bad-input error (exit code 2).
pub fn bad_input(msg: impl Into<String>) -> anyhow::Error {
    anyhow::Error::new(BadInput(msg.into()))
}

/// Exit code for an error: 2 if any cause in its chain is bad input, else 1.
pub fn exit_code(err: &anyhow::Error) -> u8 {
    if err.chain().any(|c| c.downcast_ref::<BadInput>().is_some()) { 2 } else { 1 }
}
