//! Step time of the two "encode each frame once" paths against the per-window path, on 10
//! synthetic demos of 85-95 steps (docs/BENCHMARKS.md, "Encoding each frame once"):
//!
//! - `cache`: a fine-tuning step (encoder frozen, transformer `all-but-last-1`, PLEX) on cached
//!   embeddings vs re-encoding every frame;
//! - `dedup`: a training step (everything trains) encoding each distinct frame once vs every
//!   window's frames.
//!
//! ```text
//! cargo run --release -p heetr-train --example bench_fast_paths -- cache|dedup small|paper BATCH STEPS [ROUNDS]
//! ```
//! Each round runs the per-window step then the fast step (interleaved), on the same batches.
//! Prints one line per measured step and a JSON summary (median step seconds per side).

use std::sync::Arc;
use std::time::Instant;

use heetr_core::{losses, Device, Group, Heetr, LossWeights, ModelConfig, ModelInput, Optimizer};
use heetr_core::{OptimConfig, Presence, StepData};
use heetr_data::sampler::{Batch, GoalSource, SamplerConfig, WindowSampler};
use heetr_data::{Dataset, EpisodeCache};
use heetr_train::encode::{encode_distinct, CacheSource, EmbeddingCache, FrameIds, Plan};
use heetr_train::synthetic::{write_dataset, SyntheticSpec};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn input_of(cfg: &ModelConfig, b: Batch) -> ModelInput {
    let presence = Presence {
        video: b.present.iter().map(|p| p.video).collect(),
        proprio: b.present.iter().map(|p| p.proprio).collect(),
        action: b.present.iter().map(|p| p.action).collect(),
    };
    let n = b.batch_size;
    ModelInput::new(
        cfg, n, b.goals, b.frames, b.proprio, b.action, presence, b.valid, b.timestep,
    )
    .expect("batch matches the model")
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    v[v.len() / 2]
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let a: Vec<String> = std::env::args().skip(1).collect();
    let usage = "usage: bench_fast_paths cache|dedup small|paper BATCH STEPS [ROUNDS]";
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
    let mut opt = Optimizer::new(OptimConfig::default());
    for r in 0..rounds {
        for s in 0..steps {
            let b = sampler.batch((r * steps + s) as u64)?;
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
                println!(
                    "round {r} step {s} {side}: {secs:.3} s, {encoded} encoder inputs, {:.2} windows/s",
                    batch as f64 / secs
                );
                if side == "fast" { &mut fast } else { &mut slow }.push(secs);
            }
        }
    }
    let (ms, mf) = (median(slow), median(fast));
    println!(
        "{{\"bench\": \"{what}\", \"model\": \"{size}\", \"batch\": {batch}, \"per_window_s\": {ms:.3}, \"fast_s\": {mf:.3}, \"speedup\": {:.2}}}",
        ms / mf
    );
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}
