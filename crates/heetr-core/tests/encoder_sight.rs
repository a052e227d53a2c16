//! The small encoder must see at initialisation: on real Meta-World frames its keypoints are
//! spread over the map (not all at the centre) and two different frames give features that
//! differ by a meaningful fraction of their scale. Without normalisation it failed both (keypoints
//! at ~1e-3 of the [-1, 1] range, moving ~1e-4 between frames).
//!
//! Frames: `data/fixtures/door-lock-corner-3x84x84x3.u8`, three real 84x84 RGB renders of the
//! corner camera (door-lock-v3 train variation 0 at reset, the same after 60 expert steps, train
//! variation 1 at reset), written by the env server's Meta-World suite.

use heetr_core::burn::tensor::{Device, Tensor};
use heetr_core::encoder::{frames_to_tensor, CameraEncoder};
use heetr_core::ModelConfig;

fn frames() -> Vec<u8> {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../data/fixtures/door-lock-corner-3x84x84x3.u8"
    );
    let b = std::fs::read(path).unwrap_or_else(|e| panic!("{path}: {e}"));
    assert_eq!(
        b.len(),
        3 * 84 * 84 * 3,
        "{path}: expected 3 frames of 84x84x3"
    );
    b
}

fn small_84() -> ModelConfig {
    ModelConfig {
        image_size: 84,
        crop_size: 76,
        keypoints: 16,
        feature_dim: 32,
        ..ModelConfig::small()
    }
}

fn rows(t: Tensor<2>) -> Vec<Vec<f32>> {
    let [n, d] = t.dims();
    let v = t.into_data().try_to_vec::<f32>().unwrap();
    (0..n).map(|i| v[i * d..(i + 1) * d].to_vec()).collect()
}

fn norm(v: &[f32]) -> f32 {
    v.iter().map(|x| x * x).sum::<f32>().sqrt()
}

fn diff(a: &[f32], b: &[f32]) -> Vec<f32> {
    a.iter().zip(b).map(|(x, y)| x - y).collect()
}

#[test]
fn small_encoder_sees_real_frames_at_init() {
    let dev = Device::flex();
    let cfg = small_84();
    let bytes = frames();
    let mut spreads = Vec::new();
    let mut rel = Vec::new();
    for seed in 0..3u64 {
        dev.seed(seed);
        let enc = CameraEncoder::new(&cfg, &dev);
        let x = || frames_to_tensor(&bytes, 3, &cfg, None, &dev);
        let kp = rows(enc.keypoints_of(x(), false));
        let f = rows(enc.forward(x(), false));
        // Keypoints: mean distance from the map centre, over keypoints and frames.
        let spread = kp
            .iter()
            .flat_map(|r| r.iter())
            .map(|v| v.abs())
            .sum::<f32>()
            / (kp.len() * kp[0].len()) as f32;
        spreads.push(spread);
        // Features: another variation's frame vs the first, relative to the feature scale.
        rel.push(norm(&diff(&f[0], &f[2])) / norm(&f[0]).max(1e-12));
        // Moving the arm must move the keypoints.
        let moved = norm(&diff(&kp[0], &kp[1])) / (kp[0].len() as f32).sqrt();
        assert!(
            moved > 2e-3,
            "seed {seed}: keypoints move {moved:.2e} (rms) between two frames 60 expert steps apart"
        );
    }
    let spread = spreads.iter().sum::<f32>() / spreads.len() as f32;
    let rel = rel.iter().sum::<f32>() / rel.len() as f32;
    println!("mean |keypoint| {spread:.3e}, relative feature difference {rel:.3e}");
    assert!(
        spread > 0.02,
        "keypoints collapsed to the map centre: mean |kp| {spread:.2e} (range +-1)"
    );
    assert!(
        rel > 0.01,
        "features of two variations differ by {rel:.2e} of their norm"
    );
}
