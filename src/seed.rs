//! Seeding: every random thing in navbridge derives its generator from a `u64`
//! seed and a stream label, so that the same seed always gives the same world,
//! the same episode and the same evaluation numbers, whatever the thread count.

use rand_chacha::rand_core::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// SplitMix64 finaliser: a cheap, well-mixed bijection on `u64`.
pub fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Derives an independent sub-seed for `stream` from `seed`.
pub fn derive(seed: u64, stream: u64) -> u64 {
    mix(mix(seed) ^ mix(stream.wrapping_mul(0xD1B5_4A32_D192_ED03)))
}

/// A deterministic generator for `(seed, stream)`.
pub fn rng(seed: u64, stream: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(derive(seed, stream))
}

/// Stream labels, so that two uses of one seed never share a sequence.
pub mod stream {
    /// World generation, one stream per obstacle family (added to this).
    pub const WORLD: u64 = 1 << 32;
    /// Episode drawing (environment, world, start, goal, heading).
    pub const EPISODE: u64 = 2 << 32;
    /// Evaluation: per-episode seeds.
    pub const EVAL: u64 = 3 << 32;
    /// Training: per-episode seeds (disjoint from evaluation by construction).
    pub const TRAIN: u64 = 4 << 32;
    /// Sensor noise and fault injection.
    pub const NOISE: u64 = 5 << 32;
}
