//! Seeds for every evaluation, derived from (run seed, generation, index) so that results do not
//! depend on which thread evaluates what.

/// SplitMix64 finaliser: a well-mixed 64-bit hash step.
pub fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The seed of evaluation `index` in generation `generation` of a run seeded `run_seed`.
pub fn evaluation_seed(run_seed: u64, generation: u64, index: u64) -> u64 {
    mix64(mix64(mix64(run_seed) ^ generation) ^ index.wrapping_mul(0xD1B5_4A32_D192_ED03))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeds_differ_across_generations_and_indices() {
        let mut seen = std::collections::HashSet::new();
        for g in 0..50 {
            for i in 0..50 {
                assert!(seen.insert(evaluation_seed(7, g, i)));
            }
        }
        assert_ne!(evaluation_seed(1, 0, 0), evaluation_seed(2, 0, 0));
    }
}
