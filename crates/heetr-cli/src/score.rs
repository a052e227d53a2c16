//! `heetr score`: a checkpoint's losses on datasets it did not train on, the work in
//! `heetr_train::score`.

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use clap::Args;
use heetr_core::Heetr;
use heetr_data::sampler::GoalSource;
use heetr_train::score::{score, DatasetScore, ScoreSpec};
use serde::Serialize;

#[derive(Args)]
pub struct ScoreArgs {
    /// A checkpoint directory or a run directory (resolved as `heetr finetune --init` does: its
    /// best checkpoint, else its last). Repeat to score several on the same windows.
    #[arg(long, required = true)]
    pub checkpoint: Vec<PathBuf>,
    /// NAME=DIR: a dataset to score on (repeat), e.g. held-out videos or a target task's demos.
    #[arg(long, value_name = "NAME=DIR", required = true)]
    pub data: Vec<String>,
    /// Windows per dataset (the model's window length; same seed, same windows).
    #[arg(long, default_value_t = 512)]
    pub windows: usize,
    /// Windows per forward pass.
    #[arg(long, default_value_t = 16)]
    pub batch_size: usize,
    /// The video loss's horizon k (PLEX and the configs: 1).
    #[arg(long, default_value_t = 1)]
    pub k: usize,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Where the model runs (cpu, wgpu, vulkan, cuda).
    #[arg(long, default_value = "cpu")]
    pub device: String,
    /// Also write every score as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

#[derive(Serialize)]
struct Row {
    checkpoint: PathBuf,
    #[serde(flatten)]
    score: DatasetScore,
}

pub fn run(a: ScoreArgs) -> Result<()> {
    let data = a
        .data
        .iter()
        .map(|d| match d.split_once('=') {
            Some((n, p)) if !n.is_empty() && !p.is_empty() => Ok((n.to_string(), PathBuf::from(p))),
            _ => bail!("--data {d:?}: expected NAME=DIR, e.g. --data md-val=data/md-val"),
        })
        .collect::<Result<Vec<_>>>()?;
    let spec = ScoreSpec {
        windows: a.windows,
        batch_size: a.batch_size,
        k: a.k,
        seed: a.seed,
        goal: GoalSource::SameEpisode,
    };
    let device = heetr_core::device::device(&a.device)?;
    let mut rows = Vec::new();
    println!(
        "{:<40} {:<16} {:>7} {:>9} {:>10} {:>10} {:>7}",
        "checkpoint", "data", "windows", "action", "video", "copy", "ratio"
    );
    for c in &a.checkpoint {
        let ckpt = heetr_train::run_dir::resolve_init(c)?;
        let model = Heetr::load(&ckpt, &device)
            .with_context(|| format!("loading the checkpoint {}", ckpt.display()))?;
        for (name, path) in &data {
            let s = score(&model, name, path.clone(), &spec)
                .with_context(|| format!("--data {name}={}", path.display()))?;
            print_row(&ckpt.display().to_string(), &s);
            rows.push(Row {
                checkpoint: ckpt.clone(),
                score: s,
            });
        }
    }
    println!("(step-weighted means; video: L_V^({}) in the checkpoint's own embedding space; copy: L_V of predicting e_t+k by e_t; ratio = video / copy compares across checkpoints)", a.k);
    if let Some(p) = &a.json {
        heetr_data::write_atomic(p, &serde_json::to_vec_pretty(&rows)?)?;
        println!("wrote {}", p.display());
    }
    Ok(())
}

fn print_row(ckpt: &str, s: &DatasetScore) {
    let f = |x: Option<f64>, p: usize| x.map_or("-".to_string(), |v| format!("{v:.p$}"));
    // The last 40 characters (not bytes: a path may hold any UTF-8).
    let shown = ckpt
        .char_indices()
        .rev()
        .nth(39)
        .map_or(ckpt, |(i, _)| &ckpt[i..]);
    println!(
        "{:<40} {:<16} {:>7} {:>9} {:>10} {:>10} {:>7}",
        shown,
        s.name,
        s.windows,
        f(s.action, 4),
        f(s.video, 6),
        f(s.video_copy, 6),
        f(s.video_ratio, 3)
    );
}
