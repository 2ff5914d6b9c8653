//! The MPI backend (`--features mpi`): `mpirun -n K pisces run CONFIG.toml --out DIR`.
//!
//! Rank 0 runs the command line as usual; every other rank is a worker. For `pisces run`,
//! rank 0 ships the configuration and every file the problem read (data, design matrices)
//! to the workers, which build the same likelihood, and then hands the posterior an
//! [`Evaluator`](pisces_core::Evaluator) that spreads each batch over rank 0's own threads
//! and the workers (dynamic load balancing, [`evaluator`]). The samplers see the same
//! results in the same order as with threads alone, so the output is byte-identical for
//! any K, and a checkpoint resumes under any K. Other subcommands run on rank 0 alone.
//!
//! Messages ([`protocol`]) are postcard-encoded enums; between rank 0 and each worker
//! they strictly alternate (a worker speaks only after rank 0 answered its last message),
//! so no two blocking sends can wait on each other. docs/cluster.md has the story, the
//! measurements and the limits.

mod evaluator;
mod protocol;
mod worker;

pub use evaluator::{Traffic, TrafficReport};
use mpi::Threading;
use mpi::topology::{Communicator, SimpleCommunicator};
use pisces_core::{BuildContext, Problem};
use protocol::{Ready, Shipment, ToWorker};
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Arc;

pub use worker::serve;

/// Environment variables an MPI launcher sets in every rank (Open MPI's mpirun, PMIx,
/// PMI-1/2 as in MPICH's hydra and Slurm's srun); without one, the binary does not start
/// MPI at all and runs on threads.
const LAUNCHER_VARIABLES: &[&str] = &["OMPI_COMM_WORLD_SIZE", "PMIX_RANK", "PMI_RANK", "PMI_SIZE"];

/// This process's part in an MPI job. Dropping it finalises MPI.
pub struct Session {
    _universe: mpi::environment::Universe,
    rank: i32,
    size: i32,
    main_thread: std::thread::ThreadId,
}

impl Session {
    /// Start MPI if an MPI launcher started this process (`None` otherwise). Asks for
    /// `Threading::Funneled`: rayon threads evaluate, only the main thread calls MPI.
    pub fn init() -> Result<Option<Session>, String> {
        if !LAUNCHER_VARIABLES.iter().any(|v| std::env::var_os(v).is_some()) {
            return Ok(None);
        }
        let (universe, threading) =
            mpi::initialize_with_threading(Threading::Funneled).ok_or("MPI was already initialised in this process")?;
        if threading < Threading::Funneled {
            return Err(format!(
                "the MPI library offers thread level {threading:?}; Pisces needs Funneled (rayon threads that do not call MPI)"
            ));
        }
        let world = universe.world();
        Ok(Some(Session {
            rank: world.rank(),
            size: world.size(),
            _universe: universe,
            main_thread: std::thread::current().id(),
        }))
    }

    /// Whether this is rank 0 (the one that runs the command).
    pub fn is_root(&self) -> bool {
        self.rank == 0
    }

    /// Number of ranks.
    pub fn size(&self) -> usize {
        self.size as usize
    }

    /// Rank 0: send `problem` (built from `table` in `ctx`) to every worker, wait until
    /// each has built it, and make the posterior evaluate across the ranks. Returns the
    /// worker ranks' thread counts and the traffic counters of the evaluator. A worker
    /// that cannot build it (a plug-in library missing on its node) is an error naming
    /// the rank and host.
    pub fn attach(
        &self,
        file: &std::path::Path,
        table: &toml::Table,
        ctx: &BuildContext,
        problem: &mut Problem,
    ) -> anyhow::Result<(Vec<usize>, Arc<Traffic>)> {
        let traffic = Arc::new(Traffic::default());
        if self.size < 2 {
            return Ok((vec![], traffic));
        }
        let files: BTreeMap<PathBuf, Vec<u8>> = ctx.files_read();
        let shipment = Shipment {
            protocol: protocol::VERSION,
            file: file.to_path_buf(),
            table: toml::to_string(table).map_err(|e| anyhow::anyhow!("cannot encode the configuration: {e}"))?,
            base_dir: ctx.base_dir.clone(),
            files: files.into_iter().collect(),
            names: problem.posterior.names().to_vec(),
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
                Some(e) => failures.push(format!("MPI rank {from} (host {}): {e}", ready.host)),
            }
        }
        if !failures.is_empty() {
            return Err(anyhow::anyhow!("{}", failures.join("; ")));
        }
        let workers = threads.iter().enumerate().map(|(i, &t)| (i as i32 + 1, t)).collect();
        problem.posterior.set_evaluator(Box::new(evaluator::Ranks::new(workers, self.main_thread, traffic.clone())));
        Ok((threads, traffic))
    }

    /// Rank 0, at the end of every command: tell the workers to exit.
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
/// the job was cancelled), print `message` on standard error before exiting. The
/// checkpoint needs no saving: it is replaced atomically after every step.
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
