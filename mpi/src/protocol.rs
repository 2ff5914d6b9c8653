//! The messages between rank 0 and the workers, postcard-encoded (every f64 bit kept),
//! all on one tag, and the polling helpers.
//!
//! Per worker the conversation strictly alternates: rank 0 sends `Problem`, the worker
//! answers `Ready`; from then on rank 0 sends `Tasks` (possibly none, to let the worker
//! speak) or `Stop` only in answer to the worker's last message, and the worker sends
//! `Results` only after rank 0's answer to its previous one.

use mpi::point_to_point::{Destination, MatchedReceiveVec, Source};
use mpi::topology::{Communicator, Process, SimpleCommunicator};
use pisces_core::Quantity;
use pisces_core::batch::Outcome;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use std::time::Duration;

/// Bumped whenever a message changes; ranks must run the same binary. 2: the problem
/// travels as the caller's recipe (was: configuration file and TOML).
pub const VERSION: u32 = 2;
const TAG: i32 = 77;

/// The problem as rank 0 built it.
#[derive(Debug, Serialize, Deserialize)]
pub struct Shipment {
    pub protocol: u32,
    /// What the workers' builder is given besides the files (the caller's bytes: for
    /// `pisces run`, the configuration's name and its text after `--set` overrides).
    pub recipe: Vec<u8>,
    /// Where relative paths resolve (rank 0's directory; on a worker only a key for `files`).
    pub base_dir: PathBuf,
    /// Every file the build read, by resolved path.
    pub files: Vec<(PathBuf, Vec<u8>)>,
    /// Parameter names rank 0 got, to check the worker built the same problem.
    pub names: Vec<String>,
}

/// A worker's answer to a `Problem`.
#[derive(Debug, Serialize, Deserialize)]
pub struct Ready {
    pub threads: usize,
    pub host: String,
    /// Why the problem could not be built here.
    pub error: Option<String>,
}

#[derive(Debug, Serialize, Deserialize)]
pub enum ToWorker {
    Problem(Shipment),
    /// Evaluate `what` at each (index, point).
    Tasks {
        what: Quantity,
        tasks: Vec<(u64, Vec<f64>)>,
    },
    Stop,
}

#[derive(Debug, Serialize, Deserialize)]
pub enum ToRoot {
    /// The answer to a `Problem`, with the protocol version.
    Ready(u32, Ready),
    /// Finished (index, outcome) pairs.
    Results(Vec<(u64, Outcome)>),
}

pub fn encode<T: Serialize>(m: &T) -> Vec<u8> {
    postcard::to_stdvec(m).expect("protocol messages serialise")
}

/// Decode a message from `rank`; a message this binary cannot read means the ranks run
/// different binaries, which no run can survive.
pub fn decode<T: for<'de> Deserialize<'de>>(bytes: &[u8], rank: i32) -> T {
    postcard::from_bytes(bytes).unwrap_or_else(|e| {
        panic!(
            "pisces: MPI rank {rank} sent a message this binary cannot read ({e}); every rank must run the same pisces binary"
        )
    })
}

pub fn send(to: &Process<'_>, bytes: &[u8]) {
    to.send_with_tag(bytes, TAG);
}

/// A message from any rank, if one is waiting: (bytes, sender).
pub fn try_receive(world: &SimpleCommunicator) -> Option<(Vec<u8>, i32)> {
    let probe = world.any_process().immediate_matched_probe_with_tag(TAG)?;
    let (bytes, status) = probe.matched_receive_vec::<u8>();
    Some((bytes, status.source_rank()))
}

/// Wait for the next `Ready` (rank 0, after sending the problem).
pub fn receive_ready(world: &SimpleCommunicator) -> (Ready, i32) {
    let mut wait = Backoff::default();
    loop {
        if let Some((bytes, from)) = try_receive(world) {
            return match decode::<ToRoot>(&bytes, from) {
                ToRoot::Ready(v, r) if v == VERSION => (r, from),
                ToRoot::Ready(v, r) => (
                    Ready {
                        error: Some(format!(
                            "runs another pisces binary (protocol {v}, this one {VERSION}); every rank must run the same binary"
                        )),
                        ..r
                    },
                    from,
                ),
                ToRoot::Results(_) => panic!("pisces: MPI rank {from} sent results before it was given work"),
            };
        }
        wait.idle();
    }
}

/// Polling without burning a core: a few yields, then sleeps doubling from 20 µs to 250 µs.
#[derive(Default)]
pub struct Backoff(u32);

impl Backoff {
    pub fn reset(&mut self) {
        self.0 = 0;
    }
    /// How long the next idle wait is.
    pub fn next(&mut self) -> Option<Duration> {
        self.0 += 1;
        match self.0 {
            0..=20 => None,
            k => Some(Duration::from_micros((20u64 << (k - 21).min(4)).min(250))),
        }
    }
    /// Wait a little (nothing happened).
    pub fn idle(&mut self) {
        match self.next() {
            None => std::thread::yield_now(),
            Some(d) => std::thread::sleep(d),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A message crosses with every bit of its numbers, and a shipment keeps the caller's
    /// recipe and files byte for byte.
    #[test]
    fn messages_round_trip() {
        let tasks =
            ToWorker::Tasks { what: Quantity::LnLikelihood, tasks: vec![(3, vec![0.1, -0.0, f64::MIN_POSITIVE])] };
        match decode::<ToWorker>(&encode(&tasks), 0) {
            ToWorker::Tasks { what: Quantity::LnLikelihood, tasks: t } => {
                assert_eq!(t.len(), 1);
                assert_eq!(t[0].0, 3);
                let bits: Vec<u64> = t[0].1.iter().map(|x| x.to_bits()).collect();
                assert_eq!(bits, [0.1f64.to_bits(), (-0.0f64).to_bits(), f64::MIN_POSITIVE.to_bits()]);
            }
            other => panic!("{other:?}"),
        }
        let shipment = Shipment {
            protocol: VERSION,
            recipe: vec![0, 255, 7],
            base_dir: "/data/run".into(),
            files: vec![("/data/run/d.csv".into(), b"x,y\n1,2\n".to_vec())],
            names: vec!["a".into(), "b".into()],
        };
        match decode::<ToWorker>(&encode(&ToWorker::Problem(shipment)), 0) {
            ToWorker::Problem(s) => {
                assert_eq!((s.protocol, s.recipe.as_slice()), (VERSION, &[0u8, 255, 7][..]));
                assert_eq!(s.files, [(PathBuf::from("/data/run/d.csv"), b"x,y\n1,2\n".to_vec())]);
                assert_eq!(s.names, ["a", "b"]);
            }
            other => panic!("{other:?}"),
        }
    }

    /// Bytes another binary sent are refused with the sender named, not misread.
    #[test]
    #[should_panic(expected = "MPI rank 4 sent a message this binary cannot read")]
    fn a_message_from_another_binary_is_refused() {
        decode::<ToRoot>(&[9, 9, 9], 4);
    }

    /// 20 yields, then sleeps of 20, 40, 80, 160 µs and 250 µs from then on.
    #[test]
    fn backoff_yields_then_sleeps_longer() {
        let mut b = Backoff::default();
        let waits: Vec<Option<Duration>> = (0..27).map(|_| b.next()).collect();
        assert!(waits[..20].iter().all(Option::is_none));
        let us: Vec<u128> = waits[20..].iter().map(|d| d.unwrap().as_micros()).collect();
        assert_eq!(us, [20, 40, 80, 160, 250, 250, 250]);
        b.reset();
        assert_eq!(b.next(), None);
    }
}
