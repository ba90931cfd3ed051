//! Seeds for independent random streams: SplitMix64's finaliser over a base
//! seed and two stream numbers. Stable across versions and platforms, unlike
//! std's hasher, so a seed always gives the same data.
/// The seed of stream (`a`, `b`) under base `seed`.
pub fn mix(seed: u64, a: u64, b: u64) -> u64 {
    let mut z =
        seed ^ a.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ b.wrapping_mul(0xC2B2_AE3D_27D4_EB4F);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

#[cfg(test)]
mod tests {
    #[test]
    fn streams_differ_and_repeat() {
        assert_eq!(super::mix(1, 2, 3), super::mix(1, 2, 3));
        assert_ne!(super::mix(1, 2, 3), super::mix(1, 3, 2));
        assert_ne!(super::mix(1, 2, 3), super::mix(2, 2, 3));
    }
}
