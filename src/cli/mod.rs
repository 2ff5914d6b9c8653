//! The command line: [`main`] (and [`run_main`]) is all it offers a program, such as your
//! own binary with your models linked in (docs/plugins.md). The run directory's files and
//! records are [`crate::run_dir`]'s, the engines the workspace crates'.
//!
//! One module per subcommand; each has `Args` (clap) and `run(Args)`. Shared pieces:
//! `config` (loading a configuration with `--set` overrides, errors naming file and
//! field), `output` (paths the user names), `progress` (progress bar or plain lines).

mod app;
mod code;
mod compare;
mod config;
mod output;
mod plot;
mod progress;
mod run;
mod sbc;
mod serve;
mod simulate;
mod synth;

pub use app::{main, run_main};

use std::fmt;

/// Marks an error as the user's input being wrong (exit code 2), as opposed to a
/// runtime failure (exit code 1).
#[derive(Debug)]
pub(crate) struct BadInput(pub String);

impl fmt::Display for BadInput {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for BadInput {}

/// Build a bad-input error (exit code 2).
pub(crate) fn bad_input(msg: impl Into<String>) -> anyhow::Error {
    anyhow::Error::new(BadInput(msg.into()))
}

/// Exit code for an error: 2 if any cause in its chain is bad input, else 1.
pub(crate) fn exit_code(err: &anyhow::Error) -> u8 {
    if err.chain().any(|c| c.downcast_ref::<BadInput>().is_some()) { 2 } else { 1 }
}

/// Write `text` to standard output; a failed write (a full disk, a closed file) is an
/// error (exit code 1), never a panic as in `print!`.
pub(crate) fn print_out(text: &str) -> anyhow::Result<()> {
    use std::io::Write as _;
    let mut out = std::io::stdout().lock();
    out.write_all(text.as_bytes())
        .and_then(|()| out.flush())
        .map_err(|e| anyhow::anyhow!("cannot write to standard output: {e}"))
}

/// Write one line to standard error, ignoring failure (there is nowhere left to report it).
pub(crate) fn eprint_line(line: &str) {
    use std::io::Write as _;
    let _ = writeln!(std::io::stderr().lock(), "{line}");
}

/// `--threads` above this many per core is capped: more threads than cores only add
/// contention (results do not depend on the count).
pub(crate) const THREADS_PER_CORE: usize = 4;

/// The thread count for `n` threads asked for by `source` (`--threads N` or
/// `RAYON_NUM_THREADS=N`) on this machine, with a warning when it was capped.
pub(crate) fn capped_threads(n: usize, source: &str) -> (usize, Option<String>) {
    let cores = std::thread::available_parallelism().map_or(1, |c| c.get());
    let max = cores * THREADS_PER_CORE;
    if n <= max {
        return (n, None);
    }
    let msg = format!(
        "warning: {source}: capped at {max} ({THREADS_PER_CORE} per core, {cores} core(s)); more threads only add contention"
    );
    (max, Some(msg))
}

/// The size of the rayon pool to build, with its warning, from `--threads` or else the
/// `RAYON_NUM_THREADS` value `env` (rayon would use that one uncapped); `None` leaves
/// rayon's default (all cores: no variable, or one that is 0 or not a number, as rayon reads it).
pub(crate) fn pool_threads(flag: Option<usize>, env: Option<&str>) -> Result<Option<(usize, Option<String>)>, String> {
    match flag {
        Some(0) => Err("--threads: must be at least 1".into()),
        Some(n) => Ok(Some(capped_threads(n, &format!("--threads {n}")))),
        None => Ok(env
            .and_then(|v| v.trim().parse::<usize>().ok())
            .filter(|&n| n > 0)
            .map(|n| capped_threads(n, &format!("RAYON_NUM_THREADS={n}")))),
    }
}

/// The error and its causes, `: `-separated like `{:#}`, leaving out a cause whose text
/// the message before it already ends with (an I/O error quoted by its wrapper).
pub(crate) fn error_text(err: &anyhow::Error) -> String {
    let mut text = String::new();
    for cause in err.chain() {
        let c = cause.to_string();
        if text.is_empty() {
            text = c;
        } else if !text.ends_with(&c) {
            text.push_str(": ");
            text.push_str(&c);
        }
    }
    text
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_quoted_cause_is_not_repeated() {
        let io = std::io::Error::other("Is a directory (os error 21)");
        let wrapped = anyhow::Error::new(io).context("x.csv: Is a directory (os error 21)").context("cannot finish");
        assert_eq!(error_text(&wrapped), "cannot finish: x.csv: Is a directory (os error 21)");
        let plain = anyhow::anyhow!("inner").context("outer");
        assert_eq!(error_text(&plain), "outer: inner");
    }

    #[test]
    fn thread_counts_are_capped_per_core() {
        let cores = std::thread::available_parallelism().map_or(1, |c| c.get());
        assert_eq!(capped_threads(1, "--threads 1"), (1, None));
        let (n, w) = capped_threads(10_000, "--threads 10000");
        assert_eq!(n, cores * THREADS_PER_CORE);
        assert!(w.unwrap().contains("--threads 10000: capped"));
    }

    /// `RAYON_NUM_THREADS` is capped as `--threads` is (rayon took 1000 as it was), and
    /// `--threads` wins over it.
    #[test]
    fn the_environment_thread_count_is_capped_too() {
        let max = std::thread::available_parallelism().map_or(1, |c| c.get()) * THREADS_PER_CORE;
        let (n, w) = pool_threads(None, Some("100000")).unwrap().unwrap();
        assert_eq!(n, max);
        assert!(w.unwrap().contains("RAYON_NUM_THREADS=100000: capped at"));
        assert_eq!(pool_threads(None, Some("1")).unwrap(), Some((1, None)));
        assert_eq!(pool_threads(Some(2), Some("100000")).unwrap(), Some((2, None)));
        assert_eq!(pool_threads(None, None).unwrap(), None);
        assert_eq!(pool_threads(None, Some("0")).unwrap(), None);
        assert_eq!(pool_threads(None, Some("many")).unwrap(), None);
        assert!(pool_threads(Some(0), None).is_err());
    }
}
