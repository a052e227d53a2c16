//! Shared tiny fixtures: shapes small enough that every test runs in seconds in the dev profile.
#![allow(dead_code)]

use heetr_core::{BatchPresence, EncoderKind, ModelConfig, ModelInput, NormKind};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

pub fn tiny_config() -> ModelConfig {
    ModelConfig {
        cameras: vec!["front".into(), "wrist".into()],
        image_size: 12,
        crop_size: 10,
        encoder: EncoderKind::Small,
        norm: NormKind::None,
        keypoints: 4,
        feature_dim: 8,
        proprio_dim: 3,
        action_dim: 2,
        window: 4,
        width: 16,
        heads: 2,
        layers: 2,
        dropout: 0.0,
        embedding_dropout: 0.0,
        ..ModelConfig::default()
    }
}

pub fn random_input(cfg: &ModelConfig, batch: usize, seed: u64) -> ModelInput {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    let (w, s, nc) = (cfg.window, cfg.image_size, cfg.cameras.len());
    let mut bytes = |n: usize| (0..n).map(|_| r.gen::<u8>()).collect::<Vec<u8>>();
    let goal = (0..nc).map(|_| bytes(batch * s * s * 3)).collect();
    let frames = (0..nc).map(|_| bytes(batch * w * s * s * 3)).collect();
    let mut r = ChaCha8Rng::seed_from_u64(seed + 1000);
    let proprio = (0..batch * w * cfg.proprio_dim)
        .map(|_| r.gen_range(-1.0..1.0))
        .collect();
    let action = (0..batch * w * cfg.action_dim)
        .map(|_| r.gen_range(-0.8..0.8))
        .collect();
    ModelInput::new(
        cfg,
        batch,
        goal,
        frames,
        proprio,
        action,
        BatchPresence::all(batch),
        vec![true; batch * w],
        (0..batch * w).map(|i| (i % w) as u32 + 7).collect(),
    )
    .unwrap()
}

pub fn to_vec<const D: usize>(t: burn::tensor::Tensor<D>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().unwrap()
}

pub fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

/// Values of [B, W, D] at sample `b`, steps `t0..t1`.
pub fn steps(v: &[f32], w: usize, d: usize, b: usize, t0: usize, t1: usize) -> Vec<f32> {
    v[(b * w + t0) * d..(b * w + t1) * d].to_vec()
}
