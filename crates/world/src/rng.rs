//! Counter-based random streams: each (seed, path…) names an independent stream.
//!
//! A sample's randomness depends only on its coordinates (dataset seed, shard, map, task, run),
//! never on which thread or worker draws it, so results are identical for any parallelism.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// The random generator used throughout lodestar.
pub type StreamRng = ChaCha8Rng;

/// SplitMix64's finaliser: a bijective mix of 64 bits.
#[inline]
pub fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The stream for `seed` and a path of indices, e.g. `stream(seed, &[shard, map, task, run])`.
pub fn stream(seed: u64, path: &[u64]) -> StreamRng {
    let mut key = [0u8; 32];
    let mut h = mix64(seed ^ 0x6C6F_6465_7374_6172); // "lodestar"
    for (depth, &p) in path.iter().enumerate() {
        h = mix64(h ^ mix64(p.wrapping_add((depth as u64 + 1) << 56)));
    }
    for (i, chunk) in key.chunks_mut(8).enumerate() {
        chunk.copy_from_slice(&mix64(h.wrapping_add(i as u64)).to_le_bytes());
    }
    ChaCha8Rng::from_seed(key)
}

/// A seed derived from `seed` and a path, for a whole derived dataset (an evaluation set, a
/// retraining cycle): independent of every other path's, unlike `seed + offset`, which collides
/// (seed + 1000·1000 = seed + 1000000) and overflows near `u64::MAX`. 63 bits, so that a config
/// (TOML integers are signed 64-bit) can hold it.
pub fn derive_seed(seed: u64, path: &[u64]) -> u64 {
    use rand::RngCore;
    stream(seed, path).next_u64() >> 1
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    #[test]
    fn streams_differ_by_path_and_repeat_by_seed() {
        let a: u64 = stream(1, &[0, 1]).random();
        let b: u64 = stream(1, &[1, 0]).random();
        let c: u64 = stream(1, &[0, 1]).random();
        let d: u64 = stream(2, &[0, 1]).random();
        assert_ne!(a, b);
        assert_eq!(a, c);
        assert_ne!(a, d);
    }

    #[test]
    fn derived_seeds_do_not_collide_and_take_any_seed() {
        let seeds: std::collections::HashSet<u64> =
            (0..2000).map(|k| derive_seed(7, &[1, k])).chain([derive_seed(7, &[0])]).collect();
        assert_eq!(seeds.len(), 2001);
        assert_ne!(derive_seed(u64::MAX, &[0]), derive_seed(u64::MAX - 1, &[0]));
        assert!(seeds.iter().all(|&s| i64::try_from(s).is_ok()), "a TOML integer holds every one");
    }
}
