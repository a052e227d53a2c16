//! The model on a GPU backend against the CPU backend (HEETR's CPU kernels, the default):
//! forward outputs, losses and every parameter's gradient of the same weights on the same batch,
//! and checkpoints saved on one device and loaded on the other. Built only with `--features
//! wgpu` or `vulkan`; the device is `HEETR_TEST_DEVICE` (default `vulkan` when built, else
//! `wgpu`). A device that cannot be opened fails the test: `scripts/test_gpu_backend.sh` installs
//! Mesa's lavapipe (a software Vulkan device) to run it on any machine.
#![cfg(feature = "wgpu")]

mod common;

use burn::module::{Module, ModuleVisitor, Param};
use burn::optim::GradientsParams;
use burn::tensor::{Device, Tensor};
use common::*;

use heetr_core::{losses, EncoderKind, Heetr, LossWeights, NormKind, OptimConfig, Optimizer};

/// Agreement asked of GPU against CPU, relative to the larger of the CPU tensor's largest
/// magnitude and 1e-3 (f32 both; the two sum in different orders, and the CPU's convolutions and
/// norms are HEETR's kernels, the GPU's burn's).
const FORWARD_TOL: f32 = 1e-4;
const LOSS_TOL: f32 = 1e-4;
const GRAD_TOL: f32 = 1e-3;

fn gpu() -> Device {
    let name = std::env::var("HEETR_TEST_DEVICE").unwrap_or_else(|_| {
        (if cfg!(feature = "vulkan") {
            "vulkan"
        } else {
            "wgpu"
        })
        .into()
    });
    let dev = heetr_core::device(&name).unwrap_or_else(|e| panic!("{e}"));
    eprintln!(
        "GPU backend: {name} = {}",
        heetr_core::device::describe(&dev)
    );
    dev
}

/// Largest |a - b| over the larger of max |b| and 1e-3, with both.
fn rel_diff(a: &[f32], b: &[f32]) -> (f32, f32) {
    let scale = b.iter().fold(1e-3f32, |m, x| m.max(x.abs()));
    (max_abs_diff(a, b) / scale, scale)
}

fn assert_close(a: &[f32], b: &[f32], tol: f32, what: &str) -> f32 {
    let (d, scale) = rel_diff(a, b);
    assert!(
        d <= tol,
        "{what}: GPU vs CPU differ by {d:.2e} of {scale:.3e} (tolerance {tol:.0e})"
    );
    d
}

/// Every parameter's gradient as host floats, in the module's visiting order (the same for two
/// copies of one model, whatever their devices and parameter ids).
struct Grads<'a> {
    grads: &'a GradientsParams,
    out: Vec<Option<Vec<f32>>>,
}
impl ModuleVisitor for Grads<'_> {
    fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
        self.out.push(self.grads.get::<D>(p.id).map(to_vec));
    }
}

fn grads(m: &Heetr, g: &GradientsParams) -> Vec<Option<Vec<f32>>> {
    let mut v = Grads {
        grads: g,
        out: Vec::new(),
    };
    m.visit(&mut v);
    v.out
}

struct Step {
    action_pred: Vec<f32>,
    embed_pred: Vec<f32>,
    total: f32,
    action: f32,
    video: f32,
    grads: Vec<Option<Vec<f32>>>,
}

/// One training forward and backward (random crops from seed 9, BatchNorm batch statistics).
fn step(m: &Heetr, input: &heetr_core::ModelInput) -> Step {
    m.seed_crops(9);
    let out = m.forward(input, true).unwrap();
    let w = LossWeights {
        action: 1.0,
        video: Some((1.0, 1)),
    };
    let l = losses(&out, input, w, true);
    let g = GradientsParams::from_grads(l.total.backward(), m);
    Step {
        action_pred: to_vec(out.action_pred),
        embed_pred: to_vec(out.embed_pred),
        total: l.total.into_scalar(),
        action: l.action.into_scalar(),
        video: l.video.unwrap().into_scalar(),
        grads: grads(m, &g),
    }
}

#[test]
fn forward_losses_and_gradients_on_the_gpu_equal_the_cpus() {
    let (cpu, gpu) = (Device::flex().autodiff(), gpu().autodiff());
    let dir = tempfile::tempdir().unwrap();
    for (encoder, norm) in [
        (EncoderKind::Small, NormKind::Group),
        (EncoderKind::Small, NormKind::Batch),
        (EncoderKind::Small, NormKind::None),
        (EncoderKind::Resnet18, NormKind::Batch),
    ] {
        let mut cfg = tiny_config();
        (cfg.encoder, cfg.norm, cfg.norm_groups) = (encoder, norm, 4);
        if encoder == EncoderKind::Resnet18 {
            (cfg.image_size, cfg.crop_size, cfg.cameras) = (36, 32, vec!["front".into()]);
        }
        let what = format!("{encoder:?} {norm:?}");
        cpu.seed(3);
        let m = Heetr::new(&cfg, &cpu).unwrap();
        let ckpt = dir.path().join(format!("{encoder:?}-{norm:?}"));
        m.save(&ckpt).unwrap();
        let g = Heetr::load(&ckpt, &gpu).unwrap();
        let input = random_input(&cfg, 3, 5);
        let (a, b) = (step(&g, &input), step(&m, &input));
        let mut worst = [0f32; 3];
        worst[0] = assert_close(&a.action_pred, &b.action_pred, FORWARD_TOL, &what);
        worst[0] = worst[0].max(assert_close(
            &a.embed_pred,
            &b.embed_pred,
            FORWARD_TOL,
            &format!("{what} embedding prediction"),
        ));
        for (x, y, name) in [
            (a.total, b.total, "total"),
            (a.action, b.action, "action"),
            (a.video, b.video, "video"),
        ] {
            worst[1] = worst[1].max(assert_close(
                &[x],
                &[y],
                LOSS_TOL,
                &format!("{what} {name} loss"),
            ));
        }
        assert_eq!(a.grads.len(), b.grads.len(), "{what}: parameters");
        let with_grad = b.grads.iter().flatten().count();
        assert!(with_grad > 10, "{what}: only {with_grad} gradients");
        for (i, (x, y)) in a.grads.iter().zip(&b.grads).enumerate() {
            match (x, y) {
                (Some(x), Some(y)) => {
                    worst[2] = worst[2].max(assert_close(
                        x,
                        y,
                        GRAD_TOL,
                        &format!("{what} gradient of parameter {i}"),
                    ))
                }
                (None, None) => {}
                _ => panic!("{what}: parameter {i} has a gradient on one device only"),
            }
        }
        eprintln!(
            "{what}: worst relative difference forward {:.1e}, losses {:.1e}, {with_grad} gradients {:.1e}",
            worst[0], worst[1], worst[2]
        );
    }
}

#[test]
fn a_checkpoint_trained_on_the_gpu_loads_on_the_cpu_and_back() {
    let (cpu, gpu) = (Device::flex().autodiff(), gpu().autodiff());
    let mut cfg = tiny_config();
    cfg.norm = NormKind::Batch; // running statistics travel too
    let dir = tempfile::tempdir().unwrap();
    gpu.seed(1);
    let mut m = Heetr::new(&cfg, &gpu).unwrap();
    let mut opt = Optimizer::new(OptimConfig::default());
    for s in 0..3 {
        let input = random_input(&cfg, 2, 20 + s);
        let l = losses(
            &m.forward(&input, true).unwrap(),
            &input,
            LossWeights::default(),
            true,
        );
        (m, _) = opt.step(m, l.total);
    }
    let input = random_input(&cfg, 2, 40);
    let eval = |m: &Heetr| to_vec(m.inference().forward(&input, false).unwrap().action_pred);
    let on_gpu = eval(&m);
    m.save(dir.path().join("gpu")).unwrap();
    opt.save(dir.path().join("gpu")).unwrap();
    let c = Heetr::load(dir.path().join("gpu"), &cpu).unwrap();
    Optimizer::load(dir.path().join("gpu")).unwrap();
    let on_cpu = eval(&c);
    assert_close(&on_cpu, &on_gpu, FORWARD_TOL, "GPU checkpoint on the CPU");
    c.save(dir.path().join("cpu")).unwrap();
    let back = Heetr::load(dir.path().join("cpu"), &gpu).unwrap();
    assert_eq!(eval(&back), on_gpu, "GPU -> CPU -> GPU changed the weights");
}
