//! Training-side tests: overfitting, gradient flow and freezing, clipping, save/load.

mod common;

use burn::module::ParamId;
use burn::optim::GradientsParams;
use burn::tensor::{Device, Tensor, TensorData};
use common::*;
use std::collections::HashMap;

use heetr_core::clip::{clip_global_norm, global_norm, per_param_norms};
use heetr_core::{losses, Group, Heetr, HeetrError, LossWeights, NormKind, OptimConfig, Optimizer};

fn ad() -> Device {
    Device::flex().autodiff()
}

#[test]
fn overfits_one_tiny_batch() {
    let mut cfg = tiny_config();
    cfg.crop_size = cfg.image_size; // no crop jitter: a fixed batch can be memorised exactly
    let dev = ad();
    dev.seed(0);
    let mut m = Heetr::new(&cfg, &dev).unwrap();
    let input = random_input(&cfg, 4, 11);
    let mut opt = Optimizer::new(OptimConfig {
        lr: 3e-3,
        warmup_steps: 1,
        clip_norm: Some(1.0),
        ..Default::default()
    });
    let w = LossWeights {
        action: 1.0,
        video: None,
    };
    let first: f32 = losses(&m.forward(&input, true).unwrap(), &input, w, true)
        .action
        .into_scalar();
    let mut last = first;
    for _ in 0..250 {
        let l = losses(&m.forward(&input, true).unwrap(), &input, w, true);
        last = l.action.clone().into_scalar();
        (m, _) = opt.step(m, l.total);
    }
    assert!(last < 2e-3 && last < first / 50.0, "L_A {first} -> {last}");
}

#[test]
fn a_non_finite_gradient_is_never_applied() {
    let cfg = tiny_config();
    let dev = ad();
    let m = Heetr::new(&cfg, &dev).unwrap();
    let input = random_input(&cfg, 2, 3);
    let before = m.forward(&input, false).unwrap().action_pred.into_data();
    let mut opt = Optimizer::new(OptimConfig::default());
    let l = losses(
        &m.forward(&input, true).unwrap(),
        &input,
        LossWeights::default(),
        true,
    );
    let (m, stats) = opt.step(m, l.total * f32::NAN);
    assert!(!stats.applied && stats.grad_norm.is_nan(), "{stats:?}");
    assert_eq!(opt.steps(), 0);
    let after = m.forward(&input, false).unwrap().action_pred.into_data();
    assert_eq!(before, after, "weights changed after a NaN gradient");
}

fn grads_of(m: &Heetr, stop_grad: bool) -> GradientsParams {
    let cfg = m.config().clone();
    let mut i = random_input(&cfg, 3, 12);
    // Use every placeholder: a padded step, an absent proprio/action/video sample.
    i.valid[0] = false;
    i.presence.proprio[1] = false;
    i.presence.action[1] = false;
    i.presence.video[2] = false;
    let l = losses(
        &m.forward(&i, true).unwrap(),
        &i,
        LossWeights::default(),
        stop_grad,
    );
    GradientsParams::from_grads(l.total.backward(), m)
}

fn grads_map(m: &Heetr, g: &GradientsParams) -> HashMap<ParamId, f64> {
    per_param_norms(m, g)
}

#[test]
fn gradients_reach_trainable_groups_and_never_frozen_ones() {
    let mut cfg = tiny_config();
    cfg.norm = NormKind::Batch;
    let m = Heetr::new(&cfg, &ad()).unwrap();
    // Everything trainable: every parameter of every group gets a gradient.
    let g = grads_map(&m, &grads_of(&m, false));
    for grp in m.all_groups() {
        for id in m.group_param_ids(&grp).unwrap() {
            assert!(g.contains_key(&id), "no gradient for a parameter of {grp}");
        }
    }
    // Freeze one encoder, the heads' neighbours and the lower blocks.
    let frozen = [
        Group::Encoder("front".into()),
        Group::ActionEncoder,
        Group::Transformer,
    ];
    let mut m2 = m.clone();
    for f in &frozen {
        m2 = m2.set_trainable(f, false).unwrap();
    }
    m2 = m2.set_trainable(&Group::TransformerLast(1), true).unwrap();
    let g = grads_map(&m2, &grads_of(&m2, false));
    let last = m2.group_param_ids(&Group::TransformerLast(1)).unwrap();
    for f in &frozen {
        for id in m2.group_param_ids(f).unwrap() {
            assert_eq!(
                g.contains_key(&id),
                last.contains(&id),
                "{f}: frozen parameter got a gradient or last block none"
            );
        }
    }
    for t in [
        Group::Encoder("wrist".into()),
        Group::Heads,
        Group::Placeholders,
        Group::ProprioEncoder,
    ] {
        for id in m2.group_param_ids(&t).unwrap() {
            assert!(g.contains_key(&id), "trainable {t} got no gradient");
        }
    }
    // train_only: just the heads.
    let m3 = m.clone().train_only(&[Group::Heads]).unwrap();
    let g = grads_of(&m3, true);
    assert_eq!(g.len(), m3.group_param_ids(&Group::Heads).unwrap().len());
}

#[test]
fn stop_grad_keeps_the_video_loss_out_of_the_encoder() {
    let cfg = tiny_config();
    let dev = ad();
    dev.seed(0);
    let m = Heetr::new(&cfg, &dev).unwrap();
    let i = random_input(&cfg, 2, 13);
    let w = LossWeights {
        action: 0.0,
        video: Some((1.0, 1)),
    };
    let enc = m.group_param_ids(&Group::Encoder("front".into())).unwrap();
    // The encoder's gradient norms under L_V alone, per parameter. `detach_target` hands
    // `losses` outputs whose target is already cut from the graph: the prediction path only,
    // whatever `losses` does with its flag.
    let encoder_grads = |stop: bool, detach_target: bool| {
        let mut out = m.forward(&i, false).unwrap();
        if detach_target {
            out.embed_target = out.embed_target.detach();
        }
        let l = losses(&out, &i, w, stop);
        let g = per_param_norms(&m, &GradientsParams::from_grads(l.total.backward(), &m));
        enc.iter()
            .map(|id| g.get(id).copied().unwrap_or(0.0))
            .collect::<Vec<f64>>()
    };
    let prediction_only = encoder_grads(false, true);
    let with_stop = encoder_grads(true, false);
    let without_stop = encoder_grads(false, false);
    let total = |g: &[f64]| g.iter().sum::<f64>();
    // The encoder feeds the prediction (through its tokens), so it learns from L_V either way.
    assert!(total(&prediction_only) > 0.0, "{prediction_only:?}");
    // stop_grad = true: exactly the prediction path, the target gets no gradient.
    for (k, (a, b)) in with_stop.iter().zip(&prediction_only).enumerate() {
        assert!(
            (a - b).abs() <= 1e-6 * b.max(1e-12),
            "encoder parameter {k}: {a} with stop-grad, {b} from the prediction path alone"
        );
    }
    // stop_grad = false: the target path adds its own gradient on top.
    let diff: f64 = without_stop
        .iter()
        .zip(&prediction_only)
        .map(|(a, b)| (a - b).abs())
        .sum();
    assert!(
        diff > 1e-3 * total(&prediction_only),
        "without stop-grad the target path must reach the encoder: {without_stop:?} vs {prediction_only:?}"
    );
}

#[test]
fn global_norm_clipping_matches_the_formula() {
    let cfg = tiny_config();
    let m = Heetr::new(&cfg, &ad()).unwrap();
    let mut g = grads_of(&m, true);
    let n0 = global_norm(&m, &g);
    assert!(n0 > 0.0);
    let reported = clip_global_norm(&m, &mut g, n0 / 4.0);
    assert!((reported - n0).abs() < 1e-9);
    let n1 = global_norm(&m, &g);
    assert!((n1 - n0 / 4.0).abs() < 1e-4 * n0, "{n1} vs {}", n0 / 4.0);
    // Below the threshold nothing changes.
    let n2 = clip_global_norm(&m, &mut g, 10.0 * n0);
    assert!((global_norm(&m, &g) - n2).abs() < 1e-9);
}

#[test]
fn warmup_then_constant_lr() {
    // The default schedule's first step: lr / warmup.
    let o = Optimizer::new(OptimConfig::default());
    assert!((o.lr() - 5e-4 / 200.0).abs() < 1e-12);
    // Through the warm-up and past it: lr * (step + 1) / warmup, then lr every step.
    let cfg = tiny_config();
    let dev = ad();
    dev.seed(0);
    let mut m = Heetr::new(&cfg, &dev).unwrap();
    let i = random_input(&cfg, 2, 15);
    let (lr, warmup) = (1e-3, 3);
    let mut opt = Optimizer::new(OptimConfig {
        lr,
        warmup_steps: warmup,
        ..Default::default()
    });
    let mut used = Vec::new();
    for _ in 0..7 {
        let l = losses(
            &m.forward(&i, true).unwrap(),
            &i,
            LossWeights::default(),
            true,
        );
        let stats;
        (m, stats) = opt.step(m, l.total);
        assert!(stats.applied);
        used.push(stats.lr);
    }
    let want = [lr / 3.0, 2.0 * lr / 3.0, lr, lr, lr, lr, lr];
    for (step, (u, w)) in used.iter().zip(want).enumerate() {
        assert!((u - w).abs() < 1e-15, "step {step}: lr {u}, want {w}");
    }
    assert_eq!(opt.steps(), 7);
    assert_eq!(opt.lr(), lr, "the constant phase goes on");
}

#[test]
fn save_then_load_gives_identical_outputs() {
    let mut cfg = tiny_config();
    cfg.norm = NormKind::Batch; // running statistics must round-trip too
    let dev = ad();
    let mut m = Heetr::new(&cfg, &dev).unwrap();
    let i = random_input(&cfg, 2, 14);
    let mut opt = Optimizer::new(OptimConfig::default());
    for _ in 0..2 {
        let l = losses(
            &m.forward(&i, true).unwrap(),
            &i,
            LossWeights::default(),
            true,
        );
        (m, _) = opt.step(m, l.total);
    }
    let dir = tempfile::tempdir().unwrap();
    m.save(dir.path()).unwrap();
    let back = Heetr::load(dir.path(), &Device::flex()).unwrap();
    assert_eq!(back.config(), m.config());
    let a = to_vec(m.inference().forward(&i, false).unwrap().action_pred);
    let b = to_vec(back.forward(&i, false).unwrap().action_pred);
    assert_eq!(max_abs_diff(&a, &b), 0.0);
}

#[test]
fn loading_other_shapes_names_the_tensor_and_both_shapes() {
    let cfg = tiny_config();
    let m = Heetr::new(&cfg, &Device::flex()).unwrap();
    let dir = tempfile::tempdir().unwrap();
    m.save(dir.path()).unwrap();
    let w = dir.path().join(heetr_core::checkpoint::WEIGHTS_FILE);
    let mut other_cfg = cfg.clone();
    other_cfg.action_dim = 5;
    let mut other = Heetr::new(&other_cfg, &Device::flex()).unwrap();
    let err = other.load_weights(&w).unwrap_err();
    match &err {
        HeetrError::ShapeMismatch {
            name,
            expected,
            found,
        } => {
            assert_eq!(name, "action_encoder.weight");
            assert_eq!(
                (expected.clone(), found.clone()),
                (vec![5, 16], vec![2, 16])
            );
        }
        e => panic!("wrong error {e}"),
    }
    let msg = err.to_string();
    assert!(
        msg.contains("action_encoder.weight") && msg.contains("[5, 16]") && msg.contains("[2, 16]"),
        "{msg}"
    );
    // Strict: a model without proprio misses nothing but has unexpected tensors.
    let mut np = cfg.clone();
    np.proprio_dim = 0;
    let mut other = Heetr::new(&np, &Device::flex()).unwrap();
    match other.load_weights(&w).unwrap_err() {
        HeetrError::Mismatch {
            missing,
            unexpected,
        } => {
            assert!(missing.is_empty());
            assert!(
                unexpected.contains(&"proprio_encoder.weight".to_string()),
                "{unexpected:?}"
            );
        }
        e => panic!("wrong error {e}"),
    }
    let _ = Tensor::<1>::from_data(TensorData::new(vec![0.0f32], [1]), &Device::flex());
}

#[test]
fn resumed_optimizer_continues_like_the_original() {
    let cfg = tiny_config();
    let dev = ad();
    let mut m = Heetr::new(&cfg, &dev).unwrap();
    let i = random_input(&cfg, 2, 15);
    let w = LossWeights::default();
    let mut opt = Optimizer::new(OptimConfig {
        warmup_steps: 3,
        ..Default::default()
    });
    for _ in 0..2 {
        let l = losses(&m.forward(&i, false).unwrap(), &i, w, true);
        (m, _) = opt.step(m, l.total);
    }
    let dir = tempfile::tempdir().unwrap();
    m.save(dir.path()).unwrap();
    opt.save(dir.path()).unwrap();
    let mut m2 = Heetr::load(dir.path(), &dev).unwrap();
    let mut opt2 = Optimizer::load(dir.path()).unwrap();
    assert_eq!((opt2.steps(), opt2.lr()), (opt.steps(), opt.lr()));
    for _ in 0..2 {
        let l = losses(&m.forward(&i, false).unwrap(), &i, w, true);
        (m, _) = opt.step(m, l.total);
        let l2 = losses(&m2.forward(&i, false).unwrap(), &i, w, true);
        (m2, _) = opt2.step(m2, l2.total);
    }
    let a = to_vec(m.inference().forward(&i, false).unwrap().action_pred);
    let b = to_vec(m2.inference().forward(&i, false).unwrap().action_pred);
    // Same ids, same moments, same schedule: bit-identical (fresh moments differ by ~1e-4).
    assert_eq!(max_abs_diff(&a, &b), 0.0, "resumed run diverged");
}

/// Dropout masks come from the model's own stream: the same seed gives the same training
/// forward whatever the process-wide RNG did in between, another seed gives another one.
#[test]
fn dropout_masks_follow_the_models_seed_not_the_process_rng() {
    // Crop = image: the crops' own stream is not reseeded between the forwards compared.
    let mut cfg = tiny_config();
    (cfg.crop_size, cfg.dropout, cfg.embedding_dropout) = (cfg.image_size, 0.3, 0.2);
    let dev = ad();
    let m = Heetr::new(&cfg, &dev).unwrap();
    let input = random_input(&cfg, 3, 4);
    let pred = |seed: u64| -> Vec<f32> {
        m.seed_dropout(seed);
        m.forward(&input, true)
            .unwrap()
            .action_pred
            .into_data()
            .try_to_vec()
            .unwrap()
    };
    let a = pred(5);
    // Advance the process-wide RNG (not reseed it: the tests beside this one draw from it too).
    let _ = Tensor::<2>::random([64, 64], burn::tensor::Distribution::Default, &dev);
    assert_eq!(a, pred(5), "the same seed, the same masks");
    let b = pred(6);
    assert_ne!(a, b, "another seed, other masks");
    let plain: Vec<f32> = m
        .forward(&input, false)
        .unwrap()
        .action_pred
        .into_data()
        .try_to_vec()
        .unwrap();
    assert_ne!(a, plain, "training applies dropout");
}
