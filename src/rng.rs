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

/// 32-bit integer hash (lowbias32 by C. Wellons): the same bits in Rust and
/// in WGSL (`hash_u32` in `shaders/common.wgsl`).
#[inline]
pub fn hash_u32(mut x: u32) -> u32 {
    x ^= x >> 16;
    x = x.wrapping_mul(0x7feb_352d);
    x ^= x >> 15;
    x = x.wrapping_mul(0x846c_a68b);
    x ^= x >> 16;
    x
}

/// Counter-based draw of (seed, a, b) (keep in sync with `hash3` in `shaders/common.wgsl`).
#[inline]
pub fn hash3(seed: u32, a: u32, b: u32) -> u32 {
    hash_u32(seed ^ hash_u32(a ^ hash_u32(b.wrapping_add(0x9e37_79b9))))
}

#[cfg(test)]
mod tests {
    #[test]
    fn hash_u32_known_values() {
        // Reference values of lowbias32.
        assert_eq!(super::hash_u32(0), 0);
        assert_eq!(super::hash_u32(1), 0x6889_90c0);
        assert_ne!(super::hash3(1, 2, 3), super::hash3(1, 3, 2));
    }
}
