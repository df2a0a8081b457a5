//! Seeded randomness (SPEC §9): one ChaCha generator per estimate drives point sampling, pair
//! sampling, initial noise and RANSAC draws, so a seed gives the same output on any thread count.

pub use rand_chacha::ChaCha8Rng;
pub use rand_core::{Rng, SeedableRng};

/// Creates the crate's standard seeded generator.
pub fn seeded(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}
