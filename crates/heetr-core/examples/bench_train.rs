//! Benchmark: training-step throughput (windows/s) and per-step Policy latency with and without
//! the frame cache. Release build; prints one JSON object per measurement.
//!
//! ```text
//! cargo run --release -p heetr-core --example bench_train -- train paper 2 5
//! cargo run --release -p heetr-core --example bench_train -- train small 16 10
//! cargo run --release -p heetr-core --example bench_train -- infer paper 30
//! ```
//! Arguments: `train <paper|small> <batch> <steps>` or `infer <paper|small> <steps> [cached|uncached]`
//! (both by default; one alone, for a profile of that mode).
//! One warm-up step is excluded; the median step time is reported.

use std::time::Instant;

use heetr_core::{
    losses, Device, Heetr, LossWeights, ModelConfig, ModelInput, OptimConfig, Optimizer, Policy,
    PolicyOptions,
};
use rand::{Rng, SeedableRng};

fn config(name: &str) -> ModelConfig {
    match name {
        "paper" => ModelConfig::default(),
        "small" => ModelConfig::small(),
        other => panic!("unknown model {other} (paper|small)"),
    }
}

fn random_input(cfg: &ModelConfig, b: usize) -> ModelInput {
    let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let mut i = ModelInput::zeros(cfg, b);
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
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    v[v.len() / 2]
}

fn main() {
    heetr_kernels::retain_freed_memory();
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mode = args.first().map(String::as_str).unwrap_or("train");
    let model = args.get(1).map(String::as_str).unwrap_or("small");
    let cfg = config(model);
    // HEETR_KERNELS=burn: burn's own ops everywhere (the A/B of heetr_kernels).
    heetr_kernels::set_kernels_from_env().unwrap_or_else(|e| panic!("{e}"));
    let kernels = if heetr_kernels::kernels_enabled() {
        "heetr"
    } else {
        "burn"
    };
    match mode {
        "train" => {
            let b: usize = args.get(2).map_or(8, |s| s.parse().unwrap());
            let steps: usize = args.get(3).map_or(5, |s| s.parse().unwrap());
            let dev = Device::flex().autodiff();
            let mut m = Heetr::new(&cfg, &dev).unwrap();
            let input = random_input(&cfg, b);
            let mut opt = Optimizer::new(OptimConfig::default());
            let mut times = Vec::new();
            let (mut tf, mut tb) = (Vec::new(), Vec::new());
            for s in 0..=steps {
                let t0 = Instant::now();
                let out = m.forward(&input, true).unwrap();
                let l = losses(&out, &input, LossWeights::default(), true);
                let _ = l.total.clone().into_data(); // force the forward (lazy backends)
                let t1 = Instant::now();
                let (m2, _) = opt.step(m, l.total);
                m = m2;
                let t2 = Instant::now();
                if s > 0 {
                    times.push((t2 - t0).as_secs_f64());
                    tf.push((t1 - t0).as_secs_f64());
                    tb.push((t2 - t1).as_secs_f64());
                }
            }
            let med = median(times);
            println!(
                "{{\"impl\":\"burn-flex\",\"mode\":\"train\",\"model\":\"{model}\",\"kernels\":\"{kernels}\",\"batch\":{b},\"steps\":{steps},\"s_per_step\":{med:.4},\"windows_per_s\":{:.3},\"fwd_s\":{:.4},\"bwd_opt_s\":{:.4}}}",
                b as f64 / med,
                median(tf),
                median(tb)
            );
        }
        "infer" => {
            let steps: usize = args.get(2).map_or(30, |s| s.parse().unwrap());
            let dev = Device::flex();
            let m = Heetr::new(&cfg, &dev).unwrap();
            let s = cfg.image_size * cfg.image_size * 3;
            let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(1);
            let img: Vec<u8> = (0..s).map(|_| r.gen()).collect();
            let imgs: Vec<&[u8]> = cfg.cameras.iter().map(|_| &img[..]).collect();
            let prop = vec![0.1f32; cfg.proprio_dim];
            let modes: &[bool] = match args.get(3).map(String::as_str) {
                None => &[true, false],
                Some("cached") => &[true],
                Some("uncached") => &[false],
                Some(other) => panic!("unknown cache mode {other} (cached|uncached)"),
            };
            for &cache in modes {
                let mut pol = Policy::new(
                    &m,
                    PolicyOptions {
                        cache_frames: cache,
                        ..Default::default()
                    },
                );
                pol.reset(&imgs).unwrap();
                // Fill the window first: latency is measured at a full window.
                for _ in 0..cfg.window {
                    pol.act(&imgs, Some(&prop)).unwrap();
                }
                let mut times = Vec::new();
                for _ in 0..steps {
                    let t0 = Instant::now();
                    pol.act(&imgs, Some(&prop)).unwrap();
                    times.push(t0.elapsed().as_secs_f64());
                }
                println!(
                    "{{\"impl\":\"burn-flex\",\"mode\":\"infer\",\"model\":\"{model}\",\"kernels\":\"{kernels}\",\"cache\":{cache},\"steps\":{steps},\"ms_per_step\":{:.2}}}",
                    1e3 * median(times)
                );
            }
        }
        other => panic!("unknown mode {other} (train|infer)"),
    }
}
