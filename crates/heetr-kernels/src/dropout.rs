//! Dropout masks from a counter-based hash. burn-flex draws them one scalar at a time from a
//! single process-wide RNG, so a mask depended on whatever else the process drew (another
//! training thread, a test beside it) and cost a serial pass. Here the model owns its stream
//! (seeded per step like the crops), and element `i` of a mask is a pure function of the mask's
//! key and `i`: the same for any thread count, drawn in parallel.

use std::sync::{Arc, Mutex};

use rayon::prelude::*;

/// SplitMix64's output function: a bijective mix of a 64-bit counter.
fn mix(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

const GOLDEN: u64 = 0x9E37_79B9_7F4A_7C15;

/// A model's source of dropout keys: a seed and the number of masks drawn since. Clones share
/// it, so a copy of the model keeps advancing the same stream.
#[derive(Debug, Clone, Default)]
pub struct DropoutRng(Arc<Mutex<(u64, u64)>>);

impl DropoutRng {
    /// Restarts the stream: the masks after this depend on `seed` alone.
    pub fn seed(&self, seed: u64) {
        *self.0.lock().unwrap_or_else(|e| e.into_inner()) = (seed, 0);
    }

    /// The next mask's key.
    pub(crate) fn next_key(&self) -> u64 {
        let mut g = self.0.lock().unwrap_or_else(|e| e.into_inner());
        g.1 += 1;
        mix(mix(g.0 ^ GOLDEN).wrapping_add(g.1.wrapping_mul(GOLDEN)))
    }
}

/// `n` values: `1 / (1 - prob)` where element `i` is kept, 0 where it is dropped. Kept when the
/// top 24 bits of `mix(key + (i + 1) * GOLDEN)` (SplitMix64's `i`-th output) fall below
/// `(1 - prob) * 2^24`.
pub(crate) fn mask(n: usize, prob: f64, key: u64) -> Vec<f32> {
    let keep = ((1.0 - prob) * (1u64 << 24) as f64).round() as u64;
    let scale = (1.0 / (1.0 - prob)) as f32;
    (0..n)
        .into_par_iter()
        .with_min_len(1 << 14)
        .map(|i| {
            let h = mix(key.wrapping_add((i as u64 + 1).wrapping_mul(GOLDEN)));
            if (h >> 40) < keep {
                scale
            } else {
                0.0
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keeps_the_expected_share_scaled() {
        let m = mask(200_000, 0.2, 42);
        let kept = m.iter().filter(|&&v| v > 0.0).count() as f64 / m.len() as f64;
        assert!((kept - 0.8).abs() < 0.005, "kept {kept}");
        assert!(m.iter().all(|&v| v == 0.0 || v == 1.25));
        // Mean 1: the expectation of x * mask is x.
        let mean = m.iter().map(|&v| v as f64).sum::<f64>() / m.len() as f64;
        assert!((mean - 1.0).abs() < 0.01, "mean {mean}");
    }

    #[test]
    fn a_mask_is_a_function_of_its_key_and_the_stream_of_its_seed() {
        let (a, b) = (DropoutRng::default(), DropoutRng::default());
        a.seed(7);
        b.seed(7);
        let ka = [a.next_key(), a.next_key()];
        assert_eq!(ka, [b.next_key(), b.next_key()]);
        assert_ne!(ka[0], ka[1]);
        b.seed(8);
        assert_ne!(b.next_key(), ka[0]);
        assert_eq!(mask(5000, 0.1, ka[0]), mask(5000, 0.1, ka[0]));
        assert_ne!(mask(5000, 0.1, ka[0]), mask(5000, 0.1, ka[1]));
        // Neighbouring elements are not correlated: the kept pairs are ~ (1 - p)^2.
        let m = mask(100_000, 0.5, ka[1]);
        let both = m.windows(2).filter(|w| w[0] > 0.0 && w[1] > 0.0).count() as f64;
        assert!((both / 99_999.0 - 0.25).abs() < 0.01, "{both}");
    }

    #[test]
    fn the_same_for_any_thread_count() {
        let one = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap()
            .install(|| mask(100_003, 0.3, 5));
        assert_eq!(one, mask(100_003, 0.3, 5));
    }
}
