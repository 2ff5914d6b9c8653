//! The `pisces` command line: parse, dispatch, map errors to exit codes.
//!
//! Exit codes: 0 success, 1 a run that failed at runtime, 2 bad input (config, data,
//! arguments), the message naming the file and field.

use clap::{Parser, Subcommand};
use pisces::cli;
use std::process::ExitCode;

// Link the model crate so its typetag registrations exist.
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
    Run(cli::run::Args),
    /// Compare finished runs by their evidence: Bayes factors, model probabilities.
    Compare(cli::compare::Args),
    /// Run the micro-swimmer model once and write observations, trajectories and pictures.
    Simulate(cli::simulate::Args),
    /// Make a synthetic data set from a model configuration at its nominal parameters.
    Synth(cli::synth::Args),
    /// Corner plot and per-stage diagnostics of a run directory.
    Plot(cli::plot::Args),
}

fn main() -> ExitCode {
    // Die quietly on a closed pipe (`pisces compare ... | head`), as command-line tools do,
    // instead of panicking in `println!`.
    #[cfg(unix)]
    // SAFETY: restoring the default disposition of SIGPIPE before any thread starts.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let cli = Cli::parse();
    if let Some(n) = cli.threads {
        if n == 0 {
            cli::eprint_line("error: --threads: must be at least 1");
            return ExitCode::from(2);
        }
        let (n, warning) = cli::capped_threads(n);
        if let Some(w) = warning {
            cli::eprint_line(&w);
        }
        if let Err(e) = rayon::ThreadPoolBuilder::new().num_threads(n).build_global() {
            cli::eprint_line(&format!("error: --threads {n}: cannot start the thread pool: {e}"));
            return ExitCode::from(1);
        }
    }
    let result = match cli.command {
        Command::Run(a) => cli::run::run(a),
        Command::Compare(a) => cli::compare::run(a),
        Command::Simulate(a) => cli::simulate::run(a),
        Command::Synth(a) => cli::synth::run(a),
        Command::Plot(a) => cli::plot::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            cli::eprint_line(&format!("error: {}", cli::error_text(&err)));
            ExitCode::from(cli::exit_code(&err))
        }
    }
}
