//! Counter-based randomness: a pure function of (seed, counter), so the CPU
//! and GPU draw the same numbers and runs repeat exactly.

/// SplitMix64 finaliser of `seed` and `counter`.
pub fn hash64(seed: u64, counter: u64) -> u64 {
    let mut z = seed ^ counter.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A uniform f64 in [0, 1) from (seed, counter).
pub fn uniform(seed: u64, counter: u64) -> f64 {
    (hash64(seed, counter) >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}
