//! `heetr data mixture`: suggest the pretraining datasets' p_D from the target's own frames
//! (kernel mean matching, `heetr_train::mixture`), and write them into a config.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::Args;
use heetr_core::Heetr;
use heetr_data::{Dataset, Filter};
use heetr_train::mixture::{sample_frames, suggest, Bounds, Cloud, Suggestion};

#[derive(Args)]
pub struct MixtureArgs {
    /// The target task's demos (a dataset directory): the frames the mixture should resemble.
    #[arg(long)]
    pub target: PathBuf,
    /// A checkpoint or run directory whose frozen image encoder embeds the frames (a run
    /// resolves as `heetr finetune --init` does: its best checkpoint, else its last).
    #[arg(long)]
    pub checkpoint: PathBuf,
    /// A pretraining config: its `[[datasets]]` (each with its filter) are the candidates, and
    /// `--out` writes it back with the suggested probabilities.
    #[arg(long, conflicts_with = "candidate")]
    pub config: Option<PathBuf>,
    /// NAME=DIR: a candidate dataset (repeat; instead of --config, to compare without writing).
    #[arg(long, value_name = "NAME=DIR")]
    pub candidate: Vec<String>,
    /// NAME=W: the least weight of a candidate (repeat).
    #[arg(long, value_name = "NAME=W")]
    pub floor: Vec<String>,
    /// NAME=W: the most weight of a candidate (repeat).
    #[arg(long, value_name = "NAME=W")]
    pub cap: Vec<String>,
    /// The least total weight of the candidates that hold actions (MS): their action loss is
    /// what keeps the representation from collapsing. 0 turns it off.
    #[arg(long, default_value_t = 0.5)]
    pub ms_min: f64,
    /// Frames drawn per dataset (uniformly over its video steps).
    #[arg(long, default_value_t = 400)]
    pub frames: usize,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Where the encoder runs (cpu, wgpu, vulkan, cuda).
    #[arg(long, default_value = "cpu")]
    pub device: String,
    /// Write the --config file with the suggested probabilities here (a config `heetr pretrain
    /// --config` takes).
    #[arg(long, requires = "config")]
    pub out: Option<PathBuf>,
    /// Also write the suggestion (weights, distances, bandwidth) as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

/// A candidate: its name, its episodes (filtered as the config filters them), the config's
/// probability (None for --candidate).
struct Candidate {
    name: String,
    ds: Dataset,
    probability: Option<f64>,
}

pub fn run(a: MixtureArgs) -> Result<()> {
    let cands = candidates(&a)?;
    let device = heetr_core::device::device(&a.device)?;
    let ckpt = heetr_train::run_dir::resolve_init(&a.checkpoint)?;
    let model = Heetr::load(&ckpt, &device)
        .with_context(|| format!("loading the checkpoint {}", ckpt.display()))?;
    let cfg = model.config().clone();
    let embed = |name: &str, ds: &Dataset, salt: u64| -> Result<Vec<f32>> {
        let frames = sample_frames(ds, &cfg.cameras, cfg.image_size, a.frames, a.seed ^ salt)
            .with_context(|| format!("sampling frames of {name}"))?;
        Ok(heetr_train::encode::embed_images(&model, &frames))
    };
    let target =
        Dataset::open(&a.target).with_context(|| format!("--target {}", a.target.display()))?;
    let t = embed("the target", &target, 0)?;
    let mut points = Vec::new();
    for (i, c) in cands.iter().enumerate() {
        points.push(embed(&c.name, &c.ds, 1 + i as u64)?);
    }
    let clouds: Vec<Cloud> = cands
        .iter()
        .zip(&points)
        .map(|(c, p)| Cloud {
            name: &c.name,
            points: p,
            ms: c.ds.episodes().iter().any(|e| e.meta.has.action),
        })
        .collect();
    let bounds = bounds(&a, &cands)?;
    let tc = Cloud {
        name: "the target",
        points: &t,
        ms: false,
    };
    let s = suggest(&tc, &clouds, cfg.embed_dim(), &bounds)?;
    print(&s, &cands, &clouds, &ckpt, &bounds);
    if let Some(p) = &a.json {
        heetr_data::write_atomic(p, &serde_json::to_vec_pretty(&s)?)?;
    }
    if let (Some(out), Some(base)) = (&a.out, &a.config) {
        write_config(base, out, &s.weights)?;
        println!(
            "wrote {} (heetr pretrain --config {})",
            out.display(),
            out.display()
        );
    }
    Ok(())
}

fn candidates(a: &MixtureArgs) -> Result<Vec<Candidate>> {
    if let Some(path) = &a.config {
        let cfg = heetr_train::config::load(path, &[])?;
        return cfg
            .datasets
            .iter()
            .map(|d| {
                let ds = Dataset::open_filtered(&d.path, &d.filter)
                    .with_context(|| format!("{}: dataset {}", path.display(), d.path.display()))?;
                Ok(Candidate {
                    name: d.display_name(),
                    ds,
                    probability: Some(d.probability),
                })
            })
            .collect();
    }
    if a.candidate.is_empty() {
        bail!("give the candidates: --config PRETRAIN.toml (its [[datasets]]) or --candidate NAME=DIR ...");
    }
    a.candidate
        .iter()
        .map(|c| {
            let (name, dir) = c
                .split_once('=')
                .with_context(|| format!("--candidate {c:?}: expected NAME=DIR"))?;
            let ds = Dataset::open_filtered(dir, &Filter::default())
                .with_context(|| format!("--candidate {name}"))?;
            Ok(Candidate {
                name: name.to_string(),
                ds,
                probability: None,
            })
        })
        .collect()
}

/// Floors and caps by candidate name; an unknown name is an error that lists the names.
fn bounds(a: &MixtureArgs, cands: &[Candidate]) -> Result<Bounds> {
    let mut b = Bounds::free(cands.len());
    b.ms_min = a.ms_min;
    for (flag, list, field) in [("--floor", &a.floor, 0), ("--cap", &a.cap, 1)] {
        for item in list {
            let (name, w) = item
                .split_once('=')
                .with_context(|| format!("{flag} {item:?}: expected NAME=W"))?;
            let w: f64 = w
                .parse()
                .with_context(|| format!("{flag} {item:?}: {w:?} is not a number"))?;
            let Some(i) = cands.iter().position(|c| c.name == name) else {
                let names: Vec<&str> = cands.iter().map(|c| c.name.as_str()).collect();
                bail!("{flag} {item:?}: no candidate {name:?} (have {names:?})");
            };
            if field == 0 {
                b.floor[i] = w;
            } else {
                b.cap[i] = w;
            }
        }
    }
    Ok(b)
}

fn print(s: &Suggestion, cands: &[Candidate], clouds: &[Cloud], ckpt: &Path, b: &Bounds) {
    println!(
        "kernel mean matching on {} frames of the target and {} of the candidates, encoder of {}",
        s.points[0],
        s.points[1..]
            .iter()
            .map(|n| n.to_string())
            .collect::<Vec<_>>()
            .join("/"),
        ckpt.display()
    );
    println!(
        "RBF kernel exp(-|x - y|^2 / m), m = {:.4} (the median squared distance); kernel means and clarabel's QP in {:.1} ms ({})",
        s.median_sq_dist,
        1e3 * s.solve_s,
        s.status
    );
    println!("| candidate | kind | suggested | config | alone: MMD^2 to the target |");
    println!("|---|---|---|---|---|");
    for (i, c) in cands.iter().enumerate() {
        println!(
            "| {} | {} | {:.4} | {} | {:.5} |",
            c.name,
            if clouds[i].ms { "MS" } else { "MD" },
            s.weights[i],
            c.probability.map_or("-".into(), |p| format!("{p:.4}")),
            s.single_distance[i]
        );
    }
    let outside = |v: &Option<String>| {
        v.as_ref()
            .map_or(String::new(), |v| format!(" (outside the bounds: {v})"))
    };
    println!(
        "MMD^2 to the target: suggested {:.5}; uniform {:.5}{}",
        s.distance,
        s.uniform_distance,
        outside(&s.uniform_outside)
    );
    let config: Option<Vec<f64>> = cands.iter().map(|c| c.probability).collect();
    if let Some(w) = config {
        let names: Vec<&str> = cands.iter().map(|c| c.name.as_str()).collect();
        let ms: Vec<bool> = clouds.iter().map(|c| c.ms).collect();
        println!(
            "MMD^2 of the config's own probabilities: {:.5}{}",
            s.problem.distance(&w),
            outside(&b.violation(&names, &ms, &w))
        );
    }
}

/// `base` with each `[[datasets]]` probability replaced (rounded to 4 decimals; the largest
/// takes the rounding remainder so they sum to 1 as the config check wants).
fn write_config(base: &Path, out: &Path, w: &[f64]) -> Result<()> {
    let text = std::fs::read_to_string(base).with_context(|| format!("{}", base.display()))?;
    let mut v: toml::Table =
        toml::from_str(&text).with_context(|| format!("{}", base.display()))?;
    let mut r: Vec<f64> = w.iter().map(|x| (x * 1e4).round() / 1e4).collect();
    let big = (0..r.len())
        .max_by(|&i, &j| r[i].total_cmp(&r[j]))
        .unwrap_or(0);
    r[big] = ((1.0 - (r.iter().sum::<f64>() - r[big])) * 1e4).round() / 1e4;
    let Some(toml::Value::Array(ds)) = v.get_mut("datasets") else {
        bail!("{}: no [[datasets]]", base.display());
    };
    for (d, p) in ds.iter_mut().zip(&r) {
        if let toml::Value::Table(t) = d {
            t.insert("probability".into(), toml::Value::Float(*p));
        }
    }
    let body = toml::to_string(&v)?;
    let head = format!(
        "# {} with p_D suggested by `heetr data mixture` (kernel mean matching): {:?}\n",
        base.display(),
        r
    );
    heetr_data::write_atomic(out, format!("{head}{body}").as_bytes())?;
    heetr_train::config::load(out, &[]).context("the written config does not load back")?;
    Ok(())
}
