//! The MPI backend of Pisces: a posterior's likelihood evaluations spread over the ranks of
//! an MPI job, with the same results in the same order as on threads (docs/cluster.md).
//!
//! Rank 0 runs the program as usual; every other rank is a worker. Rank 0 builds its
//! problem, then [`Session::attach`] ships the workers a *recipe* (bytes the caller made:
//! whatever its builder needs, e.g. a configuration's name and text) with every file the
//! build read through its [`BuildContext`] (data, design matrices), waits until each
//! worker has built the same posterior (same parameter names), and hands the posterior an
//! [`Evaluator`](pisces_core::Evaluator) that shares each batch between rank 0's threads and
//! the workers by dynamic load balancing. Each worker runs [`serve`] with a *problem
//! builder*, the caller's function from the recipe and a context serving the shipped files
//! to a [`Posterior`]. The samplers see the same results in the same order as with threads
//! alone, so the output is byte-identical for any number of ranks, and a checkpoint
//! resumes under any number.
//!
//! The library reads no environment variables: the caller starts MPI ([`Session::init`])
//! only when one of [`LAUNCHER_VARIABLES`] says a launcher started the process.
//!
//! Messages (`protocol.rs`) are postcard-encoded enums; between rank 0 and each worker they
//! strictly alternate (a worker speaks only after rank 0 answered its last message), so no
//! two blocking sends can wait on each other.
//!
//! # Your own binary
//!
//! The `pisces` command line uses this crate behind its `mpi` feature (a binary calling
//! `pisces::cli::main()` gets it with `pisces = { ..., features = ["mpi"] }`). A program
//! that builds its posterior itself gives the workers its own builder:
//!
//! ```no_run
//! use pisces_core::{BuildContext, Posterior};
//! # fn my_posterior(config: &str, ctx: &BuildContext) -> Result<Posterior, String> { unimplemented!() }
//!
//! /// The same on every rank: rank 0 builds from its arguments, a worker from the recipe.
//! fn build(recipe: &[u8], ctx: &BuildContext) -> Result<Posterior, String> {
//!     let config = std::str::from_utf8(recipe).map_err(|e| e.to_string())?;
//!     my_posterior(config, ctx) // read its files through `ctx`, so that they are shipped
//! }
//!
//! fn main() -> Result<(), Box<dyn std::error::Error>> {
//!     let launched = pisces_mpi::LAUNCHER_VARIABLES.iter().any(|v| std::env::var_os(v).is_some());
//!     let session = if launched { Some(pisces_mpi::Session::init()?) } else { None };
//!     if let Some(s) = session.as_ref().filter(|s| !s.is_root()) {
//!         pisces_mpi::serve(s, build); // until rank 0 calls `finish`
//!         return Ok(());
//!     }
//!     let recipe = b"model.toml";
//!     let ctx = BuildContext::new(".");
//!     let mut posterior = build(recipe, &ctx)?;
//!     if let Some(s) = &session {
//!         s.attach(recipe, &ctx, &mut posterior)?;
//!     }
//!     // ... run a sampler on `posterior` ...
//!     if let Some(s) = &session {
//!         s.finish();
//!     }
//!     Ok(())
//! }
//! ```

mod evaluator;
mod protocol;
mod worker;

pub use evaluator::{Traffic, TrafficCounts};
use mpi::Threading;
use mpi::topology::{Communicator, SimpleCommunicator};
use pisces_core::{BuildContext, Posterior};
use protocol::{Ready, Shipment, ToWorker};
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Arc;
pub use worker::serve;

/// Environment variables an MPI launcher sets in every rank (Open MPI's mpirun, PMIx,
/// PMI-1/2 as in MPICH's hydra and Slurm's srun); without one, a binary should not start
/// MPI at all and run on threads.
pub const LAUNCHER_VARIABLES: &[&str] = &["OMPI_COMM_WORLD_SIZE", "PMIX_RANK", "PMI_RANK", "PMI_SIZE"];

/// Why MPI could not be started.
#[derive(Debug, thiserror::Error)]
pub enum InitError {
    #[error("MPI was already initialised in this process")]
    AlreadyInitialised,
    /// The thread level the library offers (its `Debug` name), below `Funneled`.
    #[error("the MPI library offers thread level {0}; Pisces needs Funneled (rayon threads that do not call MPI)")]
    Threading(String),
}

/// A worker that could not build the shipped problem (a plug-in library missing on its
/// node, another binary, other parameters).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("MPI rank {rank} (host {host}): {reason}")]
pub struct WorkerFailure {
    pub rank: i32,
    pub host: String,
    pub reason: String,
}

/// [`Session::attach`] failed: every worker that could not build the problem.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{}", .failures.iter().map(ToString::to_string).collect::<Vec<_>>().join("; "))]
pub struct AttachError {
    pub failures: Vec<WorkerFailure>,
}

/// What [`Session::attach`] set up.
#[derive(Debug)]
pub struct Attached {
    /// Every worker rank's thread count (rank 1 first); empty with one rank.
    pub worker_threads: Vec<usize>,
    /// Rank 0's traffic with the workers, counted by the evaluator as the run goes.
    pub traffic: Arc<Traffic>,
}

/// This process's part in an MPI job. Dropping it finalises MPI.
pub struct Session {
    _universe: mpi::environment::Universe,
    rank: i32,
    size: i32,
    main_thread: std::thread::ThreadId,
}

impl Session {
    /// Start MPI (call it only under a launcher: [`LAUNCHER_VARIABLES`]), from the thread
    /// that will make every MPI call. Asks for `Threading::Funneled`: rayon threads
    /// evaluate, only this thread calls MPI.
    pub fn init() -> Result<Session, InitError> {
        let (universe, threading) =
            mpi::initialize_with_threading(Threading::Funneled).ok_or(InitError::AlreadyInitialised)?;
        if threading < Threading::Funneled {
            return Err(InitError::Threading(format!("{threading:?}")));
        }
        let world = universe.world();
        Ok(Session {
            rank: world.rank(),
            size: world.size(),
            _universe: universe,
            main_thread: std::thread::current().id(),
        })
    }

    /// Whether this is rank 0 (the one that runs the program; the others [`serve`]).
    pub fn is_root(&self) -> bool {
        self.rank == 0
    }

    /// Number of ranks.
    pub fn size(&self) -> usize {
        self.size as usize
    }

    /// Rank 0: send every worker `recipe` and the files `posterior`'s build read through
    /// `ctx`, wait until each has built it with its builder ([`serve`]), and make
    /// `posterior` evaluate across the ranks. With one rank it does nothing. A worker that
    /// cannot build it, or builds other parameters, is an error naming its rank and host.
    pub fn attach(
        &self,
        recipe: &[u8],
        ctx: &BuildContext,
        posterior: &mut Posterior,
    ) -> Result<Attached, AttachError> {
        let traffic = Arc::new(Traffic::default());
        if self.size < 2 {
            return Ok(Attached { worker_threads: vec![], traffic });
        }
        let files: BTreeMap<PathBuf, Vec<u8>> = ctx.files_read();
        let shipment = Shipment {
            protocol: protocol::VERSION,
            recipe: recipe.to_vec(),
            base_dir: ctx.base_dir.clone(),
            files: files.into_iter().collect(),
            names: posterior.names().to_vec(),
        };
        let world = SimpleCommunicator::world();
        let msg = protocol::encode(&ToWorker::Problem(shipment));
        for r in 1..self.size {
            protocol::send(&world.process_at_rank(r), &msg);
        }
        let mut threads = vec![0; self.size as usize - 1];
        let mut failures = vec![];
        for _ in 1..self.size {
            let (ready, from): (Ready, i32) = protocol::receive_ready(&world);
            match ready.error {
                None => threads[from as usize - 1] = ready.threads,
                Some(reason) => failures.push(WorkerFailure { rank: from, host: ready.host, reason }),
            }
        }
        if !failures.is_empty() {
            return Err(AttachError { failures });
        }
        let workers = threads.iter().enumerate().map(|(i, &t)| (i as i32 + 1, t)).collect();
        posterior.set_evaluator(Box::new(evaluator::Ranks::new(workers, self.main_thread, traffic.clone())));
        Ok(Attached { worker_threads: threads, traffic })
    }

    /// Rank 0, at the end of the program (whatever it did): tell the workers to exit. Does
    /// nothing on a worker.
    pub fn finish(&self) {
        if !self.is_root() {
            return;
        }
        let world = SimpleCommunicator::world();
        let msg = protocol::encode(&ToWorker::Stop);
        for r in 1..self.size {
            protocol::send(&world.process_at_rank(r), &msg);
        }
    }
}

/// The message [`explain_termination`] prints, leaked so that a signal handler can read it.
static TERMINATION_MESSAGE: std::sync::atomic::AtomicPtr<u8> = std::sync::atomic::AtomicPtr::new(std::ptr::null_mut());
static TERMINATION_LEN: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);

extern "C" fn on_termination(signal: libc::c_int) {
    let ptr = TERMINATION_MESSAGE.load(std::sync::atomic::Ordering::Acquire);
    let len = TERMINATION_LEN.load(std::sync::atomic::Ordering::Acquire);
    // SAFETY: `write` and `_exit` are async-signal-safe; `ptr` is null or points to `len`
    // leaked bytes that are never freed.
    unsafe {
        if !ptr.is_null() {
            libc::write(2, ptr as *const libc::c_void, len);
        }
        libc::_exit(128 + signal);
    }
}

/// Rank 0: when MPI ends the job (a rank died and the launcher terminates the others, or
/// the job was cancelled), print `message` on standard error before exiting (SIGTERM and
/// SIGINT handlers). A checkpoint replaced atomically after every step needs no saving.
pub fn explain_termination(message: &str) {
    let bytes: &'static mut [u8] = Box::leak(message.as_bytes().to_vec().into_boxed_slice());
    TERMINATION_LEN.store(bytes.len(), std::sync::atomic::Ordering::Release);
    TERMINATION_MESSAGE.store(bytes.as_mut_ptr(), std::sync::atomic::Ordering::Release);
    let handler = on_termination as extern "C" fn(libc::c_int) as libc::sighandler_t;
    // SAFETY: installing a handler that only calls async-signal-safe functions.
    unsafe {
        libc::signal(libc::SIGTERM, handler);
        libc::signal(libc::SIGINT, handler);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `pisces run` prints this after "cannot start the MPI workers: ".
    #[test]
    fn an_attach_error_names_every_failed_rank_and_host() {
        let failure = |rank, host: &str, reason: &str| WorkerFailure { rank, host: host.into(), reason: reason.into() };
        let e = AttachError { failures: vec![failure(1, "n1", "no libfoo.so"), failure(3, "n2", "other parameters")] };
        assert_eq!(e.to_string(), "MPI rank 1 (host n1): no libfoo.so; MPI rank 3 (host n2): other parameters");
    }
}
