//! End-to-end trainer throughput (windows/s, data-loading share) for a config, and the sampler's
//! own rate on the same datasets and batch shape, for the Training section of docs/BENCHMARKS.md.
//! Release build, run from the directory the config's dataset paths are relative to:
//!
//! ```text
//! cargo run --release -p heetr-train --example bench_trainer -- CONFIG STEPS [KEY=VALUE ...]
//! ```
//! Prints one JSON object. Validation, health and intermediate checkpoints are turned off so the
//! number is the training loop's (one checkpoint is still written at the last step).

use std::sync::Arc;
use std::time::Instant;

use heetr_data::sampler::{Loader, SamplerConfig, WindowSampler};
use heetr_data::EpisodeCache;
use heetr_train::{Mode, Observer, Progress, Run, RunRequest};

struct Times(Vec<f64>);
impl Observer for Times {
    fn step(&mut self, p: &Progress) {
        self.0.push(p.windows_per_s);
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    heetr_kernels::retain_freed_memory();
    let args: Vec<String> = std::env::args().skip(1).collect();
    let config = args
        .first()
        .ok_or("usage: bench_trainer CONFIG STEPS [KEY=VALUE ...]")?;
    let steps: usize = args.get(1).map_or(Ok(5), |s| s.parse())?;
    let out = tempdir();
    let mut overrides = vec![
        format!("train.steps={steps}"),
        "train.validate_every=0".into(),
        "train.health_every=0".into(),
        format!("train.checkpoint_every={}", steps.max(1)),
    ];
    overrides.extend(args.iter().skip(2).cloned());
    let run = Run::prepare(&RunRequest {
        mode: Mode::Pretrain,
        config: Some(config.into()),
        overrides,
        init: None,
        out: out.clone(),
        resume: false,
    })?;
    let cfg = run.config().clone();
    let t0 = Instant::now();
    let mut times = Times(Vec::new());
    let s = run.train(&mut times)?;
    let wall = t0.elapsed().as_secs_f64();
    // Steady state: the median step after the first (which pays for lazy init and cold caches).
    let mut steady: Vec<f64> = times.0.iter().skip(1).copied().collect();
    steady.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let median = steady
        .get(steady.len() / 2)
        .copied()
        .unwrap_or(s.windows_per_s);

    // The sampler alone on the same datasets, batch size and window: Loader with the config's
    // threads, warm cache (after one pass), windows/s.
    let model = cfg.model.clone().unwrap();
    let mut sampler_rates = Vec::new();
    for (i, d) in cfg.datasets.iter().enumerate() {
        let ds = heetr_data::Dataset::open(&d.path)?.filter(&d.filter)?;
        let sampler = Arc::new(WindowSampler::new(
            &ds,
            SamplerConfig {
                window: model.window,
                batch_size: cfg.train.batch_size,
                goal: d.goal,
                seed: i as u64,
            },
            Arc::new(EpisodeCache::new(cfg.train.cache_bytes as usize)),
        )?);
        for e in 0..ds.len().min(64) {
            let _ = sampler.cache().get(e, &ds.path_of(e));
        }
        let n = 6u64;
        let mut loader = Loader::new(sampler, 0, cfg.train.loader_threads, cfg.train.prefetch);
        let _ = loader.next_batch()?;
        let t = Instant::now();
        for _ in 0..n {
            let _ = loader.next_batch()?;
        }
        let rate = (n as f64 * cfg.train.batch_size as f64) / t.elapsed().as_secs_f64();
        sampler_rates.push(format!("\"{}\": {rate:.1}", d.display_name()));
    }
    println!(
        "{{\"config\": \"{config}\", \"batch\": {}, \"window\": {}, \"steps\": {steps}, \"windows_per_s_mean\": {:.3}, \"windows_per_s_median_steady\": {median:.3}, \"data_share\": {:.4}, \"wall_s\": {wall:.1}, \"sampler_windows_per_s\": {{{}}}}}",
        cfg.train.batch_size,
        model.window,
        s.windows_per_s,
        s.data_share,
        sampler_rates.join(", ")
    );
    let _ = std::fs::remove_dir_all(&out);
    Ok(())
}

fn tempdir() -> std::path::PathBuf {
    let p = std::env::temp_dir().join(format!("heetr-bench-trainer-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&p);
    p
}
