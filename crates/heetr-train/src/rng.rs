//! Every random choice of a run is a pure function of (seed, step), so a resumed run needs no
//! saved RNG state: the p_D draw, each step's crop and dropout seeds, the samplers' batch indices.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// SplitMix64 of `seed` and `salt`: decorrelated 64-bit seeds from one user seed.
pub fn mix(seed: u64, salt: u64) -> u64 {
    let mut z = seed ^ salt.wrapping_mul(0x9e37_79b9_7f4a_7c15);
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// The p_D mixture: which dataset step `s` draws from.
#[derive(Debug, Clone)]
pub struct Mixture {
    seed: u64,
    cumulative: Vec<f64>,
}

impl Mixture {
    /// `probabilities` must sum to 1 (checked by the config).
    pub fn new(seed: u64, probabilities: &[f64]) -> Self {
        let mut acc = 0.0;
        let cumulative = probabilities
            .iter()
            .map(|p| {
                acc += p;
                acc
            })
            .collect();
        Self {
            seed: mix(seed, 0x6d69_7874),
            cumulative,
        }
    }

    /// The dataset of step `step` (0-based).
    pub fn draw(&self, step: u64) -> usize {
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        rng.set_stream(step);
        let u: f64 = rng.gen();
        let total = *self.cumulative.last().expect("at least one dataset");
        let i = self.cumulative.partition_point(|&c| c <= u * total);
        // Skip zero-probability datasets that share a boundary.
        i.min(self.cumulative.len() - 1)
    }

    /// How many batches each dataset has served before step `step`: the batch index it asks
    /// its sampler for next. O(step), cheap next to one training step.
    pub fn counts_before(&self, step: u64) -> Vec<u64> {
        let mut c = vec![0u64; self.cumulative.len()];
        for s in 0..step {
            c[self.draw(s)] += 1;
        }
        c
    }
}

/// Seed of step `step`'s crops.
pub fn crop_seed(seed: u64, step: u64) -> u64 {
    mix(mix(seed, 0x6372_6f70), step)
}

/// Seed of step `step`'s dropout masks (the device RNG).
pub fn dropout_seed(seed: u64, step: u64) -> u64 {
    mix(mix(seed, 0x6472_6f70), step)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mixture_matches_probabilities_and_is_pure() {
        let m = Mixture::new(3, &[0.3, 0.7]);
        let n = 20_000;
        let c = m.counts_before(n);
        let f = c[0] as f64 / n as f64;
        assert!((f - 0.3).abs() < 0.015, "{f}");
        assert_eq!(m.draw(123), Mixture::new(3, &[0.3, 0.7]).draw(123));
        let z = Mixture::new(3, &[0.0, 1.0, 0.0]);
        assert!((0..1000).all(|s| z.draw(s) == 1));
    }
}
