//! The model's training step with HEETR's CPU kernels against the same step on burn's ops (its
//! own test binary: the switch is process-wide).

mod common;

use burn::optim::GradientsParams;
use burn::tensor::Device;
use common::*;

use heetr_core::clip::per_param_norms;
use heetr_core::{losses, EncoderKind, Heetr, LossWeights, NormKind};

#[test]
fn a_training_step_on_the_kernels_equals_one_on_burns_ops() {
    let dev = Device::flex().autodiff();
    for (encoder, norm) in [
        (EncoderKind::Small, NormKind::Group),
        (EncoderKind::Small, NormKind::Batch),
        (EncoderKind::Small, NormKind::None),
        (EncoderKind::Resnet18, NormKind::Batch),
        (EncoderKind::Resnet18, NormKind::Group),
    ] {
        let mut cfg = tiny_config();
        (cfg.encoder, cfg.norm, cfg.norm_groups) = (encoder, norm, 4);
        if encoder == EncoderKind::Resnet18 {
            (cfg.image_size, cfg.crop_size, cfg.cameras) = (36, 32, vec!["front".into()]);
        }
        let m = Heetr::new(&cfg, &dev).unwrap();
        let input = random_input(&cfg, 3, 5);
        let step = |on: bool| {
            heetr_kernels::set_kernels(on);
            m.seed_crops(9);
            let out = m.forward(&input, true).unwrap();
            let l = losses(&out, &input, LossWeights::default(), true);
            let loss: f32 = l.total.clone().into_scalar();
            let g = GradientsParams::from_grads(l.total.backward(), &m);
            (loss, per_param_norms(&m, &g))
        };
        let (loss, grads) = step(true);
        let (loss0, grads0) = step(false);
        let what = format!("{encoder:?} {norm:?}");
        assert!(
            (loss - loss0).abs() <= 1e-5 * loss0.abs().max(1.0),
            "{what}: loss {loss} vs {loss0}"
        );
        assert_eq!(
            grads.len(),
            grads0.len(),
            "{what}: parameters with a gradient"
        );
        for (id, g0) in &grads0 {
            let g = grads[id];
            assert!(
                (g - g0).abs() <= 1e-3 * g0.max(1e-3),
                "{what}: grad norm {g} vs {g0}"
            );
        }
    }
    heetr_kernels::set_kernels(true);
}
