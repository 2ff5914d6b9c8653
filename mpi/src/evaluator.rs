//! Rank 0's evaluator: each batch is shared between rank 0's own rayon threads and the
//! workers, by dynamic load balancing over one counter of unassigned points.
//!
//! Rank 0's threads take one point at a time. A worker with c threads is kept at up to 2c
//! points in flight while more points are left than threads in the whole job (so it
//! always has the next point at hand when it reports), and at up to c in a batch's tail
//! (so the last points are not queued behind each other). Results land in their input
//! slot, whoever computed them.

use super::protocol::{self, Backoff, ToRoot, ToWorker};
use mpi::topology::{Communicator, SimpleCommunicator};
use pisces_core::batch::{Done, Evaluator, Outcome, evaluate};
use pisces_core::{Likelihood, Quantity};
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, OnceLock};
use std::time::Instant;

/// What rank 0 spent on the workers, counted as the run goes ([`Traffic::counts`] reads it).
#[derive(Debug, Default)]
pub struct Traffic {
    messages_sent: AtomicU64,
    messages_received: AtomicU64,
    bytes_sent: AtomicU64,
    bytes_received: AtomicU64,
    remote_evaluations: AtomicU64,
    local_evaluations: AtomicU64,
    /// Nanoseconds rank 0's main thread spent encoding, sending, receiving and decoding.
    busy_ns: AtomicU64,
}

/// [`Traffic`] as plain numbers (`pisces run` writes them to `timing.json` as its `mpi`
/// record): rank 0's cost per remote evaluation is `busy_seconds / remote_evaluations`.
#[derive(Debug, Clone, PartialEq)]
pub struct TrafficCounts {
    pub messages_sent: u64,
    pub messages_received: u64,
    pub bytes_sent: u64,
    pub bytes_received: u64,
    pub remote_evaluations: u64,
    pub local_evaluations: u64,
    /// Seconds rank 0's main thread spent encoding, sending, receiving and decoding.
    pub busy_seconds: f64,
    /// `busy_seconds` per remote evaluation, in microseconds (0 without any).
    pub busy_us_per_remote_evaluation: f64,
}

impl Traffic {
    /// The counts so far.
    pub fn counts(&self) -> TrafficCounts {
        let g = |a: &AtomicU64| a.load(Ordering::Relaxed);
        let busy = g(&self.busy_ns) as f64 * 1e-9;
        let remote = g(&self.remote_evaluations);
        TrafficCounts {
            messages_sent: g(&self.messages_sent),
            messages_received: g(&self.messages_received),
            bytes_sent: g(&self.bytes_sent),
            bytes_received: g(&self.bytes_received),
            remote_evaluations: remote,
            local_evaluations: g(&self.local_evaluations),
            busy_seconds: busy,
            busy_us_per_remote_evaluation: if remote > 0 { busy * 1e6 / remote as f64 } else { 0.0 },
        }
    }
    fn add(a: &AtomicU64, v: u64) {
        a.fetch_add(v, Ordering::Relaxed);
    }
}

/// A worker as rank 0 sees it between batches (nothing in flight, owed an answer).
#[derive(Debug, Clone, Copy)]
struct Worker {
    rank: i32,
    threads: usize,
}

/// Evaluates across the MPI ranks (rank 0 only).
#[derive(Debug)]
pub struct Ranks {
    workers: Vec<Worker>,
    /// The thread that initialised MPI: the only one allowed to call it (Funneled).
    main_thread: std::thread::ThreadId,
    traffic: Arc<Traffic>,
}

impl Ranks {
    /// `workers`: (rank, threads) of every other rank.
    pub fn new(workers: Vec<(i32, usize)>, main_thread: std::thread::ThreadId, traffic: Arc<Traffic>) -> Self {
        let workers = workers.into_iter().map(|(rank, threads)| Worker { rank, threads: threads.max(1) }).collect();
        Ranks { workers, main_thread, traffic }
    }
}

/// A worker during a batch.
struct Busy {
    w: Worker,
    in_flight: usize,
    /// It spoke last: rank 0 may (and, if it has work in flight, must) answer.
    owed: bool,
}

impl Evaluator for Ranks {
    fn evaluate_batch(&self, lik: &dyn Likelihood, what: Quantity, points: &[Vec<f64>], done: &Done) -> Vec<Outcome> {
        assert_eq!(
            std::thread::current().id(),
            self.main_thread,
            "the MPI evaluator is called from the thread that initialised MPI"
        );
        let n = points.len();
        let slots: Vec<OnceLock<Outcome>> = (0..n).map(|_| OnceLock::new()).collect();
        let next = AtomicUsize::new(0);
        let local_threads = rayon::current_num_threads();
        let all_threads = local_threads + self.workers.iter().map(|w| w.threads).sum::<usize>();
        let world = SimpleCommunicator::world();
        let mut busy: Vec<Busy> = self.workers.iter().map(|&w| Busy { w, in_flight: 0, owed: true }).collect();

        rayon::in_place_scope(|scope| {
            for _ in 0..local_threads.min(n) {
                scope.spawn(|_| {
                    loop {
                        let i = next.fetch_add(1, Ordering::Relaxed);
                        if i >= n {
                            break;
                        }
                        let o = slots[i].get_or_init(|| evaluate(lik, what, &points[i]));
                        Traffic::add(&self.traffic.local_evaluations, 1);
                        done(i, o);
                    }
                });
            }
            let mut wait = Backoff::default();
            loop {
                let mut active = false;
                for b in busy.iter_mut().filter(|b| b.owed) {
                    let left = n.saturating_sub(next.load(Ordering::Relaxed));
                    let limit = if left > all_threads { 2 * b.w.threads } else { b.w.threads };
                    let want = limit.saturating_sub(b.in_flight).min(left);
                    let start = if want > 0 { next.fetch_add(want, Ordering::Relaxed) } else { n };
                    let tasks: Vec<(u64, Vec<f64>)> =
                        (start..(start + want).min(n)).map(|i| (i as u64, points[i].clone())).collect();
                    if tasks.is_empty() && b.in_flight == 0 {
                        continue; // nothing to give and nothing to hear: it waits for the next batch
                    }
                    b.in_flight += tasks.len();
                    let t = Instant::now();
                    let bytes = protocol::encode(&ToWorker::Tasks { what, tasks });
                    protocol::send(&world.process_at_rank(b.w.rank), &bytes);
                    Traffic::add(&self.traffic.busy_ns, t.elapsed().as_nanos() as u64);
                    Traffic::add(&self.traffic.messages_sent, 1);
                    Traffic::add(&self.traffic.bytes_sent, bytes.len() as u64);
                    b.owed = false;
                    active = true;
                }
                if next.load(Ordering::Relaxed) >= n && busy.iter().all(|b| b.in_flight == 0) {
                    break;
                }
                let t = Instant::now();
                if let Some((bytes, from)) = protocol::try_receive(&world) {
                    Traffic::add(&self.traffic.messages_received, 1);
                    Traffic::add(&self.traffic.bytes_received, bytes.len() as u64);
                    let Some(b) = busy.iter_mut().find(|b| b.w.rank == from) else {
                        panic!("pisces: a message from MPI rank {from}, which is not a worker of this run");
                    };
                    match protocol::decode::<ToRoot>(&bytes, from) {
                        ToRoot::Results(results) => {
                            for (i, o) in results {
                                let slot = slots.get(i as usize).unwrap_or_else(|| {
                                    panic!("pisces: MPI rank {from} sent a result for point {i} of a batch of {n}")
                                });
                                if slot.set(o).is_err() {
                                    panic!("pisces: MPI rank {from} sent point {i} twice");
                                }
                                b.in_flight -= 1;
                                Traffic::add(&self.traffic.remote_evaluations, 1);
                                done(i as usize, slot.get().expect("just set"));
                            }
                        }
                        ToRoot::Ready(..) => panic!("pisces: MPI rank {from} sent `ready` during a batch"),
                    }
                    b.owed = true;
                    active = true;
                    Traffic::add(&self.traffic.busy_ns, t.elapsed().as_nanos() as u64);
                }
                if active { wait.reset() } else { wait.idle() }
            }
        });
        slots.into_iter().map(|s| s.into_inner().expect("every point of the batch was evaluated")).collect()
    }
}
