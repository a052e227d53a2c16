//! Behavioural tests of the model: causality, placeholders, positions, masking, caching.

mod common;

use burn::tensor::{Device, Tensor, TensorData};
use common::*;
use heetr_core::{
    losses, Heetr, InputModality, LossWeights, ModelInput, Outputs, Policy, PolicyOptions,
    PositionKind,
};

fn dev() -> Device {
    Device::flex()
}

fn run(m: &Heetr, i: &ModelInput) -> (Vec<f32>, Vec<f32>) {
    let o = m.forward(i, false).unwrap();
    (to_vec(o.action_pred), to_vec(o.embed_pred))
}

#[test]
fn changing_the_future_does_not_change_the_past() {
    let cfg = tiny_config();
    let m = Heetr::new(&cfg, &dev()).unwrap();
    let base = random_input(&cfg, 2, 1);
    let (a0, e0) = run(&m, &base);
    let (w, s, nc) = (cfg.window, cfg.image_size, cfg.cameras.len());
    let fsz = s * s * 3;
    for t in 0..w - 1 {
        let mut i = base.clone();
        for b in 0..2 {
            for u in t + 1..w {
                for c in 0..nc {
                    let r = (b * w + u) * fsz;
                    i.frames[c][r..r + fsz]
                        .iter_mut()
                        .for_each(|x| *x = x.wrapping_add(97));
                }
                for k in 0..cfg.proprio_dim {
                    i.proprio[(b * w + u) * cfg.proprio_dim + k] += 3.0;
                }
            }
            // Actions from step t on, including a_t itself: â_t must not see a_t.
            for u in t..w {
                for k in 0..cfg.action_dim {
                    i.action[(b * w + u) * cfg.action_dim + k] -= 2.0;
                }
            }
        }
        let (a1, e1) = run(&m, &i);
        let (ad, ed) = (cfg.action_dim, cfg.embed_dim());
        for b in 0..2 {
            let d = max_abs_diff(
                &steps(&a0, w, ad, b, 0, t + 1),
                &steps(&a1, w, ad, b, 0, t + 1),
            );
            assert_eq!(d, 0.0, "action at <= {t} changed by the future");
            // The embedding head at step u reads a_u, so it is invariant only before t.
            let d = max_abs_diff(&steps(&e0, w, ed, b, 0, t), &steps(&e1, w, ed, b, 0, t));
            assert_eq!(
                d, 0.0,
                "embedding prediction at < {t} changed by the future"
            );
        }
        // And the future does matter (the test would be vacuous otherwise).
        assert!(max_abs_diff(&a0, &a1) > 1e-6);
    }
}

#[test]
fn absent_modalities_and_padded_steps_have_no_effect() {
    let cfg = tiny_config();
    let m = Heetr::new(&cfg, &dev()).unwrap();
    let mut base = random_input(&cfg, 3, 2);
    base.presence.proprio[0] = false;
    base.presence.action[1] = false;
    base.presence.video[2] = false;
    base.valid[0] = false; // sample 0, step 0 padded
    base.valid[1] = false;
    let (a0, e0) = run(&m, &base);
    let mut i = base.clone();
    let (w, p, a) = (cfg.window, cfg.proprio_dim, cfg.action_dim);
    let fsz = cfg.image_size * cfg.image_size * 3;
    i.proprio[..w * p].iter_mut().for_each(|x| *x = 100.0); // sample 0 proprio
    i.action[w * a..2 * w * a]
        .iter_mut()
        .for_each(|x| *x = -50.0); // sample 1 actions
    for c in 0..cfg.cameras.len() {
        i.frames[c][2 * w * fsz..]
            .iter_mut()
            .for_each(|x| *x = 255 - *x); // sample 2 frames
        i.goal[c][2 * fsz..].iter_mut().for_each(|x| *x = 0);
        i.frames[c][..2 * fsz].iter_mut().for_each(|x| *x = 1); // padded steps of sample 0
    }
    i.action[..2 * a].iter_mut().for_each(|x| *x = 9.0); // padded actions (PLEX pads with -10)
    let (a1, e1) = run(&m, &i);
    assert_eq!(max_abs_diff(&a0, &a1), 0.0);
    assert_eq!(max_abs_diff(&e0, &e1), 0.0);
    // Sanity: a present modality does matter.
    let mut j = base.clone();
    j.proprio[w * p] += 5.0; // sample 1 has proprio
    assert!(max_abs_diff(&a0, &run(&m, &j).0) > 1e-6);
}

#[test]
fn masked_inputs_are_ignored_as_inputs_but_stay_targets() {
    let mut cfg = tiny_config();
    let base = random_input(&cfg, 2, 5);
    let mut i = base.clone();
    i.proprio.iter_mut().for_each(|x| *x += 3.0);
    i.action.iter_mut().for_each(|x| *x = -*x);
    let fed = Heetr::new(&cfg, &dev()).unwrap();
    assert!(max_abs_diff(&run(&fed, &base).0, &run(&fed, &i).0) > 1e-6);
    cfg.masked_inputs = vec![InputModality::Proprio, InputModality::Action];
    let m = Heetr::new(&cfg, &dev()).unwrap();
    let ((a0, e0), (a1, e1)) = (run(&m, &base), run(&m, &i));
    assert_eq!(max_abs_diff(&a0, &a1), 0.0);
    assert_eq!(max_abs_diff(&e0, &e1), 0.0);
    // The action is still the L_A target: new targets, new loss.
    let w = LossWeights {
        action: 1.0,
        video: None,
    };
    let la = |inp: &ModelInput| {
        let o = m.forward(inp, false).unwrap();
        losses(&o, inp, w, false).action.into_scalar::<f32>()
    };
    assert_ne!(la(&base), la(&i));
}

#[test]
fn window_positions_ignore_the_episode_timestep() {
    let cfg = tiny_config();
    let m = Heetr::new(&cfg, &dev()).unwrap();
    let base = random_input(&cfg, 2, 3);
    let mut shifted = base.clone();
    shifted.timesteps.iter_mut().for_each(|t| *t += 113);
    assert_eq!(max_abs_diff(&run(&m, &base).0, &run(&m, &shifted).0), 0.0);
    // The DT ablation does depend on it.
    let mut c2 = cfg.clone();
    c2.position = PositionKind::Timestep;
    let m2 = Heetr::new(&c2, &dev()).unwrap();
    assert!(max_abs_diff(&run(&m2, &base).0, &run(&m2, &shifted).0) > 1e-6);
}

fn outputs(
    b: usize,
    w: usize,
    a: usize,
    e: usize,
    pred: f32,
    emb: impl Fn(usize) -> f32,
) -> Outputs {
    let d = dev();
    let t = |v: Vec<f32>, n: usize| Tensor::<3>::from_data(TensorData::new(v, [b, w, n]), &d);
    Outputs {
        action_pred: t(vec![pred; b * w * a], a),
        embed_pred: t(vec![0.0; b * w * e], e),
        embed_target: t((0..b * w * e).map(|i| emb(i / e)).collect(), e),
    }
}

#[test]
fn losses_count_only_present_real_steps() {
    let cfg = tiny_config();
    let (b, w, a, e) = (2, cfg.window, cfg.action_dim, cfg.embed_dim());
    let mut i = random_input(&cfg, b, 4);
    i.action.iter_mut().for_each(|x| *x = 1.0);
    i.valid[0] = false; // sample 0 step 0 padded
    i.presence.action[1] = false; // sample 1 has no actions
    i.presence.video[1] = false;
    // Garbage where nothing should count.
    i.action[..a].iter_mut().for_each(|x| *x = -10.0);
    i.action[w * a..].iter_mut().for_each(|x| *x = 77.0);
    // Target embedding of row r = b*w + t is t+1 (squared error (t+1)^2 against a zero prediction).
    let out = outputs(b, w, a, e, 0.0, |r| (r % w) as f32 + 1.0);
    let l = losses(
        &out,
        &i,
        LossWeights {
            action: 2.0,
            video: Some((0.5, 1)),
        },
        true,
    );
    assert_eq!(l.action_steps, w - 1);
    let la: f32 = l.action.into_scalar();
    assert!((la - 1.0).abs() < 1e-6, "L_A = {la}");
    // L_V^(1): sample 0 only, pairs (t, t+1) with t >= 1 real: t = 1, 2 -> targets at 2, 3.
    assert_eq!(l.video_steps, w - 2);
    let lv: f32 = l.video.unwrap().into_scalar();
    let want = ((3.0f32).powi(2) + (4.0f32).powi(2)) / 2.0;
    assert!((lv - want).abs() < 1e-4, "L_V = {lv}, want {want}");
    let tot: f32 = l.total.into_scalar();
    assert!((tot - (2.0 * 1.0 + 0.5 * want)).abs() < 1e-4);
    // No counted step: zero, not NaN.
    i.presence.action[0] = false;
    let l = losses(
        &out,
        &i,
        LossWeights {
            action: 1.0,
            video: None,
        },
        true,
    );
    assert_eq!((l.action_steps, l.action.into_scalar::<f32>()), (0, 0.0));
}

/// Full-window forward of the window ending at step `t` of one episode, left-padded.
fn window_at(
    cfg: &heetr_core::ModelConfig,
    ep: &ModelInput,
    t: usize,
    actions: &[Vec<f32>],
) -> ModelInput {
    let (w, s, p, a) = (cfg.window, cfg.image_size, cfg.proprio_dim, cfg.action_dim);
    let fsz = s * s * 3;
    let n = (t + 1).min(w);
    let start = t + 1 - n;
    let pad = w - n;
    let mut i = ModelInput::zeros(cfg, 1);
    i.goal = ep.goal.clone();
    for u in 0..n {
        let src = start + u;
        for c in 0..cfg.cameras.len() {
            i.frames[c][(pad + u) * fsz..(pad + u + 1) * fsz]
                .copy_from_slice(&ep.frames[c][src * fsz..(src + 1) * fsz]);
        }
        i.proprio[(pad + u) * p..(pad + u + 1) * p]
            .copy_from_slice(&ep.proprio[src * p..(src + 1) * p]);
        i.action[(pad + u) * a..(pad + u + 1) * a].copy_from_slice(&actions[src]);
        i.timesteps[pad + u] = src as u32;
    }
    for u in 0..pad {
        i.valid[u] = false;
    }
    i
}

#[test]
fn cached_policy_equals_the_full_forward_pass() {
    let mut cfg = tiny_config();
    cfg.position = PositionKind::Window;
    let m = Heetr::new(&cfg, &dev()).unwrap();
    // An "episode" of T = W + 3 steps, stored as a batch-1 input with window T.
    let t_len = cfg.window + 3;
    let mut ecfg = cfg.clone();
    ecfg.window = t_len;
    let ep = random_input(&ecfg, 1, 5);
    let fsz = cfg.image_size * cfg.image_size * 3;
    for use_actions in [false, true] {
        for cache in [true, false] {
            let opts = PolicyOptions {
                use_proprio: true,
                use_actions,
                cache_frames: cache,
            };
            let mut pol = Policy::new(&m, opts);
            let goal: Vec<&[u8]> = ep.goal.iter().map(|g| &g[..]).collect();
            pol.reset(&goal).unwrap();
            let mut acts: Vec<Vec<f32>> = Vec::new();
            for t in 0..t_len {
                let fr: Vec<&[u8]> = ep
                    .frames
                    .iter()
                    .map(|f| &f[t * fsz..(t + 1) * fsz])
                    .collect();
                let pr = &ep.proprio[t * cfg.proprio_dim..(t + 1) * cfg.proprio_dim];
                let got = pol.act(&fr, Some(pr)).unwrap();
                acts.push(got.clone());
                let mut wi = window_at(&cfg, &ep, t, &acts);
                wi.presence.action[0] = use_actions;
                let full = to_vec(m.inference().forward(&wi, false).unwrap().action_pred);
                let want = &full[(cfg.window - 1) * cfg.action_dim..];
                let d = max_abs_diff(&got, want);
                assert!(
                    d < 1e-5,
                    "step {t} cache={cache} actions={use_actions}: diff {d}"
                );
            }
        }
    }
}

#[test]
fn bad_inputs_are_errors_not_panics() {
    let cfg = tiny_config();
    let m = Heetr::new(&cfg, &dev()).unwrap();
    let mut i = random_input(&cfg, 2, 6);
    i.proprio.pop();
    let e = m.forward(&i, false).unwrap_err().to_string();
    assert!(e.contains("proprio"), "{e}");
    let mut pol = Policy::new(&m, PolicyOptions::default());
    assert!(pol.act(&[&[0u8; 3], &[0u8; 3]], None).is_err());
    let mut bad = cfg.clone();
    bad.heads = 3;
    assert!(Heetr::new(&bad, &dev()).is_err());
}

#[test]
fn paper_sized_model_runs_with_batchnorm_and_groupnorm() {
    // The real ResNet-18 trunk on 76x76 crops (512x3x3 maps), a short window to stay fast.
    for norm in [heetr_core::NormKind::Batch, heetr_core::NormKind::Group] {
        let cfg = heetr_core::ModelConfig {
            window: 2,
            layers: 1,
            norm,
            ..heetr_core::ModelConfig::default()
        };
        let m = Heetr::new(&cfg, &Device::flex().autodiff()).unwrap();
        let i = random_input(&cfg, 2, 9);
        let o = m.forward(&i, true).unwrap();
        assert_eq!(o.action_pred.dims(), [2, 2, cfg.action_dim]);
        assert_eq!(o.embed_pred.dims(), [2, 2, 64]);
        let l = losses(&o, &i, LossWeights::default(), true);
        let v: f32 = l.total.into_scalar();
        assert!(v.is_finite());
    }
}
