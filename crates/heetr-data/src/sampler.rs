//! Fixed-length training windows, PLEX's scheme: an episode is drawn with probability proportional
//! to its number of valid window ends (its length), the window end is uniform over the episode,
//! and windows that would start before step 0 are left-padded and masked.
//!
//! Batch `b` depends only on `(seed, b)`, never on thread timing, so a run resumed at step `b`
//! sees exactly the batches it would have seen.

use std::path::PathBuf;
use std::sync::mpsc::{sync_channel, Receiver};
use std::sync::Arc;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::cache::EpisodeCache;
use crate::dataset::Dataset;
use crate::error::{DataError, Result};
use crate::meta::{CameraSpec, Presence};
use crate::reader::EpisodeData;

/// Where a window's goal image comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum GoalSource {
    /// The window's own episode: its stored goal image if it has one, else its first-success
    /// frame, else (an unsuccessful episode) its last frame.
    #[default]
    SameEpisode,
    /// The same, taken from another episode of the same task (PLEX's `context_from_diff_traj`),
    /// so the model cannot read the answer off its own trajectory. Falls back to the own episode
    /// when the task has only one.
    OtherEpisode,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SamplerConfig {
    pub window: usize,
    pub batch_size: usize,
    pub goal: GoalSource,
    pub seed: u64,
}

/// One batch, as dense host buffers. Shapes: frames per camera `[B, W, H, W_img, 3]` u8, goals per
/// camera `[B, H, W_img, 3]` u8, proprio `[B, W, P]`, action `[B, W, A]`, masks `[B]` / `[B, W]`.
/// Absent modalities and padded steps are zero-filled; the masks say which values are real.
#[derive(Debug, Clone)]
pub struct Batch {
    pub batch_size: usize,
    pub window: usize,
    pub cameras: Vec<CameraSpec>,
    pub frames: Vec<Vec<u8>>,
    pub goals: Vec<Vec<u8>>,
    pub proprio_dim: usize,
    pub proprio: Vec<f32>,
    pub action_dim: usize,
    pub action: Vec<f32>,
    /// Per sample: which modalities its episode holds.
    pub present: Vec<Presence>,
    /// Per step: true for a real step, false for left padding.
    pub valid: Vec<bool>,
    /// Per step: the absolute step index in the episode (0 on padding).
    pub timestep: Vec<u32>,
    /// Per sample: dataset index of the episode and the (exclusive) window end.
    pub episode: Vec<u32>,
    pub end: Vec<u32>,
    /// Per sample: dataset index of the episode its goal image comes from. With `episode` and
    /// `timestep` this names every image of the batch, so a trainer can encode each distinct
    /// frame once.
    pub goal_episode: Vec<u32>,
}

/// The shapes every episode of a dataset must share.
#[derive(Debug, Clone, PartialEq)]
pub struct DatasetShapes {
    pub cameras: Vec<CameraSpec>,
    pub proprio_dim: usize,
    pub action_dim: usize,
}

/// Checks that all episodes agree on cameras and vector dims (where present) and returns them.
pub fn dataset_shapes(ds: &Dataset) -> Result<DatasetShapes> {
    let mut cams: Option<(&str, &Vec<CameraSpec>)> = None;
    let mut proprio: Option<(&str, usize)> = None;
    let mut action: Option<(&str, usize)> = None;
    let mismatch = |what: &str, a: &str, av: String, b: &str, bv: String| {
        DataError::Dataset {
        path: ds.dir().into(),
        reason: format!(
            "{what} differ across episodes: {a} has {av}, {b} has {bv}; keep one kind per dataset directory"
        ),
    }
    };
    for e in ds.episodes() {
        let i = &e.meta.info;
        if !i.cameras.is_empty() {
            match cams {
                None => cams = Some((&e.file, &i.cameras)),
                Some((f, c)) if c != &i.cameras => {
                    return Err(mismatch(
                        "cameras",
                        f,
                        format!("{c:?}"),
                        &e.file,
                        format!("{:?}", i.cameras),
                    ))
                }
                _ => {}
            }
        }
        for (slot, spec, what) in [
            (&mut proprio, &i.proprio, "proprio dims"),
            (&mut action, &i.action, "action dims"),
        ] {
            if let Some(s) = spec {
                match *slot {
                    None => *slot = Some((&e.file, s.dim())),
                    Some((f, d)) if d != s.dim() => {
                        return Err(mismatch(
                            what,
                            f,
                            d.to_string(),
                            &e.file,
                            s.dim().to_string(),
                        ))
                    }
                    _ => {}
                }
            }
        }
    }
    Ok(DatasetShapes {
        cameras: cams.map(|(_, c)| c.clone()).unwrap_or_default(),
        proprio_dim: proprio.map_or(0, |p| p.1),
        action_dim: action.map_or(0, |a| a.1),
    })
}

pub struct WindowSampler {
    cfg: SamplerConfig,
    paths: Vec<PathBuf>,
    steps: Vec<u32>,
    /// Cumulative number of valid window ends, for the length-proportional draw.
    cumulative: Vec<u64>,
    /// For each episode, the other episodes of its task.
    same_task: Vec<Arc<Vec<u32>>>,
    shapes: DatasetShapes,
    cache: Arc<EpisodeCache>,
}

impl WindowSampler {
    pub fn new(ds: &Dataset, cfg: SamplerConfig, cache: Arc<EpisodeCache>) -> Result<Self> {
        if cfg.window == 0 || cfg.batch_size == 0 {
            return Err(DataError::Invalid(
                "window and batch size must be at least 1".into(),
            ));
        }
        let shapes = dataset_shapes(ds)?;
        let steps: Vec<u32> = ds.episodes().iter().map(|e| e.meta.num_steps).collect();
        let mut cumulative = Vec::with_capacity(steps.len());
        let mut total = 0u64;
        for &s in &steps {
            total += s as u64;
            cumulative.push(total);
        }
        let mut by_task: std::collections::HashMap<&str, Vec<u32>> = Default::default();
        for (i, e) in ds.episodes().iter().enumerate() {
            by_task
                .entry(e.meta.info.task.as_str())
                .or_default()
                .push(i as u32);
        }
        let by_task: std::collections::HashMap<&str, Arc<Vec<u32>>> =
            by_task.into_iter().map(|(k, v)| (k, Arc::new(v))).collect();
        let same_task = ds
            .episodes()
            .iter()
            .map(|e| by_task[e.meta.info.task.as_str()].clone())
            .collect();
        Ok(WindowSampler {
            paths: (0..ds.len()).map(|i| ds.path_of(i)).collect(),
            cfg,
            steps,
            cumulative,
            same_task,
            shapes,
            cache,
        })
    }

    pub fn config(&self) -> &SamplerConfig {
        &self.cfg
    }
    pub fn shapes(&self) -> &DatasetShapes {
        &self.shapes
    }
    pub fn cache(&self) -> &Arc<EpisodeCache> {
        &self.cache
    }
    pub fn num_episodes(&self) -> usize {
        self.steps.len()
    }

    /// (episode, window end) pairs of batch `index`, without loading anything.
    pub fn draw(&self, index: u64) -> Vec<(u32, u32, Option<u32>)> {
        let mut rng = ChaCha8Rng::seed_from_u64(self.cfg.seed);
        rng.set_stream(index);
        let total = *self.cumulative.last().expect("dataset is never empty");
        (0..self.cfg.batch_size)
            .map(|_| {
                let r = rng.gen_range(0..total);
                let ep = self.cumulative.partition_point(|&c| c <= r);
                let end = rng.gen_range(1..=self.steps[ep]);
                let goal_ep = match self.cfg.goal {
                    GoalSource::SameEpisode => None,
                    GoalSource::OtherEpisode => {
                        let peers = &self.same_task[ep];
                        if peers.len() < 2 {
                            None
                        } else {
                            let mut g = peers[rng.gen_range(0..peers.len() - 1)];
                            if g == ep as u32 {
                                g = *peers.last().expect("non-empty");
                            }
                            Some(g)
                        }
                    }
                };
                (ep as u32, end, goal_ep)
            })
            .collect()
    }

    /// Batch `index`: a pure function of the seed and the index.
    pub fn batch(&self, index: u64) -> Result<Batch> {
        let (b, w) = (self.cfg.batch_size, self.cfg.window);
        let s = &self.shapes;
        let mut out = Batch {
            batch_size: b,
            window: w,
            cameras: s.cameras.clone(),
            frames: s
                .cameras
                .iter()
                .map(|c| vec![0u8; b * w * c.frame_bytes()])
                .collect(),
            goals: s
                .cameras
                .iter()
                .map(|c| vec![0u8; b * c.frame_bytes()])
                .collect(),
            proprio_dim: s.proprio_dim,
            proprio: vec![0.0; b * w * s.proprio_dim],
            action_dim: s.action_dim,
            action: vec![0.0; b * w * s.action_dim],
            present: Vec::with_capacity(b),
            valid: vec![false; b * w],
            timestep: vec![0; b * w],
            episode: Vec::with_capacity(b),
            end: Vec::with_capacity(b),
            goal_episode: Vec::with_capacity(b),
        };
        for (i, (ep, end, goal_ep)) in self.draw(index).into_iter().enumerate() {
            let data = self.cache.get(ep as usize, &self.paths[ep as usize])?;
            let goal_data = match goal_ep {
                Some(g) => self.cache.get(g as usize, &self.paths[g as usize])?,
                None => data.clone(),
            };
            self.fill(&mut out, i, &data, &goal_data, end as usize);
            out.present.push(data.meta.has);
            out.episode.push(ep);
            out.end.push(end);
            out.goal_episode.push(goal_ep.unwrap_or(ep));
        }
        Ok(out)
    }

    fn fill(&self, out: &mut Batch, i: usize, data: &EpisodeData, goal: &EpisodeData, end: usize) {
        let w = out.window;
        let start = end.saturating_sub(w);
        let len = end - start;
        let pad = w - len;
        for k in 0..len {
            out.valid[i * w + pad + k] = true;
            out.timestep[i * w + pad + k] = (start + k) as u32;
        }
        if data.meta.has.video {
            for (c, cam) in out.cameras.iter().enumerate() {
                let n = cam.frame_bytes();
                let dst = &mut out.frames[c][(i * w + pad) * n..(i * w + w) * n];
                dst.copy_from_slice(&data.frames[c][start * n..end * n]);
            }
        }
        if goal.meta.has.video {
            for (c, cam) in out.cameras.iter().enumerate() {
                let n = cam.frame_bytes();
                out.goals[c][i * n..(i + 1) * n].copy_from_slice(goal_frame(goal, c));
            }
        }
        for (dim, src, dst) in [
            (out.proprio_dim, &data.proprio, &mut out.proprio),
            (out.action_dim, &data.action, &mut out.action),
        ] {
            if let Some(src) = src {
                dst[(i * w + pad) * dim..(i * w + w) * dim]
                    .copy_from_slice(&src[start * dim..end * dim]);
            }
        }
    }
}

/// The goal frame of camera `cam`: stored goal, else first-success frame, else last frame.
pub fn goal_frame(data: &EpisodeData, cam: usize) -> &[u8] {
    if let Some(g) = &data.goals[cam] {
        return g;
    }
    let t = data
        .meta
        .first_success_step
        .map_or(data.num_steps() - 1, |s| s as usize);
    data.frame(cam, t)
}

/// Assembles batches on worker threads, ahead of the trainer, delivered in index order.
pub struct Loader {
    receivers: Vec<Receiver<Result<Batch>>>,
    start: u64,
    next: u64,
    workers: Vec<std::thread::JoinHandle<()>>,
}

impl Loader {
    /// Batches `start, start+1, ...` from `threads` workers with `prefetch` batches queued each.
    pub fn new(sampler: Arc<WindowSampler>, start: u64, threads: usize, prefetch: usize) -> Self {
        let threads = threads.max(1);
        let mut receivers = Vec::new();
        let mut workers = Vec::new();
        for t in 0..threads {
            let (tx, rx) = sync_channel(prefetch.max(1));
            let s = sampler.clone();
            workers.push(
                std::thread::Builder::new()
                    .name(format!("heetr-loader-{t}"))
                    .spawn(move || {
                        let mut index = start + t as u64;
                        loop {
                            let batch = s.batch(index);
                            let failed = batch.is_err();
                            if tx.send(batch).is_err() || failed {
                                return;
                            }
                            index += threads as u64;
                        }
                    })
                    .expect("spawn loader thread"),
            );
            receivers.push(rx);
        }
        Loader {
            receivers,
            start,
            next: start,
            workers,
        }
    }

    /// The next batch in order. Errors (a file that went bad mid-run) are passed through.
    pub fn next_batch(&mut self) -> Result<Batch> {
        let k = ((self.next - self.start) % self.receivers.len() as u64) as usize;
        self.next += 1;
        self.receivers[k].recv().map_err(|_| {
            DataError::Invalid("a loader thread stopped after an earlier error".into())
        })?
    }
}

impl Drop for Loader {
    fn drop(&mut self) {
        // Dropping the receivers makes each worker's next send fail, so it exits.
        self.receivers.clear();
        for w in self.workers.drain(..) {
            let _ = w.join();
        }
    }
}
