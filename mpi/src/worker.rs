//! A worker rank: build the problem rank 0 ships with the caller's builder, then evaluate
//! the points it is sent on this rank's rayon threads until told to stop.

use super::Session;
use super::protocol::{self, Backoff, Ready, Shipment, ToRoot, ToWorker, VERSION};
use mpi::topology::{Communicator, SimpleCommunicator};
use pisces_core::batch::{Outcome, evaluate};
use pisces_core::layers::PanicSafe;
use pisces_core::{BuildContext, Posterior};
use std::sync::Arc;
use std::sync::mpsc;

/// Build the shipped problem with `builder` and check it is rank 0's; the error says why not.
fn build<B>(s: Shipment, builder: &mut B) -> Result<Posterior, String>
where
    B: FnMut(&[u8], &BuildContext) -> Result<Posterior, String>,
{
    if s.protocol != VERSION {
        return Err(format!(
            "rank 0 runs another pisces binary (protocol {}, this one {VERSION}); every rank must run the same binary",
            s.protocol
        ));
    }
    let ctx = BuildContext::with_files(s.base_dir, s.files.into_iter().collect());
    let posterior = builder(&s.recipe, &ctx)?;
    if posterior.names() != s.names.as_slice() {
        return Err(format!(
            "built a problem with parameters ({}) where rank 0 has ({})",
            posterior.names().join(", "),
            s.names.join(", ")
        ));
    }
    Ok(posterior)
}

/// The worker loop (every rank but 0), until rank 0's [`Session::finish`]. `builder` makes
/// the posterior from rank 0's recipe ([`Session::attach`]) and a context that serves the
/// files rank 0 read (paths resolved against rank 0's base directory); its error, or
/// parameters other than rank 0's, fail rank 0's `attach` with this rank and host named.
/// A message that breaks the protocol panics (the ranks run different programs).
pub fn serve<B>(_session: &Session, mut builder: B)
where
    B: FnMut(&[u8], &BuildContext) -> Result<Posterior, String>,
{
    let world = SimpleCommunicator::world();
    let root = world.process_at_rank(0);
    let (tx, rx) = mpsc::channel::<(u64, Outcome)>();
    let mut post: Option<Arc<Posterior>> = None;
    // Whether rank 0 answered our last message, so that we may speak.
    let mut may_send = false;
    let mut finished: Vec<(u64, Outcome)> = Vec::new();
    let mut in_flight = 0usize;
    let mut wait = Backoff::default();
    loop {
        let mut active = false;
        if let Some((bytes, from)) = protocol::try_receive(&world) {
            active = true;
            may_send = true;
            match protocol::decode::<ToWorker>(&bytes, from) {
                ToWorker::Problem(s) => {
                    let host = mpi::environment::processor_name().unwrap_or_else(|_| "unknown".into());
                    let threads = rayon::current_num_threads();
                    let error = match build(s, &mut builder) {
                        Ok(p) => {
                            post = Some(Arc::new(p));
                            None
                        }
                        Err(e) => Some(e),
                    };
                    let ready = ToRoot::Ready(VERSION, Ready { threads, host, error });
                    protocol::send(&root, &protocol::encode(&ready));
                    may_send = false;
                }
                ToWorker::Tasks { what, tasks } => {
                    let Some(p) = &post else {
                        panic!("pisces: MPI rank {}: work arrived before the problem", world.rank());
                    };
                    for (i, x) in tasks {
                        in_flight += 1;
                        let (p, tx) = (p.clone(), tx.clone());
                        rayon::spawn(move || {
                            let _ = tx.send((i, evaluate(&PanicSafe::new(p.likelihood()), what, &x)));
                        });
                    }
                }
                ToWorker::Stop => return,
            }
        }
        while let Ok(r) = rx.try_recv() {
            finished.push(r);
            in_flight -= 1;
            active = true;
        }
        if may_send && !finished.is_empty() {
            protocol::send(&root, &protocol::encode(&ToRoot::Results(std::mem::take(&mut finished))));
            may_send = false;
            active = true;
        }
        if active {
            wait.reset();
        } else if let Some(d) = wait.next() {
            // Sleep, but wake for a finished evaluation.
            if in_flight > 0
                && let Ok(r) = rx.recv_timeout(d)
            {
                finished.push(r);
                in_flight -= 1;
                wait.reset();
            } else if in_flight == 0 {
                std::thread::sleep(d);
            }
        } else {
            std::thread::yield_now();
        }
    }
}
