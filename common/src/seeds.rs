//! Seed derivation: every random stream of a run comes from
//! `(run_seed, tag, generation, index)` by one fixed rule (SPEC §6).
//!
//! # The rule (version-stable: never change it)
//! ```text
//! fnv1a(tag)  = FNV-1a 64 over the tag's UTF-8 bytes
//!               (offset 0xcbf29ce484222325, prime 0x100000001b3)
//! mix(z)      = SplitMix64 output for state z:
//!               z += 0x9e3779b97f4a7c15;
//!               z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9;
//!               z = (z ^ (z >> 27)) * 0x94d049bb133111eb;
//!               z ^ (z >> 31)                        (wrapping arithmetic)
//! derive(run_seed, tag, g, i) =
//!               mix(mix(mix(mix(run_seed) ^ fnv1a(tag)) ^ g) ^ i)
//! ```
//! A generator for a stream is a [`ChaCha8Rng`] whose 32-byte key is the four
//! little-endian words `mix(s), mix(s + 1), mix(s + 2), mix(s + 3)` of the
//! derived seed `s` (see [`rng_from_seed`]); rand's own `seed_from_u64`
//! expansion is not used, so the streams do not depend on rand's version.
//!
//! # Tags
//! | tag | generation | index | stream |
//! |---|---|---|---|
//! | [`TAG_RESERVOIR`] `"reservoir"` | 0 | 0 | the ESN's `W` and `W_in` |
//! | [`TAG_TRAIN`] `"train"` | generation `g` | epoch `k < K` | training maze `(d, d')` and noise seed |
//! | [`TAG_TEST`] `"test"` | monitoring point `m` | epoch `k < 100` | monitoring epochs (SPEC §7) |
//! | [`TAG_FINAL`] `"final"` | 0 | epoch `k < 1000` | the champion's final test |
//! | [`TAG_VICKREY`] `"vickrey"` | generation `g` | 0 | random ranking of ties at `F*_g` |
//! | [`TAG_OPTIMIZER`] `"optimizer"` | restart / 0 | 0 | the optimiser's own draws (CMA-ES samples, NEAT) |
//! | [`TAG_NOISE`] `"noise"` | — | — | not a derived stream: an epoch's noise comes from its own seed (see [`crate::noise`]) |
//!
//! Epoch seeds (the `seed` of an [`crate::epoch::EpochDesc`]) are drawn from
//! the epoch's stream; an epoch's noise generator is [`rng_from_seed`] of it.

use rand_chacha::rand_core::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// The ESN reservoir's stream.
pub const TAG_RESERVOIR: &str = "reservoir";
/// The training epochs of each generation.
pub const TAG_TRAIN: &str = "train";
/// The monitoring ("online success") epochs.
pub const TAG_TEST: &str = "test";
/// The champion's final test epochs.
pub const TAG_FINAL: &str = "final";
/// The Vickrey tie-breaking stream.
pub const TAG_VICKREY: &str = "vickrey";
/// The optimiser's stream.
pub const TAG_OPTIMIZER: &str = "optimizer";
/// Documentation only: epoch noise is seeded by the epoch seed itself.
pub const TAG_NOISE: &str = "noise";

/// FNV-1a, 64-bit, over the bytes of `tag`.
pub fn fnv1a(tag: &str) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in tag.as_bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// One SplitMix64 output for state `z` (increment, then finalise).
pub fn mix(z: u64) -> u64 {
    let mut z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// The seed of stream `(run_seed, tag, generation, index)`; see the module
/// doc for the rule.
pub fn derive(run_seed: u64, tag: &str, generation: u64, index: u64) -> u64 {
    mix(mix(mix(mix(run_seed) ^ fnv1a(tag)) ^ generation) ^ index)
}

/// A ChaCha8 generator keyed by `seed` (key words `mix(seed + j)`, j = 0..4).
pub fn rng_from_seed(seed: u64) -> ChaCha8Rng {
    let mut key = [0u8; 32];
    for (j, chunk) in key.chunks_exact_mut(8).enumerate() {
        chunk.copy_from_slice(&mix(seed.wrapping_add(j as u64)).to_le_bytes());
    }
    ChaCha8Rng::from_seed(key)
}

/// The generator of stream `(run_seed, tag, generation, index)`.
pub fn rng(run_seed: u64, tag: &str, generation: u64, index: u64) -> ChaCha8Rng {
    rng_from_seed(derive(run_seed, tag, generation, index))
}

/// A uniform `f64` in `[0, 1)` from the top 53 bits of one `u64` draw (the
/// documented, version-stable way this crate draws uniforms).
pub fn unit_f64(rng: &mut impl rand::RngCore) -> f64 {
    (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// A uniform `f64` in `[lo, hi)` (`lo` when `lo == hi`): `lo + (hi - lo) u`.
pub fn uniform(rng: &mut impl rand::RngCore, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * unit_f64(rng)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::RngCore;

    #[test]
    fn fnv1a_matches_reference_vectors() {
        // Reference values of FNV-1a 64.
        assert_eq!(fnv1a(""), 0xcbf29ce484222325);
        assert_eq!(fnv1a("a"), 0xaf63dc4c8601ec8c);
        assert_eq!(fnv1a("foobar"), 0x85944171f73967e8);
    }

    #[test]
    fn mix_matches_splitmix64_reference() {
        // SplitMix64 seeded with 0: first output.
        assert_eq!(mix(0), 0xe220a8397b1dcdaf);
    }

    #[test]
    fn derive_is_pinned() {
        // Pinned so that a change of the rule cannot pass unnoticed: runs
        // recorded before it would no longer replay.
        let s = derive(42, TAG_TRAIN, 3, 7);
        assert_eq!(s, derive(42, "train", 3, 7));
        assert_eq!(s, PINNED);
    }
    const PINNED: u64 = 10202372196867846914;

    #[test]
    fn streams_differ_by_every_coordinate() {
        let base = derive(1, "train", 0, 0);
        assert_ne!(base, derive(2, "train", 0, 0));
        assert_ne!(base, derive(1, "test", 0, 0));
        assert_ne!(base, derive(1, "train", 1, 0));
        assert_ne!(base, derive(1, "train", 0, 1));
        // generation and index are not interchangeable
        assert_ne!(derive(1, "train", 1, 0), derive(1, "train", 0, 1));
    }

    #[test]
    fn rng_is_reproducible() {
        let mut a = rng(9, "train", 2, 5);
        let mut b = rng(9, "train", 2, 5);
        let va: Vec<u64> = (0..4).map(|_| a.next_u64()).collect();
        let vb: Vec<u64> = (0..4).map(|_| b.next_u64()).collect();
        assert_eq!(va, vb);
        let mut c = rng(9, "train", 2, 6);
        assert_ne!(va[0], c.next_u64());
    }

    #[test]
    fn uniform_stays_in_range() {
        let mut r = rng(0, "x", 0, 0);
        for _ in 0..10_000 {
            let u = uniform(&mut r, 5.0, 16.0);
            assert!((5.0..16.0).contains(&u));
        }
        assert_eq!(uniform(&mut r, 3.0, 3.0), 3.0);
    }
}
