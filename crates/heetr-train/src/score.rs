//! Scoring a checkpoint on data it did not train on (`heetr score`): held-out videos of other
//! tasks, a target task's demos. L_A where the data has actions, L_V^(k) where it has video, and
//! L_V of copying the current embedding ([`heetr_core::copy_video_loss`]). Each pretraining has
//! its own embedding space, so raw L_V values do not compare across models; L_V / copy does.

use std::path::PathBuf;
use std::sync::Arc;

use heetr_core::{copy_video_loss, losses, Heetr, LossWeights, StepData};
use heetr_data::sampler::{GoalSource, SamplerConfig, WindowSampler};
use heetr_data::{EpisodeCache, Filter, Presence};
use serde::Serialize;

use crate::config::{DatasetConfig, LossesConfig};
use crate::data::{open_source, to_input};
use crate::error::{Result, TrainError};

/// What to score and how many windows.
#[derive(Debug, Clone)]
pub struct ScoreSpec {
    /// Windows drawn per dataset (in batches of `batch_size`; the last batch may overshoot).
    pub windows: usize,
    /// Windows per forward pass.
    pub batch_size: usize,
    /// The video loss's horizon k.
    pub k: usize,
    /// Seeds which windows are drawn: the same seed draws the same windows for every checkpoint
    /// of the same model window, so scores pair.
    pub seed: u64,
    /// Where each window's goal image comes from.
    pub goal: GoalSource,
}

/// One dataset's scores: step-weighted means over the drawn windows.
#[derive(Debug, Clone, Serialize)]
pub struct DatasetScore {
    /// The name given on the command line.
    pub name: String,
    /// Its directory.
    pub path: PathBuf,
    /// Episodes it holds.
    pub episodes: usize,
    /// Windows scored.
    pub windows: usize,
    /// L_A over present, real steps (`None`: the data has no actions).
    pub action: Option<f64>,
    /// Steps L_A counts.
    pub action_steps: usize,
    /// L_V^(k) (`None`: no video).
    pub video: Option<f64>,
    /// L_V^(k) of predicting e_{t+k} by e_t, over the same steps.
    pub video_copy: Option<f64>,
    /// `video / video_copy`: below 1 the model predicts more of the change than standing still
    /// (`None` when copying is exact: a still video).
    pub video_ratio: Option<f64>,
    /// Steps L_V counts.
    pub video_steps: usize,
}

/// Scores `model` (eval mode: centre crops, no dropout) on the dataset at `path`.
pub fn score(model: &Heetr, name: &str, path: PathBuf, spec: &ScoreSpec) -> Result<DatasetScore> {
    if spec.windows == 0 || spec.batch_size == 0 {
        return Err(TrainError::Config {
            field: "score".into(),
            msg: "windows and batch size must be at least 1".into(),
        });
    }
    let d = DatasetConfig {
        name: Some(name.to_string()),
        path: path.clone(),
        probability: 1.0,
        losses: LossesConfig::default(), // set below from what the data holds
        filter: Filter::default(),
        goal: spec.goal,
        validation: None,
    };
    let cfg = model.config();
    let mut src = open_source(0, &d, cfg)?;
    let has = Presence::of(src.modalities.iter().copied());
    src.weights = LossWeights {
        action: if has.action { 1.0 } else { 0.0 },
        video: has.video.then_some((1.0, spec.k)),
    };
    let sampler = WindowSampler::new(
        &src.dataset,
        SamplerConfig {
            window: cfg.window,
            batch_size: spec.batch_size,
            goal: spec.goal,
            seed: crate::rng::mix(spec.seed, 0x5c0e),
        },
        Arc::new(EpisodeCache::new(256 << 20)),
    )?;
    let inf = model.inference();
    let (mut a, mut v, mut c) = (Sum::default(), Sum::default(), Sum::default());
    let batches = spec.windows.div_ceil(spec.batch_size);
    for b in 0..batches {
        let input = to_input(&src, sampler.batch(b as u64)?, cfg)?;
        let feats = inf.encode(&input, false);
        let out = inf.forward_features(&feats, StepData::from(&input), false);
        let l = losses(&out, &input, src.weights, true);
        a.add(l.action.into_scalar::<f32>(), l.action_steps);
        if let Some(x) = l.video {
            v.add(x.into_scalar::<f32>(), l.video_steps);
        }
        if let Some((x, n)) = has
            .video
            .then(|| copy_video_loss(&out, &input, spec.k))
            .flatten()
        {
            c.add(x.into_scalar::<f32>(), n);
        }
    }
    let (video, video_copy) = (v.mean(), c.mean());
    Ok(DatasetScore {
        name: name.to_string(),
        path,
        episodes: src.dataset.episodes().len(),
        windows: batches * spec.batch_size,
        action: has.action.then(|| a.mean()).flatten(),
        action_steps: a.steps,
        video,
        video_copy,
        video_ratio: video
            .zip(video_copy)
            .filter(|&(_, c)| c > 0.0)
            .map(|(v, c)| v / c),
        video_steps: v.steps,
    })
}

/// A step-weighted running mean of per-batch means.
#[derive(Default)]
struct Sum {
    total: f64,
    steps: usize,
}

impl Sum {
    fn add(&mut self, batch_mean: f32, steps: usize) {
        self.total += batch_mean as f64 * steps as f64;
        self.steps += steps;
    }

    fn mean(&self) -> Option<f64> {
        (self.steps > 0).then(|| self.total / self.steps as f64)
    }
}
