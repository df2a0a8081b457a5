//! Seeded randomness (CONVENTIONS §9): one ChaCha generator per estimate drives point sampling, pair
//! sampling, initial noise and RANSAC draws, so a seed gives the same output on any thread count.

pub use rand_chacha::ChaCha8Rng;
pub use rand_core::{Rng, SeedableRng};

/// Creates the crate's standard seeded generator.
pub fn seeded(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

/// SplitMix64's finaliser (Vigna).
pub(crate) fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// 64-bit FNV-1a of a string.
pub(crate) fn fnv1a(s: &str) -> u64 {
    s.bytes().fold(0xCBF2_9CE4_8422_2325, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01B3)
    })
}

/// The one seed rule: the seed of one object, from the run's seed and the object's key
/// (scene id in canonical form — digits without leading zeros —, image id, instance index).
/// `estimate`, `batch` and the bindings all derive per-object seeds with it, so the same frame,
/// object and seed give the same pose everywhere. A plain frame is scene `"0"`, image 0, and its
/// masks are instances `0, 1, …` in order.
///
/// ```
/// use unipose9d::object_seed;
/// assert_eq!(object_seed(7, "0", 0, Some(1)), object_seed(7, "0", 0, Some(1)));
/// assert_ne!(object_seed(7, "0", 0, Some(1)), object_seed(7, "0", 0, Some(2)));
/// ```
pub fn object_seed(seed: u64, scene: &str, image: u64, instance: Option<u64>) -> u64 {
    let inst = instance.unwrap_or(u64::MAX);
    mix(seed ^ mix(fnv1a(scene) ^ mix(image ^ mix(inst))))
}
