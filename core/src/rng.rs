//! Deterministic random streams keyed by (seed, stage, chain).
//!
//! Every chain of every stage draws from its own stream, so results do not depend on
//! how work is spread over threads or processes. A stream is a pure function of its
//! key: checkpoints only need the seed and the stage index.
//!
//! # The registry of purposes
//!
//! Chains and stages are numbered from 0; the keys from the top of the range are reserved,
//! one per purpose, here and nowhere else, so that no two purposes share a stream:
//!
//! | key (stage, chain) | purpose |
//! |---|---|
//! | (j, c) | chain c of stage j (TMCMC, Metropolis block j) |
//! | (j, [`STAGE_STREAM`]) | stage j's own draws: TMCMC's prior draws (j = 0) and resampling |
//! | (j, [`CORRECTION_STREAM`]) | the surrogate's exact-correction draws of stage j |
//! | (0, [`BRIDGE_STREAM`]) | bridge sampling's proposal draws |
//! | ([`INIT_STAGE`], c) | Metropolis' initial points (chain c; [`STAGE_STREAM`]: the prior draws) |
//! | (r, 0), (r, 1) | SBC replicate r: its θ and data, and its sampler's seed |
//! | ([`PRIOR_CHECK_STAGE`], 0) | SBC's check that the prior can be sampled |

use rand::SeedableRng;
pub use rand_xoshiro::Xoshiro256PlusPlus as Stream;

/// The chain index reserved for a stage's own (non-chain) draws, e.g. resampling.
pub const STAGE_STREAM: u64 = u64::MAX;
/// The chain index of the surrogate's exact-correction draws within a stage.
pub const CORRECTION_STREAM: u64 = u64::MAX - 1;
/// The chain index of bridge sampling's proposal draws (stage 0); before 2026-12-23 these
/// came from TMCMC's stage-0 stream, so the "independent" estimate shared its numbers.
pub const BRIDGE_STREAM: u64 = u64::MAX - 2;
/// The stage index of Metropolis' initialisation.
pub const INIT_STAGE: u64 = u64::MAX - 1;
/// The stage index of SBC's prior check.
pub const PRIOR_CHECK_STAGE: u64 = u64::MAX;

fn splitmix64(x: &mut u64) -> u64 {
    *x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *x;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The random stream for `(seed, stage, chain)`; independent keys give independent streams.
pub fn stream(seed: u64, stage: u64, chain: u64) -> Stream {
    let mut state = seed;
    let mut mix = splitmix64(&mut state);
    state ^= stage.wrapping_mul(0xD1B5_4A32_D192_ED03);
    mix ^= splitmix64(&mut state);
    state ^= chain.wrapping_mul(0x8CB9_2BA7_2F3D_8DD7);
    mix ^= splitmix64(&mut state).rotate_left(17);
    let mut key = mix;
    let mut bytes = [0u8; 32];
    for chunk in bytes.chunks_exact_mut(8) {
        chunk.copy_from_slice(&splitmix64(&mut key).to_le_bytes());
    }
    Stream::from_seed(bytes)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    #[test]
    fn streams_are_reproducible_and_distinct() {
        let a: Vec<u64> = (0..4).map(|_| 0).scan(stream(7, 1, 2), |r, _| Some(r.next_u64())).collect();
        let b: Vec<u64> = (0..4).map(|_| 0).scan(stream(7, 1, 2), |r, _| Some(r.next_u64())).collect();
        assert_eq!(a, b);
        let mut seen = std::collections::HashSet::new();
        for s in 0..3 {
            for st in 0..3 {
                for c in 0..3 {
                    assert!(seen.insert(stream(s, st, c).next_u64()), "collision at {s},{st},{c}");
                }
            }
        }
    }

    /// Reserved chain indices are distinct, and bridge sampling's proposal stream is not
    /// TMCMC's stage-0 stream (they were one before 2026-12-23).
    #[test]
    fn reserved_streams_are_distinct() {
        let reserved = [STAGE_STREAM, CORRECTION_STREAM, BRIDGE_STREAM];
        for (i, a) in reserved.iter().enumerate() {
            assert!(reserved[i + 1..].iter().all(|b| a != b), "chain index {a} reserved twice");
        }
        assert_ne!(stream(1, 0, BRIDGE_STREAM).next_u64(), stream(1, 0, STAGE_STREAM).next_u64());
    }
}
