//! The `pisces` command line: parse, dispatch, map errors to exit codes.
//!
//! Exit codes: 0 success, 1 a run that failed at runtime, 2 bad input (config, data,
//! arguments), the message naming the file and field.

use clap::{Parser, Subcommand};
use std::process::ExitCode;

// Link the model crate so its typetag registrations exist in every binary using this.
use pisces_models as _;

#[derive(Parser)]
#[command(name = "pisces", version, about = "Bayesian uncertainty quantification for expensive simulators", long_about = None)]
struct Cli {
    /// Worker threads for parallel likelihood evaluations (the rayon pool) [default: all
    /// cores, or RAYON_NUM_THREADS]. Results do not depend on it.
    #[arg(long, short = 'j', global = true, value_name = "N")]
    threads: Option<usize>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Sample a posterior (TMCMC or Metropolis) described by a TOML file.
    Run(super::run::Args),
    /// Compare finished runs by their evidence: Bayes factors, model probabilities.
    Compare(super::compare::Args),
    /// Run the micro-swimmer model once and write observations, trajectories and pictures.
    Simulate(super::simulate::Args),
    /// Make a synthetic data set from a model configuration at its nominal parameters.
    Synth(super::synth::Args),
    /// Corner plot and per-stage diagnostics of a run directory.
    Plot(super::plot::Args),
    /// Simulation-based calibration: rank statistics of prior draws among posterior samples.
    Sbc(super::sbc::Args),
    /// Serve the configured problem (forward model, log-posterior, log-likelihood) to
    /// UM-Bridge clients over HTTP.
    Serve(super::serve::Args),
}

/// The `pisces` command line, for a binary of your own that links more models:
/// `use my_models as _; fn main() { pisces::cli::main() }` (docs/plugins.md).
pub fn main() {
    let code = run();
    if code != 0 {
        let _ = std::io::Write::flush(&mut std::io::stdout());
        std::process::exit(i32::from(code));
    }
}

/// Like [`main`], returning the exit code instead of exiting.
pub fn run_main() -> ExitCode {
    ExitCode::from(run())
}

/// Parse the arguments, run the subcommand, and map its error to an exit status. Under an
/// MPI launcher (`--features mpi`), rank 0 does this and the other ranks serve it.
fn run() -> u8 {
    // Die quietly on a closed pipe (`pisces compare ... | head`), as command-line tools do,
    // instead of panicking in `println!`.
    #[cfg(unix)]
    // SAFETY: restoring the default disposition of SIGPIPE before any thread starts.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    // MPI only when a launcher started this process; started by hand, threads.
    #[cfg(feature = "mpi")]
    let session = if pisces_mpi::LAUNCHER_VARIABLES.iter().any(|v| std::env::var_os(v).is_some()) {
        match pisces_mpi::Session::init() {
            Ok(s) => Some(s),
            Err(e) => {
                super::eprint_line(&format!("error: MPI: {e}"));
                return 1;
            }
        }
    } else {
        None
    };
    #[cfg(feature = "mpi")]
    if let Some(s) = session.as_ref().filter(|s| !s.is_root()) {
        // A worker: its own --threads or RAYON_NUM_THREADS, capped, silently (rank 0
        // reports bad arguments).
        let flag = Cli::try_parse().ok().and_then(|c| c.threads);
        if let Ok(Some((n, _))) = super::pool_threads(flag, std::env::var("RAYON_NUM_THREADS").ok().as_deref()) {
            let _ = rayon::ThreadPoolBuilder::new().num_threads(n).build_global();
        }
        pisces_mpi::serve(s, super::run::build_shipped);
        return 0;
    }
    #[cfg(feature = "mpi")]
    let backend = super::run::Backend { mpi: session.as_ref() };
    #[cfg(not(feature = "mpi"))]
    let backend = super::run::Backend::default();
    let code = run_command(&backend);
    #[cfg(feature = "mpi")]
    if let Some(s) = &session {
        s.finish();
    }
    code
}

fn run_command(backend: &super::run::Backend) -> u8 {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            // What `Cli::parse` does (help on stdout and 0, errors on stderr and 2), but
            // returning, so that MPI ranks are stopped too.
            let _ = e.print();
            return u8::try_from(e.exit_code()).unwrap_or(2);
        }
    };
    // The same pool for every subcommand (run, sbc, compare, ...), built before any of them.
    match super::pool_threads(cli.threads, std::env::var("RAYON_NUM_THREADS").ok().as_deref()) {
        Err(e) => {
            super::eprint_line(&format!("error: {e}"));
            return 2;
        }
        Ok(None) => {}
        Ok(Some((n, warning))) => {
            if let Some(w) = warning {
                super::eprint_line(&w);
            }
            if let Err(e) = rayon::ThreadPoolBuilder::new().num_threads(n).build_global() {
                super::eprint_line(&format!("error: {n} threads: cannot start the thread pool: {e}"));
                return 1;
            }
        }
    }
    let result = match cli.command {
        Command::Run(a) => super::run::run(a, backend),
        Command::Compare(a) => super::compare::run(a),
        Command::Simulate(a) => super::simulate::run(a),
        Command::Synth(a) => super::synth::run(a),
        Command::Plot(a) => super::plot::run(a),
        Command::Sbc(a) => super::sbc::run(a),
        Command::Serve(a) => super::serve::run(a),
    };
    match result {
        Ok(()) => 0,
        Err(err) => {
            super::eprint_line(&format!("error: {}", super::error_text(&err)));
            super::exit_code(&err)
        }
    }
}
