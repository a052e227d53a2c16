//! Benchmark: training-step throughput (windows/s) and per-step Policy latency with and without
//! the frame cache, on the CPU (`heetr_core::bench`; `heetr bench` runs the same on any device).
//! Release build; prints one JSON object per measurement.
//!
//! ```text
//! cargo run --release -p heetr-core --example bench_train -- train paper 2 5
//! cargo run --release -p heetr-core --example bench_train -- train small 16 10
//! cargo run --release -p heetr-core --example bench_train -- infer paper 30
//! ```
//! Arguments: `train <paper|small> <batch> <steps>` or `infer <paper|small> <steps> [cached|uncached]`
//! (both by default; one alone, for a profile of that mode).
//! One warm-up step is excluded; the median step time is reported.

use heetr_core::bench::{self, TrainTiming};
use heetr_core::{Device, ModelConfig};

fn config(name: &str) -> ModelConfig {
    match name {
        "paper" => ModelConfig::default(),
        "small" => ModelConfig::small(),
        other => panic!("unknown model {other} (paper|small)"),
    }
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
            let TrainTiming {
                s_per_step,
                windows_per_s,
                fwd_s,
                bwd_opt_s,
            } = bench::train(&cfg, &Device::flex(), b, steps).unwrap();
            println!(
                "{{\"impl\":\"burn-flex\",\"mode\":\"train\",\"model\":\"{model}\",\"kernels\":\"{kernels}\",\"batch\":{b},\"steps\":{steps},\"s_per_step\":{s_per_step:.4},\"windows_per_s\":{windows_per_s:.3},\"fwd_s\":{fwd_s:.4},\"bwd_opt_s\":{bwd_opt_s:.4}}}"
            );
        }
        "infer" => {
            let steps: usize = args.get(2).map_or(30, |s| s.parse().unwrap());
            let modes: &[bool] = match args.get(3).map(String::as_str) {
                None => &[true, false],
                Some("cached") => &[true],
                Some("uncached") => &[false],
                Some(other) => panic!("unknown cache mode {other} (cached|uncached)"),
            };
            for &cache in modes {
                let ms = bench::policy_step_ms(&cfg, &Device::flex(), steps, cache).unwrap();
                println!(
                    "{{\"impl\":\"burn-flex\",\"mode\":\"infer\",\"model\":\"{model}\",\"kernels\":\"{kernels}\",\"cache\":{cache},\"steps\":{steps},\"ms_per_step\":{ms:.2}}}"
                );
            }
        }
        other => panic!("unknown mode {other} (train|infer)"),
    }
}
