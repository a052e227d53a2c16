//! Datasets as the trainer sees them: opened, filtered, checked against the model and against the
//! paper's assumptions (section 2), with a sampler each, and batches converted to model inputs.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use std::sync::Arc;

use heetr_core::{LossWeights, ModelConfig, ModelInput};
use heetr_data::sampler::{dataset_shapes, Batch, DatasetShapes, SamplerConfig, WindowSampler};
pub use heetr_data::Modality;
use heetr_data::{Dataset, EpisodeCache, Presence};

use serde::{Deserialize, Serialize};

use crate::check::{check_static, label};
use crate::config::{Config, DatasetConfig};
use crate::error::{Result, TrainError};

/// One opened dataset.
pub struct Source {
    /// Position in `[[datasets]]`.
    pub index: usize,
    /// Metrics name.
    pub name: String,
    /// Its config.
    pub cfg: DatasetConfig,
    /// The filtered episodes.
    pub dataset: Dataset,
    /// M_D: modalities present in at least one episode.
    pub modalities: BTreeSet<Modality>,
    /// Shapes shared by its episodes.
    pub shapes: DatasetShapes,
    /// λ per loss, as heetr-core takes them.
    pub weights: LossWeights,
    /// For each model camera, its index in the dataset's batches (`None`: no video).
    pub camera_map: Vec<Option<usize>>,
    /// Validation episodes (the `validation` directory, else the training ones).
    pub validation: Dataset,
}

fn cfg_err(field: String, msg: String) -> TrainError {
    TrainError::Config { field, msg }
}

fn open(l: &str, field: &str, path: &std::path::Path, f: &heetr_data::Filter) -> Result<Dataset> {
    if !path.exists() {
        return Err(cfg_err(
            format!("{l}.{field}"),
            format!(
                "{} does not exist (paths are relative to the current directory; collect data with `heetr collect`)",
                path.display()
            ),
        ));
    }
    let ds = Dataset::open(path).map_err(|e| cfg_err(format!("{l}.{field}"), e.to_string()))?;
    ds.filter(f)
        .map_err(|e| cfg_err(format!("{l}.filter"), e.to_string()))
}

/// Opens every dataset and checks it against the model and the paper's assumptions 2 and 3.
pub fn open_sources(cfg: &Config, model: &ModelConfig) -> Result<Vec<Source>> {
    check_static(cfg, model)?;
    let out = cfg
        .datasets
        .iter()
        .enumerate()
        .map(|(i, d)| open_source(i, d, model))
        .collect::<Result<Vec<_>>>()?;
    check_assumptions(&out)?;
    Ok(out)
}

/// Opens dataset `i` of the config and checks it against the model (cameras, sizes, dims, the
/// losses its modalities allow, the window); the mixture-level checks are [`open_sources`]'.
pub fn open_source(i: usize, d: &DatasetConfig, model: &ModelConfig) -> Result<Source> {
    let l = label(i, d);
    let dataset = open(&l, "path", &d.path, &d.filter)?;
    let shapes =
        dataset_shapes(&dataset).map_err(|e| cfg_err(format!("{l}.path"), e.to_string()))?;
    let mut modalities = BTreeSet::new();
    for e in dataset.episodes() {
        let h = e.meta.has;
        if h.video {
            modalities.insert(Modality::Video);
        }
        if h.proprio {
            modalities.insert(Modality::Proprio);
        }
        if h.action {
            modalities.insert(Modality::Action);
        }
    }
    let camera_map = check_shapes(&l, &shapes, &modalities, model)?;
    if d.losses.action.is_some() && !modalities.contains(&Modality::Action) {
        return Err(cfg_err(
            format!("{l}.losses.action"),
            format!(
                "the action loss needs actions, but {} is video-only (modalities: {}); remove `action` from its losses",
                d.path.display(),
                list(&modalities)
            ),
        ));
    }
    if d.losses.video.is_some() && !modalities.contains(&Modality::Video) {
        return Err(cfg_err(
            format!("{l}.losses.video"),
            format!(
                "the video loss needs video, but {} has none (modalities: {}); remove `video` from its losses",
                d.path.display(),
                list(&modalities)
            ),
        ));
    }
    let longest = dataset
        .episodes()
        .iter()
        .map(|e| e.meta.num_steps)
        .max()
        .unwrap_or(0) as usize;
    if model.window > longest {
        return Err(cfg_err(
            format!("{l} / model.window"),
            format!(
                "window {} is longer than every episode (the longest of {} has {longest} steps); lower model.window",
                model.window,
                d.path.display()
            ),
        ));
    }
    let validation = match &d.validation {
        Some(v) => {
            let vd = open(&l, "validation.path", &v.path, &v.filter)?;
            let vs = dataset_shapes(&vd)
                .map_err(|e| cfg_err(format!("{l}.validation.path"), e.to_string()))?;
            if vs != shapes {
                return Err(cfg_err(
                    format!("{l}.validation.path"),
                    format!("shapes {vs:?} differ from the training data's {shapes:?}"),
                ));
            }
            vd
        }
        None => dataset.clone(),
    };
    let weights = LossWeights {
        action: d.losses.action.unwrap_or(0.0),
        video: d.losses.video.as_ref().map(|v| (v.weight, v.k)),
    };
    Ok(Source {
        index: i,
        name: d.display_name(),
        cfg: d.clone(),
        dataset,
        modalities,
        shapes,
        weights,
        camera_map,
        validation,
    })
}

fn list(m: &BTreeSet<Modality>) -> String {
    if m.is_empty() {
        return "none".into();
    }
    m.iter()
        .map(|m| m.to_string())
        .collect::<Vec<_>>()
        .join(", ")
}

fn check_shapes(
    l: &str,
    s: &DatasetShapes,
    m: &BTreeSet<Modality>,
    model: &ModelConfig,
) -> Result<Vec<Option<usize>>> {
    let mut map = Vec::new();
    for cam in &model.cameras {
        if !m.contains(&Modality::Video) {
            map.push(None);
            continue;
        }
        let j = s.cameras.iter().position(|c| &c.name == cam).ok_or_else(|| {
            cfg_err(
                format!("{l}.path"),
                format!(
                    "model camera `{cam}` is not in this dataset (it has {}); set model.cameras to cameras every video dataset has",
                    s.cameras.iter().map(|c| c.name.as_str()).collect::<Vec<_>>().join(", ")
                ),
            )
        })?;
        let c = &s.cameras[j];
        if c.height as usize != model.image_size || c.width as usize != model.image_size {
            return Err(cfg_err(
                format!("{l}.path"),
                format!(
                    "camera `{cam}` frames are {}x{}, but model.image_size is {}",
                    c.height, c.width, model.image_size
                ),
            ));
        }
        map.push(Some(j));
    }
    for (what, has, dim, want, field) in [
        (
            "proprio",
            m.contains(&Modality::Proprio),
            s.proprio_dim,
            model.proprio_dim,
            "model.proprio_dim",
        ),
        (
            "action",
            m.contains(&Modality::Action),
            s.action_dim,
            model.action_dim,
            "model.action_dim",
        ),
    ] {
        if has && dim != want && !(what == "proprio" && want == 0) {
            return Err(cfg_err(
                format!("{l}.path"),
                format!("{what} has {dim} dimensions, but {field} is {want}"),
            ));
        }
    }
    Ok(map)
}

/// The paper's assumptions: (2) with several datasets, each shares a modality with another
/// (every loss takes all present modalities as input, so sharing a modality suffices);
/// (3) at least one MS dataset (actions plus a percept) carries an action loss.
fn check_assumptions(sources: &[Source]) -> Result<()> {
    if sources.len() > 1 {
        for s in sources {
            let shares = sources
                .iter()
                .filter(|o| o.index != s.index)
                .any(|o| s.modalities.intersection(&o.modalities).next().is_some());
            if !shares {
                return Err(cfg_err(
                    label(s.index, &s.cfg),
                    format!(
                        "shares no modality with any other dataset (it has {}); the paper's assumption 2 needs a shared modality (e.g. the same cameras) so its losses shape the same representation",
                        list(&s.modalities)
                    ),
                ));
            }
        }
    }
    let ms_with_action = sources.iter().any(|s| {
        s.cfg.losses.action.is_some_and(|w| w > 0.0)
            && Presence::of(s.modalities.iter().copied()).is_ms()
    });
    if !ms_with_action {
        return Err(cfg_err(
            "datasets".into(),
            "no modally sufficient dataset (actions plus video or proprio) has an action loss with a weight > 0; the paper's assumption 3 needs one, or the model never learns to act (and video-only training can collapse)".into(),
        ));
    }
    Ok(())
}

/// Each dataset's name, p_D and whether it has an action loss: what
/// [`crate::run_dir::BestMetric::score`] ranks validations by.
pub fn action_datasets(sources: &[Source]) -> Vec<(String, f64, bool)> {
    sources
        .iter()
        .map(|s| {
            (
                s.name.clone(),
                s.cfg.probability,
                s.cfg.losses.action.is_some(),
            )
        })
        .collect()
}

/// Seed of dataset `i`'s training sampler.
pub fn sampler_seed(seed: u64, i: usize) -> u64 {
    crate::rng::mix(seed, 0x5a3c_0000 + i as u64)
}

/// Builds the training and validation samplers of a source.
pub fn samplers(
    s: &Source,
    cfg: &Config,
    model: &ModelConfig,
    cache_bytes: u64,
) -> Result<(Arc<WindowSampler>, Arc<WindowSampler>)> {
    let t = &cfg.train;
    let train = WindowSampler::new(
        &s.dataset,
        SamplerConfig {
            window: model.window,
            batch_size: t.batch_size,
            goal: s.cfg.goal,
            seed: sampler_seed(t.seed, s.index),
        },
        Arc::new(EpisodeCache::new(cache_bytes as usize)),
    )?;
    let val = WindowSampler::new(
        &s.validation,
        SamplerConfig {
            window: model.window,
            batch_size: t.batch_size,
            goal: s.cfg.goal,
            seed: crate::rng::mix(t.seed, 0x7a11_0000 + s.index as u64),
        },
        Arc::new(EpisodeCache::new((cache_bytes / 4) as usize)),
    )?;
    Ok((Arc::new(train), Arc::new(val)))
}

/// A batch whose cameras, proprio and action are the model's one to one (the benchmarks' and
/// tests' synthetic datasets) as a model input: [`to_input`] without a [`Source`] to map through.
pub fn batch_input(b: Batch, model: &ModelConfig) -> Result<ModelInput> {
    let present = |f: fn(&Presence) -> bool| -> Vec<bool> { b.present.iter().map(f).collect() };
    let presence = heetr_core::BatchPresence {
        video: present(|p| p.video),
        proprio: present(|p| p.proprio),
        action: present(|p| p.action),
    };
    Ok(ModelInput::new(
        model,
        b.batch_size,
        b.goals,
        b.frames,
        b.proprio,
        b.action,
        presence,
        b.valid,
        b.timestep,
    )?)
}

/// Converts a sampler batch (moved, no copies of frames) into the model's input.
pub fn to_input(s: &Source, mut b: Batch, model: &ModelConfig) -> Result<ModelInput> {
    let (n, w, px) = (
        b.batch_size,
        b.window,
        model.image_size * model.image_size * 3,
    );
    let mut goal = Vec::with_capacity(model.cameras.len());
    let mut frames = Vec::with_capacity(model.cameras.len());
    for j in &s.camera_map {
        match j {
            Some(j) => {
                goal.push(std::mem::take(&mut b.goals[*j]));
                frames.push(std::mem::take(&mut b.frames[*j]));
            }
            None => {
                goal.push(vec![0u8; n * px]);
                frames.push(vec![0u8; n * w * px]);
            }
        }
    }
    let proprio = if model.proprio_dim == 0 {
        Vec::new()
    } else if b.proprio_dim == model.proprio_dim {
        b.proprio
    } else {
        vec![0.0; n * w * model.proprio_dim]
    };
    let action = if b.action_dim == model.action_dim {
        b.action
    } else {
        vec![0.0; n * w * model.action_dim]
    };
    let presence = heetr_core::BatchPresence {
        video: b
            .present
            .iter()
            .map(|p| p.video && s.camera_map.iter().all(Option::is_some))
            .collect(),
        proprio: b
            .present
            .iter()
            .map(|p| p.proprio && model.proprio_dim > 0 && b.proprio_dim == model.proprio_dim)
            .collect(),
        action: b
            .present
            .iter()
            .map(|p| p.action && b.action_dim == model.action_dim)
            .collect(),
    };
    Ok(ModelInput::new(
        model, n, goal, frames, proprio, action, presence, b.valid, b.timestep,
    )?)
}

/// Name of the record of what a run uses, in its run directory.
pub const DATA_FILE: &str = "data.json";

/// Exactly which episodes a run trains and validates on, per dataset and per task: printed by
/// `heetr pretrain`/`finetune` before the first step and written to `<run>/data.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DataReport {
    /// One entry per `[[datasets]]`, in config order.
    pub datasets: Vec<DatasetReport>,
}

/// One dataset's training episodes, and its validation episodes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DatasetReport {
    /// Metrics name.
    pub name: String,
    /// p_D.
    pub probability: f64,
    /// The training episodes.
    pub train: EpisodeSet,
    /// The `validation` episodes; `None`: validation uses fixed batches of the training episodes.
    pub validation: Option<EpisodeSet>,
}

/// The episodes a filter kept from one directory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeSet {
    /// The dataset directory.
    pub path: String,
    /// The filter as given (`heetr_data::Filter`).
    pub filter: heetr_data::Filter,
    /// Episodes kept.
    pub episodes: usize,
    /// Their steps.
    pub steps: u64,
    /// Per task, by name.
    pub tasks: BTreeMap<String, TaskEpisodes>,
}

/// One task's episodes in an [`EpisodeSet`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TaskEpisodes {
    /// Episodes kept.
    pub episodes: usize,
    /// Their steps.
    pub steps: u64,
    /// Their file names inside the dataset directory, in file-name order.
    pub files: Vec<String>,
}

impl EpisodeSet {
    /// The record of a filtered dataset.
    pub fn of(ds: &Dataset, filter: &heetr_data::Filter) -> Self {
        let mut tasks: BTreeMap<String, TaskEpisodes> = BTreeMap::new();
        for e in ds.episodes() {
            let t = tasks
                .entry(e.meta.info.task.clone())
                .or_insert(TaskEpisodes {
                    episodes: 0,
                    steps: 0,
                    files: Vec::new(),
                });
            t.episodes += 1;
            t.steps += e.meta.num_steps as u64;
            t.files.push(e.file.clone());
        }
        for t in tasks.values_mut() {
            t.files.sort();
        }
        EpisodeSet {
            path: ds.dir().display().to_string(),
            filter: filter.clone(),
            episodes: ds.len(),
            steps: tasks.values().map(|t| t.steps).sum(),
            tasks,
        }
    }

    fn lines(&self, head: &str, out: &mut Vec<String>) {
        out.push(format!(
            "{head}{} (filter: {}): {} episodes, {} steps, {} task{}",
            self.path,
            describe_filter(&self.filter),
            self.episodes,
            self.steps,
            self.tasks.len(),
            if self.tasks.len() == 1 { "" } else { "s" }
        ));
        for (name, t) in &self.tasks {
            out.push(format!(
                "    {name}: {} episodes, {} steps",
                t.episodes, t.steps
            ));
        }
    }
}

/// A filter in one line: `all`, or its non-default fields.
pub fn describe_filter(f: &heetr_data::Filter) -> String {
    let mut parts = Vec::new();
    if !f.tasks.is_empty() {
        parts.push(format!("tasks = [{}]", f.tasks.join(", ")));
    }
    if f.only_successful {
        parts.push("only_successful".into());
    }
    if let Some(n) = f.shortest {
        parts.push(format!("shortest = {n}"));
    }
    if let Some(n) = f.random {
        parts.push(format!("random = {n} (seed {})", f.random_seed));
    }
    if let Some(n) = f.max_episodes {
        parts.push(format!("max_episodes = {n}"));
    }
    if parts.is_empty() {
        "all".into()
    } else {
        parts.join(", ")
    }
}

impl DataReport {
    /// The record of opened sources.
    pub fn of(sources: &[Source]) -> Self {
        DataReport {
            datasets: sources
                .iter()
                .map(|s| DatasetReport {
                    name: s.name.clone(),
                    probability: s.cfg.probability,
                    train: EpisodeSet::of(&s.dataset, &s.cfg.filter),
                    validation: s
                        .cfg
                        .validation
                        .as_ref()
                        .map(|v| EpisodeSet::of(&s.validation, &v.filter)),
                })
                .collect(),
        }
    }

    /// What the CLI prints: per dataset its path, filter, episodes and steps, then per task.
    pub fn lines(&self) -> Vec<String> {
        let mut out = Vec::new();
        for d in &self.datasets {
            d.train.lines(
                &format!("data: {} (p_D {}): ", d.name, d.probability),
                &mut out,
            );
            match &d.validation {
                Some(v) => v.lines("  validation: ", &mut out),
                None => {
                    out.push("  validation: fixed batches of the training episodes above".into())
                }
            }
        }
        out
    }

    /// Writes `<run>/data.json` atomically. Returns true when an older record there (a resumed
    /// run) said something else: the data changed since the run started.
    pub fn write(&self, run: &Path) -> Result<bool> {
        let p = run.join(DATA_FILE);
        let changed = std::fs::read(&p)
            .ok()
            .and_then(|b| serde_json::from_slice::<DataReport>(&b).ok())
            .is_some_and(|old| &old != self);
        let json = serde_json::to_vec_pretty(self).expect("data report serializes");
        heetr_data::write_atomic(&p, &json)?;
        Ok(changed)
    }
}
