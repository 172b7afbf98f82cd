//! Explicit, reproducible randomness. Every random choice in activetouch takes
//! a `u64` seed; independent streams are derived from a parent seed and a
//! path of stream labels, so results never depend on thread count or order.

pub mod streams;

use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::SeedableRng;

/// Mixes `seed` with `stream` (splitmix64 finaliser on both), giving
/// well-separated seeds for `(seed, 0)`, `(seed, 1)`, ….
pub fn derive_seed(seed: u64, stream: u64) -> u64 {
    fn mix(mut z: u64) -> u64 {
        z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    mix(mix(seed) ^ stream.wrapping_mul(0xD6E8_FEB8_6659_FD93))
}

/// Derives a seed from a parent and a path of stream labels.
pub fn derive_seed_path(seed: u64, path: &[u64]) -> u64 {
    path.iter().fold(seed, |s, &p| derive_seed(s, p))
}

/// The project's random generator, seeded explicitly.
pub type Rng = ChaCha8Rng;

/// A generator for `seed`.
pub fn rng(seed: u64) -> Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

/// Shuffles `items` in place with `rng` (Fisher–Yates, from the back: the
/// same draws give the same order on every machine).
pub fn shuffle<T>(items: &mut [T], rng: &mut Rng) {
    use rand::RngExt;
    for i in (1..items.len()).rev() {
        let j = rng.random_range(0..=i);
        items.swap(i, j);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn derived_seeds_differ_and_repeat() {
        assert_eq!(derive_seed(1, 2), derive_seed(1, 2));
        assert_ne!(derive_seed(1, 2), derive_seed(2, 1));
        assert_ne!(derive_seed(0, 0), derive_seed(0, 1));
        assert_eq!(
            derive_seed_path(5, &[1, 2]),
            derive_seed(derive_seed(5, 1), 2)
        );
    }
}
