//! Seeds for independent streams.
//!
//! One 64-bit mixing function, [`splitmix64`], from which every seed in the
//! crate is derived: a base seed mixed with a key (an experiment's code, a
//! trial's index, a bootstrap replicate's number) gives the seed of a stream
//! that shares nothing with the streams of other keys. It lives here, apart
//! from the modules that use it (the calibration's bootstrap, the
//! experiments, the single-joint fits), so that none of them has to import
//! another for it.

/// SplitMix64's output function applied to `x + γ` (Steele, Lea and Flood, 2014):
/// a bijection of u64 whose output bits all depend on all input bits.
pub fn splitmix64(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

#[cfg(test)]
mod tests {
    use super::splitmix64;

    #[test]
    fn splitmix64_matches_the_reference_output() {
        // The first output of SplitMix64 seeded with 0.
        assert_eq!(splitmix64(0), 0xE220_A839_7B1D_CDAF);
    }
}
