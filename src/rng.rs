//! Seeded randomness (`docs/CONVENTIONS.md` §9): one ChaCha generator per estimate drives point
//! sampling, pair sampling, initial noise and RANSAC draws, so a seed gives the same output on any
//! thread count.
//!
//! The integer draws every stage uses live here, once:
//! - [`below`]: a uniform integer in `[0, n)` by Lemire's multiply-and-reject. With a `w`-bit
//!   draw `x` ([`Word`]), `m = x · n` (2w bits); while `low_w(m) < (2^w − n) mod n`, draw again;
//!   the result is `high_w(m)`. Unbiased for every `n ≥ 1`.
//! - [`ordered_pairs`]: `count` ordered pairs of distinct indices in `[0, n)`, each
//!   `a = below(n)`, `b = below(n − 1)`, `b += (b ≥ a)` — uniform over the `n (n − 1)` pairs.
//!
//! Two word widths are in use, and both are part of the reproducible output: point indices and
//! the network's point pairs draw 64-bit words ([`Word::U64`]); RANSAC hypotheses (and the
//! synthetic solver inputs) draw 32-bit words ([`Word::U32`]). Changing either would change every
//! seeded result, the golden cases' expectations and the measured accuracy of the shipped weights.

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

/// Which generator word a uniform integer is made from (module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Word {
    /// `next_u32`; `n` is clamped to `u32::MAX`.
    U32,
    /// `next_u64`.
    U64,
}

/// A uniform integer in `[0, n)` (Lemire's method, module docs); `n = 0` is treated as 1.
pub fn below<R: Rng + ?Sized>(rng: &mut R, n: usize, word: Word) -> usize {
    let (bits, n) = match word {
        Word::U32 => (32, n.clamp(1, u32::MAX as usize) as u128),
        Word::U64 => (64, n.max(1) as u128),
    };
    let mask = (1u128 << bits) - 1;
    let mut draw = || match word {
        Word::U32 => u128::from(rng.next_u32()),
        Word::U64 => u128::from(rng.next_u64()),
    };
    let mut m = draw() * n;
    if m & mask < n {
        let threshold = ((1u128 << bits) - n) % n;
        while m & mask < threshold {
            m = draw() * n;
        }
    }
    (m >> bits) as usize
}

/// `count` ordered pairs of distinct indices in `[0, n)` (module docs); `n < 2` is treated as 2.
pub fn ordered_pairs<R: Rng + ?Sized>(
    rng: &mut R,
    n: usize,
    count: usize,
    word: Word,
) -> Vec<[usize; 2]> {
    let n = n.max(2);
    (0..count)
        .map(|_| {
            let a = below(rng, n, word);
            let b = below(rng, n - 1, word);
            [a, b + usize::from(b >= a)]
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The reference forms of Lemire's method on each word, written out for the width.
    fn below_u64(rng: &mut ChaCha8Rng, n: u64) -> u64 {
        let mut m = u128::from(rng.next_u64()) * u128::from(n);
        let threshold = n.wrapping_neg() % n;
        while (m as u64) < threshold {
            m = u128::from(rng.next_u64()) * u128::from(n);
        }
        (m >> 64) as u64
    }

    fn below_u32(rng: &mut ChaCha8Rng, n: u32) -> u32 {
        let mut m = u64::from(rng.next_u32()) * u64::from(n);
        let threshold = n.wrapping_neg() % n;
        while (m as u32) < threshold {
            m = u64::from(rng.next_u32()) * u64::from(n);
        }
        (m >> 32) as u32
    }

    #[test]
    fn both_words_match_their_reference_streams() {
        // Sizes include ones with a large rejection zone (just above a power of two).
        for n in [
            1usize,
            2,
            3,
            7,
            1023,
            1024,
            2047,
            (1 << 31) + 1,
            u32::MAX as usize,
        ] {
            let (mut a, mut b) = (seeded(n as u64), seeded(n as u64));
            for _ in 0..200 {
                assert_eq!(
                    below(&mut a, n, Word::U64) as u64,
                    below_u64(&mut b, n as u64)
                );
            }
            let (mut a, mut b) = (seeded(n as u64), seeded(n as u64));
            for _ in 0..200 {
                assert_eq!(
                    below(&mut a, n, Word::U32) as u32,
                    below_u32(&mut b, n as u32)
                );
            }
        }
    }

    #[test]
    fn below_covers_the_range_uniformly() {
        let mut rng = seeded(3);
        for word in [Word::U32, Word::U64] {
            let mut seen = [0usize; 7];
            for _ in 0..70_000 {
                seen[below(&mut rng, 7, word)] += 1;
            }
            assert!(
                seen.iter().all(|&c| (9_000..11_000).contains(&c)),
                "{seen:?}"
            );
        }
    }

    #[test]
    fn pairs_are_distinct_and_cover_both_orders() {
        let mut rng = seeded(5);
        for word in [Word::U32, Word::U64] {
            let p = ordered_pairs(&mut rng, 3, 6000, word);
            assert!(p.iter().all(|[a, b]| a != b && *a < 3 && *b < 3));
            for want in [[0, 1], [1, 0], [0, 2], [2, 0], [1, 2], [2, 1]] {
                let c = p.iter().filter(|x| **x == want).count();
                assert!((800..1200).contains(&c), "{want:?}: {c}");
            }
        }
    }
}
