//! Per-episode seeds and the action noise drawn from them: stable across Rust versions and
//! independent of `--workers`.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// Stable 64-bit mix (splitmix64 finaliser).
fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The noise seed of one episode: depends on (--seed, task, attempt) only.
pub(crate) fn episode_seed(seed: u64, task: &str, attempt: u64) -> u64 {
    // FNV-1a of the task name: stable across Rust versions, unlike DefaultHasher.
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in task.bytes() {
        h = (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01B3);
    }
    mix(mix(seed) ^ h ^ mix(attempt.wrapping_add(0x4845_4554)))
}

/// Standard normal by Box-Muller (two uniforms per draw: simple and stable across versions).
pub(crate) fn gaussian(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = 1.0 - rng.gen::<f64>(); // (0, 1]
    let u2: f64 = rng.gen::<f64>();
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn seeds_are_stable_and_distinct() {
        // Pinned values: the splitmix64 reference output for state 0, and one episode's seed
        // (from an independent reimplementation). A change here changes every collected
        // episode's noise: datasets would no longer reproduce bit for bit.
        assert_eq!(mix(0), 0xe220_a839_7b1d_cdaf);
        assert_eq!(episode_seed(0, "door-lock-v3", 3), 0x6dc4_a764_afa8_1f9c);
        assert_ne!(
            episode_seed(0, "door-lock-v3", 3),
            episode_seed(0, "door-lock-v3", 4)
        );
        assert_ne!(
            episode_seed(0, "door-lock-v3", 3),
            episode_seed(1, "door-lock-v3", 3)
        );
        assert_ne!(
            episode_seed(0, "door-lock-v3", 3),
            episode_seed(0, "door-unlock-v3", 3)
        );
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let xs: Vec<f64> = (0..20000).map(|_| gaussian(&mut rng)).collect();
        let mean = xs.iter().sum::<f64>() / xs.len() as f64;
        let var = xs.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / xs.len() as f64;
        assert!(
            mean.abs() < 0.03 && (var - 1.0).abs() < 0.05,
            "{mean} {var}"
        );
    }
}
