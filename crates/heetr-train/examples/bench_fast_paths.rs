//! Step time of the two "encode each frame once" paths against the per-window path, on 10
//! synthetic demos of 85-95 steps (docs/BENCHMARKS.md, "Encoding each frame once"):
//!
//! - `cache`: a fine-tuning step (encoder frozen, transformer `all-but-last-1`, PLEX) on cached
//!   embeddings vs re-encoding every frame;
//! - `dedup`: a training step (everything trains) encoding each distinct frame once vs every
//!   window's frames.
//!
//! ```text
//! cargo run --release -p heetr-train --example bench_fast_paths -- cache|dedup|layout small|paper BATCH STEPS [ROUNDS]
//! ```
//! After one untimed warm-up step per side on the first 4 windows of batch 0, each round runs
//! the per-window step then the fast step (interleaved), on the same batches.
//! Prints one line per measured step and a JSON summary (median step seconds per side).
//!
//! `layout` trains nothing: it prints, as one JSON object, the episode lengths and the frame
//! identities of the same batches (episode, goal episode, step and real-step mask per window),
//! so the PyTorch twin (`benches/pytorch_twin/heetr_twin.py cache|dedup`) runs the same windows.

use std::sync::Arc;
use std::time::Instant;

use heetr_core::{losses, Device, Group, Heetr, LossWeights, ModelConfig, ModelInput, Optimizer};
use heetr_core::{OptimConfig, StepData};
use heetr_data::sampler::{Batch, GoalSource, SamplerConfig, WindowSampler};
use heetr_data::{Dataset, EpisodeCache};
use heetr_train::encode::{encode_distinct, CacheSource, EmbeddingCache, FrameIds, Plan};
use heetr_train::synthetic::{write_dataset, SyntheticSpec};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn input_of(cfg: &ModelConfig, b: Batch) -> ModelInput {
    heetr_train::data::batch_input(b, cfg).expect("batch matches the model")
}

/// Windows of the untimed warm-up step.
const WARMUP: usize = 4;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    v[v.len() / 2]
}

/// Episode lengths and batches `0..n`'s frame identities, as JSON (the `layout` mode).
fn layout(
    ds: &Dataset,
    sampler: &WindowSampler,
    n: usize,
) -> Result<serde_json::Value, Box<dyn std::error::Error>> {
    let lengths: Vec<u64> = ds
        .episodes()
        .iter()
        .map(|e| e.meta.num_steps as u64)
        .collect();
    let mut batches = Vec::new();
    for i in 0..n {
        let b = sampler.batch(i as u64)?;
        batches.push(serde_json::json!({
            "episode": b.episode,
            "goal_episode": b.goal_episode,
            "step": b.timestep,
            "valid": b.valid,
        }));
    }
    Ok(
        serde_json::json!({ "window": sampler.config().window, "lengths": lengths, "batches": batches }),
    )
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    heetr_kernels::retain_freed_memory();
    let a: Vec<String> = std::env::args().skip(1).collect();
    let usage = "usage: bench_fast_paths cache|dedup|layout small|paper BATCH STEPS [ROUNDS]";
    let (what, size) = (a.first().ok_or(usage)?, a.get(1).ok_or(usage)?);
    let batch: usize = a.get(2).ok_or(usage)?.parse()?;
    let steps: usize = a.get(3).ok_or(usage)?.parse()?;
    let rounds: usize = a.get(4).map_or(Ok(1), |s| s.parse())?;
    let cfg = match size.as_str() {
        "paper" => ModelConfig::default(),
        "small" => ModelConfig::small(),
        _ => return Err(usage.into()),
    };
    let dir = std::env::temp_dir().join(format!("heetr-bench-fast-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    write_dataset(
        &dir,
        &SyntheticSpec {
            episodes: 10,
            min_steps: 85,
            max_steps: 95,
            image: cfg.image_size as u32,
            cameras: cfg.cameras.clone(),
            proprio_dim: cfg.proprio_dim,
            action_dim: cfg.action_dim,
            ..Default::default()
        },
    )?;
    let ds = Dataset::open(&dir)?;
    let sc = SamplerConfig {
        window: cfg.window,
        batch_size: batch,
        goal: GoalSource::SameEpisode,
        seed: 1,
    };
    let sampler = WindowSampler::new(&ds, sc, Arc::new(EpisodeCache::new(1 << 30)))?;
    if what == "layout" {
        println!("{}", layout(&ds, &sampler, rounds * steps)?);
        let _ = std::fs::remove_dir_all(&dir);
        return Ok(());
    }
    let dev = Device::flex().autodiff();
    dev.seed(0);
    let mut model = Heetr::new(&cfg, &dev)?;
    let cached = what == "cache";
    if cached {
        for c in &cfg.cameras {
            model = model.set_trainable(&Group::Encoder(c.clone()), false)?;
        }
        model = model
            .set_trainable(&Group::Transformer, false)?
            .set_trainable(&Group::TransformerLast(1), true)?;
    }
    let cache = if cached {
        let src = CacheSource {
            train: (&ds, &sampler),
            validation: None,
            camera_map: &[Some(0)],
        };
        let c = EmbeddingCache::build(&model, &[src], 0, 0, 1 << 30)?;
        println!(
            "cache: {} images, {:.2} MiB, built in {:.1} s",
            c.images,
            c.bytes as f64 / (1 << 20) as f64,
            c.build_s
        );
        Some(c)
    } else {
        None
    };
    let weights = LossWeights::default();
    let (mut slow, mut fast) = (Vec::new(), Vec::new());
    let mut inputs = (0, 0); // encoder inputs of the last batch: per-window, fast
    let mut opt = Optimizer::new(OptimConfig::default());
    // Warm-up, not timed: one step per side on the first WARMUP windows of batch 0 (the same
    // draws: a window's draw does not depend on the batch size), as the PyTorch twin does.
    let warm = WindowSampler::new(
        &ds,
        SamplerConfig {
            window: cfg.window,
            batch_size: batch.min(WARMUP),
            goal: GoalSource::SameEpisode,
            seed: 1,
        },
        sampler.cache().clone(),
    )?;
    for job in std::iter::once(None).chain((0..rounds * steps).map(Some)) {
        let b = match job {
            None => warm.batch(0)?,
            Some(i) => sampler.batch(i as u64)?,
        };
        let (r, s) = job.map_or((0, 0), |i| (i / steps, i % steps));
        let n = b.batch_size;
        let ids = FrameIds::of(&b);
        let input = input_of(&cfg, b);
        let plan = Plan::new(&input, &ids);
        for side in ["per-window", "fast"] {
            let t = Instant::now();
            let mut rng = ChaCha8Rng::seed_from_u64(s as u64);
            let feats = match (side, &cache) {
                ("per-window", _) => model.encode(&input, true),
                (_, Some(c)) => c
                    .features(0, false, &input, &ids, &mut rng, &dev)
                    .expect("video"),
                (_, None) => encode_distinct(&model, &input, &plan, &mut rng, true),
            };
            let out = model.forward_features(&feats, StepData::from(&input), true);
            let l = losses(&out, &input, weights, true);
            let (m, _) = opt.step(model, l.total);
            model = m;
            let secs = t.elapsed().as_secs_f64();
            let encoded = match (side, cached) {
                ("per-window", _) => plan.total(),
                (_, true) => 0,
                (_, false) => plan.distinct(),
            };
            if job.is_none() {
                println!("warm-up ({n} windows) {side}: {secs:.3} s, {encoded} encoder inputs");
                continue;
            }
            println!(
                "round {r} step {s} {side}: {secs:.3} s, {encoded} encoder inputs, {:.2} windows/s",
                n as f64 / secs
            );
            if side == "fast" { &mut fast } else { &mut slow }.push(secs);
            *if side == "fast" {
                &mut inputs.1
            } else {
                &mut inputs.0
            } = encoded;
        }
    }
    let (ms, mf) = (median(slow), median(fast));
    println!(
        "{{\"impl\": \"burn\", \"bench\": \"{what}\", \"model\": \"{size}\", \"batch\": {batch}, \"steps\": {steps}, \"inputs_per_window\": {}, \"inputs_fast\": {}, \"per_window_s\": {ms:.3}, \"fast_s\": {mf:.3}, \"speedup\": {:.2}}}",
        inputs.0,
        inputs.1,
        ms / mf
    );
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}
