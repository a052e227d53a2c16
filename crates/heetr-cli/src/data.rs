//! `heetr data`: look at what was recorded before training on it.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::Subcommand;
use heetr_data::{validate, Dataset, EpisodeMeta, EpisodeReader, Modality};
use serde::Serialize;

#[derive(Subcommand)]
pub enum DataCmd {
    /// Summarize an episode file or a dataset directory.
    Info {
        path: PathBuf,
        /// Machine-readable output.
        #[arg(long)]
        json: bool,
    },
    /// Check every file deeply (CRCs, metadata, flags against data, steps, values). Exits 1 if
    /// any problem is found. Never modifies data.
    Validate {
        path: PathBuf,
        #[arg(long)]
        json: bool,
    },
    /// Rebuild a dataset directory's manifest.json.
    Index { path: PathBuf },
    /// Suggest the pretraining datasets' probabilities p_D from the target demos' frames: kernel
    /// mean matching of the frozen encoder's embeddings on the simplex (docs/TRAINING.md).
    Mixture(crate::mixture::MixtureArgs),
    /// Write a contact sheet (every k-th frame per camera, the goal first) as PNG.
    Preview {
        episode: PathBuf,
        #[arg(long)]
        out: PathBuf,
        /// Show every k-th step.
        #[arg(long, default_value_t = 10)]
        every: usize,
        /// Tiles per row.
        #[arg(long, default_value_t = 10)]
        columns: usize,
    },
}

/// `heetr data index` writes the manifest, so it is a writer like collect and import: not while
/// one of them runs. A directory where no lock file can be made (read-only) is indexed in memory
/// as before.
fn index_lock(dir: &Path) -> Result<Option<heetr_data::DatasetLock>> {
    if !dir.is_dir() {
        return Ok(None); // open_reporting says what is wrong with it
    }
    match heetr_data::DatasetLock::acquire(dir) {
        Ok(lock) => Ok(Some(lock)),
        Err(e @ heetr_data::DataError::Locked { .. }) => Err(e.into()),
        Err(e) => {
            tracing::warn!("{e}; indexing without the dataset lock");
            Ok(None)
        }
    }
}

/// Returned by `validate` when it found problems, so `main` exits 1 rather than 2.
#[derive(Debug, thiserror::Error)]
#[error("{0} problem(s) found")]
pub struct ProblemsFound(pub usize);

pub fn run(cmd: DataCmd) -> Result<()> {
    match cmd {
        DataCmd::Info { path, json } => info(&path, json),
        DataCmd::Validate { path, json } => validate_cmd(&path, json),
        DataCmd::Mixture(a) => crate::mixture::run(a),
        DataCmd::Index { path } => {
            let _lock = index_lock(&path)?;
            let (ds, _) = Dataset::open_reporting(&path, true)?;
            println!(
                "indexed {} episodes into {}",
                ds.len(),
                path.join(heetr_data::dataset::MANIFEST_FILE).display()
            );
            Ok(())
        }
        DataCmd::Preview {
            episode,
            out,
            every,
            columns,
        } => {
            let data = EpisodeReader::open(&episode)?.decode()?;
            let (w, h, px) = heetr_data::preview::contact_sheet(&data, every, columns)?;
            heetr_data::preview::write_png(&out, w, h, &px)?;
            println!(
                "wrote {} ({w}x{h}, {} steps, every {every}; goal first, green border; steps after first success in blue)",
                out.display(),
                data.num_steps()
            );
            Ok(())
        }
    }
}

#[derive(Serialize)]
struct Summary {
    path: String,
    episodes: usize,
    steps: u64,
    steps_min: u32,
    steps_mean: f64,
    steps_max: u32,
    success_rate: f64,
    bytes_on_disk: u64,
    tasks: BTreeMap<String, usize>,
    sources: BTreeMap<String, usize>,
    presence: BTreeMap<&'static str, usize>,
    modally_sufficient: usize,
    cameras: BTreeMap<String, String>,
    proprio_dims: BTreeMap<usize, usize>,
    action_dims: BTreeMap<usize, usize>,
    versions: BTreeMap<String, BTreeMap<String, usize>>,
}

fn summarize(path: &Path, metas: &[(&EpisodeMeta, u64)]) -> Summary {
    let n = metas.len().max(1) as f64;
    let mut s = Summary {
        path: path.display().to_string(),
        episodes: metas.len(),
        steps: metas.iter().map(|(m, _)| m.num_steps as u64).sum(),
        steps_min: metas.iter().map(|(m, _)| m.num_steps).min().unwrap_or(0),
        steps_mean: 0.0,
        steps_max: metas.iter().map(|(m, _)| m.num_steps).max().unwrap_or(0),
        success_rate: metas.iter().filter(|(m, _)| m.success).count() as f64 / n,
        bytes_on_disk: metas.iter().map(|(_, b)| b).sum(),
        tasks: BTreeMap::new(),
        sources: BTreeMap::new(),
        presence: BTreeMap::new(),
        modally_sufficient: metas.iter().filter(|(m, _)| m.has.is_ms()).count(),
        cameras: BTreeMap::new(),
        proprio_dims: BTreeMap::new(),
        action_dims: BTreeMap::new(),
        versions: BTreeMap::new(),
    };
    s.steps_mean = s.steps as f64 / n;
    for (m, _) in metas {
        *s.tasks.entry(m.info.task.clone()).or_default() += 1;
        *s.sources.entry(m.info.source.clone()).or_default() += 1;
        for md in Modality::ALL {
            *s.presence.entry(md.name()).or_default() += m.has.has(md) as usize;
        }
        for c in &m.info.cameras {
            s.cameras.insert(
                c.name.clone(),
                format!("{}x{} {:?}", c.height, c.width, c.role).to_lowercase(),
            );
        }
        if let Some(p) = &m.info.proprio {
            *s.proprio_dims.entry(p.dim()).or_default() += 1;
        }
        if let Some(a) = &m.info.action {
            *s.action_dims.entry(a.dim()).or_default() += 1;
        }
        for (k, v) in &m.info.versions {
            *s.versions
                .entry(k.clone())
                .or_default()
                .entry(v.clone())
                .or_default() += 1;
        }
    }
    s
}

fn info(path: &Path, json: bool) -> Result<()> {
    if path.is_file() {
        let r = EpisodeReader::open(path)?;
        if json {
            #[derive(Serialize)]
            struct One<'a> {
                path: String,
                bytes_on_disk: u64,
                meta: &'a EpisodeMeta,
            }
            let one = One {
                path: path.display().to_string(),
                bytes_on_disk: r.file_size(),
                meta: r.meta(),
            };
            println!("{}", serde_json::to_string_pretty(&one)?);
            return Ok(());
        }
        let m = r.meta();
        let i = &m.info;
        println!("episode     {}", path.display());
        println!(
            "id          {} (dataset {}, source {})",
            i.episode_id, i.dataset, i.source
        );
        println!(
            "task        {}{}",
            i.task,
            i.variation
                .map(|v| format!(", variation {v}"))
                .unwrap_or_default()
        );
        println!("steps       {} at {} Hz", m.num_steps, i.control_hz);
        println!(
            "success     {}{}",
            m.success,
            m.first_success_step
                .map(|s| format!(" (first at step {s})"))
                .unwrap_or_default()
        );
        println!(
            "modalities  video={} proprio={} action={} ({})",
            m.has.video,
            m.has.proprio,
            m.has.action,
            if m.has.is_ms() { "MS" } else { "MD" }
        );
        for c in &i.cameras {
            println!(
                "camera      {} {}x{} {:?}, upright",
                c.name, c.height, c.width, c.role
            );
        }
        if let Some(p) = &i.proprio {
            println!("proprio     {}-d: {}", p.dim(), p.names.join(", "));
        }
        if let Some(a) = &i.action {
            println!("action      {}-d: {}", a.dim(), a.names.join(", "));
        }
        println!(
            "policy      {} (noise {}), seed {}",
            i.policy.kind, i.policy.noise, i.seed
        );
        let versions: Vec<String> = i.versions.iter().map(|(k, v)| format!("{k} {v}")).collect();
        println!("versions    {}", versions.join(", "));
        for (k, v) in &i.extra {
            println!("extra       {k} = {v}");
        }
        println!("size        {}", human_bytes(r.file_size()));
        return Ok(());
    }
    let ds = Dataset::open(path)?;
    let metas: Vec<(&EpisodeMeta, u64)> = ds.episodes().iter().map(|e| (&e.meta, e.size)).collect();
    let s = summarize(path, &metas);
    if json {
        println!("{}", serde_json::to_string_pretty(&s)?);
        return Ok(());
    }
    println!("dataset     {}", s.path);
    println!(
        "episodes    {} ({} MS, {} MD)",
        s.episodes,
        s.modally_sufficient,
        s.episodes - s.modally_sufficient
    );
    println!(
        "steps       {} (min {}, mean {:.1}, max {})",
        s.steps, s.steps_min, s.steps_mean, s.steps_max
    );
    println!("success     {:.1}%", 100.0 * s.success_rate);
    let presence: Vec<String> = s.presence.iter().map(|(k, v)| format!("{k} {v}")).collect();
    println!("presence    {}", presence.join(", "));
    for (name, desc) in &s.cameras {
        println!("camera      {name} {desc}");
    }
    for (d, n) in &s.proprio_dims {
        println!("proprio     {d}-d in {n} episodes");
    }
    for (d, n) in &s.action_dims {
        println!("action      {d}-d in {n} episodes");
    }
    let tasks: Vec<String> = s.tasks.iter().map(|(k, v)| format!("{k} ({v})")).collect();
    println!("tasks       {}", tasks.join(", "));
    let sources: Vec<String> = s
        .sources
        .iter()
        .map(|(k, v)| format!("{k} ({v})"))
        .collect();
    println!("sources     {}", sources.join(", "));
    for (pkg, vs) in &s.versions {
        let vs: Vec<String> = vs.iter().map(|(v, n)| format!("{v} ({n})")).collect();
        println!("version     {pkg} {}", vs.join(", "));
    }
    println!("size        {}", human_bytes(s.bytes_on_disk));
    Ok(())
}

fn validate_cmd(path: &Path, json: bool) -> Result<()> {
    if !path.exists() {
        bail!("{}: does not exist", path.display());
    }
    let report =
        validate::validate_path(path).with_context(|| format!("validating {}", path.display()))?;
    if json {
        #[derive(Serialize)]
        struct P<'a> {
            file: String,
            reason: &'a str,
        }
        #[derive(Serialize)]
        struct R<'a> {
            files_checked: usize,
            problems: Vec<P<'a>>,
        }
        let r = R {
            files_checked: report.files_checked,
            problems: report
                .problems
                .iter()
                .map(|p| P {
                    file: p.file.display().to_string(),
                    reason: &p.reason,
                })
                .collect(),
        };
        println!("{}", serde_json::to_string_pretty(&r)?);
    } else {
        for p in &report.problems {
            println!("{}: {}", p.file.display(), p.reason);
        }
        println!(
            "checked {} file(s): {}",
            report.files_checked,
            if report.problems.is_empty() {
                "all valid".to_string()
            } else {
                format!("{} problem(s)", report.problems.len())
            }
        );
    }
    if report.problems.is_empty() {
        Ok(())
    } else {
        Err(ProblemsFound(report.problems.len()).into())
    }
}

fn human_bytes(b: u64) -> String {
    const UNITS: [&str; 5] = ["B", "KiB", "MiB", "GiB", "TiB"];
    let mut v = b as f64;
    let mut u = 0;
    while v >= 1024.0 && u < UNITS.len() - 1 {
        v /= 1024.0;
        u += 1;
    }
    if u == 0 {
        format!("{b} B")
    } else {
        format!("{v:.1} {}", UNITS[u])
    }
}
