//! Step times of a model on a device, on random inputs of its shapes: a training step (forward,
//! losses, backward, AdamW) in windows/s, and the [`Policy`]'s per-step latency at a full
//! window, with and without the frame cache. One warm-up step is excluded (on a GPU it compiles
//! the kernels, and with autotune it times the candidates); the median is reported. What
//! `heetr bench` and the `bench_train` example print (docs/BENCHMARKS.md).

use std::time::Instant;

use burn::tensor::Device;
use rand::{Rng, SeedableRng};

use crate::error::{HeetrError, Result};
use crate::{losses, Heetr, LossWeights, ModelConfig, ModelInput, OptimConfig, Optimizer};
use crate::{Policy, PolicyOptions};

/// The median training step.
#[derive(Clone, Copy, Debug)]
pub struct TrainTiming {
    /// Seconds per step (forward through optimiser step, the device synchronised).
    pub s_per_step: f64,
    /// Windows per second: the batch over `s_per_step`.
    pub windows_per_s: f64,
    /// Seconds of the forward and losses (read back to the host).
    pub fwd_s: f64,
    /// Seconds of the backward and the optimiser step.
    pub bwd_opt_s: f64,
}

/// A batch of random images, proprio and actions of `cfg`'s shapes (seeded: the same every call).
pub fn random_input(cfg: &ModelConfig, batch: usize) -> ModelInput {
    let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let mut i = ModelInput::zeros(cfg, batch);
    for buf in i.goal.iter_mut().chain(i.frames.iter_mut()) {
        buf.iter_mut().for_each(|x| *x = r.gen());
    }
    i.proprio
        .iter_mut()
        .for_each(|x| *x = r.gen_range(-1.0..1.0));
    i.action
        .iter_mut()
        .for_each(|x| *x = r.gen_range(-1.0..1.0));
    i
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

fn sync(dev: &Device) -> Result<()> {
    dev.sync()
        .map_err(|e| HeetrError::Device(format!("{dev:?}: {e}")))
}

/// `steps` (at least 1) timed training steps of batch `batch` on `dev` (made autodiff here).
pub fn train(cfg: &ModelConfig, dev: &Device, batch: usize, steps: usize) -> Result<TrainTiming> {
    let dev = dev.clone().autodiff();
    let mut m = Heetr::new(cfg, &dev)?;
    let input = random_input(cfg, batch);
    let mut opt = Optimizer::new(OptimConfig::default());
    let (mut total, mut fwd, mut rest) = (Vec::new(), Vec::new(), Vec::new());
    for s in 0..=steps.max(1) {
        let t0 = Instant::now();
        let out = m.forward(&input, true)?;
        let l = losses(&out, &input, LossWeights::default(), true);
        let _ = l.total.clone().into_data(); // force the forward (lazy backends)
        let t1 = Instant::now();
        (m, _) = opt.step(m, l.total);
        sync(&dev)?;
        let t2 = Instant::now();
        if s > 0 {
            total.push((t2 - t0).as_secs_f64());
            fwd.push((t1 - t0).as_secs_f64());
            rest.push((t2 - t1).as_secs_f64());
        }
    }
    let s_per_step = median(total);
    Ok(TrainTiming {
        s_per_step,
        windows_per_s: batch as f64 / s_per_step,
        fwd_s: median(fwd),
        bwd_opt_s: median(rest),
    })
}

/// Median milliseconds of `steps` (at least 1) [`Policy::act`] calls at a full window on `dev`,
/// with the frame cache or without.
pub fn policy_step_ms(cfg: &ModelConfig, dev: &Device, steps: usize, cache: bool) -> Result<f64> {
    let m = Heetr::new(cfg, dev)?;
    let size = cfg.image_size * cfg.image_size * 3;
    let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let img: Vec<u8> = (0..size).map(|_| r.gen()).collect();
    let imgs: Vec<&[u8]> = cfg.cameras.iter().map(|_| &img[..]).collect();
    let prop = vec![0.1f32; cfg.proprio_dim];
    let mut pol = Policy::new(
        &m,
        PolicyOptions {
            cache_frames: cache,
            ..Default::default()
        },
    );
    pol.reset(&imgs)?;
    // Fill the window first: latency is measured at a full window.
    for _ in 0..cfg.window {
        pol.act(&imgs, Some(&prop))?;
    }
    let mut times = Vec::new();
    for _ in 0..steps.max(1) {
        let t0 = Instant::now();
        pol.act(&imgs, Some(&prop))?; // returns host floats: synchronised
        times.push(t0.elapsed().as_secs_f64());
    }
    Ok(1e3 * median(times))
}
