//! Sampler throughput: windows/s for batches of 256 windows x 30 steps x one 84x84 camera, from
//! the RAM cache (warm) and from disk (a cache too small to hold anything: every window decodes
//! its episode). Release build:
//!
//!     cargo run --release -p heetr-data --example bench_sampler [-- EPISODES STEPS BATCHES]
//!
//! Frames are rendered-like (smooth gradients and a moving blob), so zstd compresses them as it
//! does real sim frames.

use std::sync::Arc;
use std::time::Instant;

use heetr_data::fixtures::{camera, info};
use heetr_data::sampler::{GoalSource, Loader, SamplerConfig, WindowSampler};
use heetr_data::{Dataset, EpisodeCache, EpisodeWriter, Step};

fn frame(ep: usize, t: usize) -> Vec<u8> {
    let mut f = vec![0u8; 84 * 84 * 3];
    let (bx, by): (usize, usize) = ((10 + t + ep * 3) % 70, (20 + t / 2) % 70);
    for y in 0..84usize {
        for x in 0..84usize {
            let i = (y * 84 + x) * 3;
            let blob = x.abs_diff(bx) < 8 && y.abs_diff(by) < 8;
            f[i] = if blob { 220 } else { (x * 2) as u8 };
            f[i + 1] = if blob { 40 } else { (y * 2) as u8 };
            f[i + 2] = ((x + y + ep) % 64) as u8 + 100;
        }
    }
    f
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    v[v.len() / 2]
}

fn main() {
    let args: Vec<usize> = std::env::args()
        .skip(1)
        .map(|a| a.parse().expect("a number"))
        .collect();
    let episodes = *args.first().unwrap_or(&40);
    let steps = *args.get(1).unwrap_or(&150);
    let batches = *args.get(2).unwrap_or(&15);
    let dir = tempfile::tempdir().expect("tempdir");
    let t0 = Instant::now();
    for e in 0..episodes {
        let inf = info(
            &format!("ep{e}"),
            "bench",
            vec![camera("corner", 84, 84)],
            8,
            4,
        );
        let mut w = EpisodeWriter::create(dir.path().join(format!("ep{e:04}.mcap")), inf).unwrap();
        for t in 0..steps {
            let f = frame(e, t);
            let p = [t as f32; 8];
            let a = [0.1f32; 4];
            w.push(Step {
                images: &[&f],
                proprio: Some(&p),
                action: Some(&a),
            })
            .unwrap();
        }
        w.finish(true, Some(steps as u32 - 5)).unwrap();
    }
    let write_s = t0.elapsed().as_secs_f64();
    let ds = Dataset::open(dir.path()).unwrap();
    let disk: u64 = ds.episodes().iter().map(|e| e.size).sum();
    println!(
        "dataset: {episodes} episodes x {steps} steps, 84x84 rgb, {:.1} MiB on disk ({:.1}x compression), written in {write_s:.2} s ({:.1} ms/episode)",
        disk as f64 / (1 << 20) as f64,
        (episodes * steps * 84 * 84 * 3) as f64 / disk as f64,
        1e3 * write_s / episodes as f64
    );
    let cfg = SamplerConfig {
        window: 30,
        batch_size: 256,
        goal: GoalSource::SameEpisode,
        seed: 0,
    };
    let windows = cfg.batch_size as f64;

    // Warm RAM cache, one thread.
    let ram = Arc::new(
        WindowSampler::new(&ds, cfg.clone(), Arc::new(EpisodeCache::new(usize::MAX))).unwrap(),
    );
    let t = Instant::now();
    for e in 0..ds.len() {
        ram.cache().get(e, &ds.path_of(e)).unwrap();
    }
    let warm_s = t.elapsed().as_secs_f64();
    let mut per = Vec::new();
    for i in 0..batches as u64 {
        let t = Instant::now();
        let b = ram.batch(1000 + i).unwrap();
        std::hint::black_box(&b);
        per.push(windows / t.elapsed().as_secs_f64());
    }
    let ram1 = median(per);

    // Warm RAM cache through the loader (2 worker threads), steady state.
    let mut loader = Loader::new(ram.clone(), 5000, 2, 2);
    loader.next_batch().unwrap();
    let t = Instant::now();
    for _ in 0..batches {
        std::hint::black_box(loader.next_batch().unwrap());
    }
    let ram2 = windows * batches as f64 / t.elapsed().as_secs_f64();
    drop(loader);

    // From disk: a cache that can hold no episode, so each window decodes its episode file.
    let cold = WindowSampler::new(&ds, cfg, Arc::new(EpisodeCache::new(0))).unwrap();
    let mut per = Vec::new();
    for i in 0..(batches / 3).max(3) as u64 {
        let t = Instant::now();
        std::hint::black_box(cold.batch(2000 + i).unwrap());
        per.push(windows / t.elapsed().as_secs_f64());
    }
    let disk1 = median(per);
    println!("warm-up (decode all {episodes} episodes into the cache): {warm_s:.2} s");
    println!("| source | threads | windows/s (median) |");
    println!("|---|---|---|");
    println!("| RAM cache | 1 (direct) | {ram1:.0} |");
    println!("| RAM cache | 2 (Loader) | {ram2:.0} |");
    println!("| disk, no cache (decode per window) | 1 (direct) | {disk1:.0} |");
}
