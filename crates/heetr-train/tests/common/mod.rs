//! Shared fixtures: tiny synthetic MS and MD datasets and a tiny config, so every test trains in
//! seconds in the dev profile.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

use heetr_train::synthetic::{write_dataset, SyntheticSpec};
use heetr_train::{Mode, Quiet, Run, RunRequest, Summary};

pub struct Fixture {
    pub dir: tempfile::TempDir,
}

impl Fixture {
    /// `ms/` (video + proprio + action) and `md/` (video only) under a temp dir.
    pub fn new() -> Self {
        let dir = tempfile::tempdir().unwrap();
        write_dataset(
            &dir.path().join("ms"),
            &SyntheticSpec {
                episodes: 6,
                seed: 1,
                ..Default::default()
            },
        )
        .unwrap();
        write_dataset(
            &dir.path().join("md"),
            &SyntheticSpec {
                episodes: 6,
                proprio_dim: 0,
                action_dim: 0,
                seed: 2,
                ..Default::default()
            },
        )
        .unwrap();
        Self { dir }
    }

    pub fn path(&self, p: &str) -> PathBuf {
        self.dir.path().join(p)
    }

    /// Writes `text` as a config file and returns its path.
    pub fn config(&self, name: &str, text: &str) -> PathBuf {
        let p = self.path(name);
        std::fs::write(&p, text).unwrap();
        p
    }

    /// The tiny heteromodal config over this fixture's datasets.
    pub fn tiny(&self) -> String {
        tiny_config(&self.path("ms"), &self.path("md"))
    }
}

pub fn tiny_model() -> &'static str {
    r#"
[model]
cameras = ["corner"]
image_size = 16
crop_size = 14
encoder = "small"
norm = "none"
keypoints = 8
feature_dim = 16
proprio_dim = 4
action_dim = 2
window = 6
width = 32
heads = 2
layers = 2
dropout = 0.1
embedding_dropout = 0.1
"#
}

pub fn tiny_config(ms: &Path, md: &Path) -> String {
    format!(
        r#"{}
[[datasets]]
name = "md"
path = "{}"
probability = 0.3
losses = {{ video = {{ weight = 1.0, k = 1 }} }}

[[datasets]]
name = "ms"
path = "{}"
probability = 0.7
losses = {{ action = 1.0, video = {{ weight = 1.0, k = 1 }} }}

[train]
steps = 12
batch_size = 4
lr = 3e-3
warmup_steps = 4
seed = 5
checkpoint_every = 4
keep_last = 5
validate_every = 4
validation_batches = 1
health_every = 4
health_windows = 2
loader_threads = 1
cache_bytes = 67108864
"#,
        tiny_model(),
        md.display(),
        ms.display()
    )
}

pub fn request(mode: Mode, config: Option<PathBuf>, out: PathBuf, sets: &[&str]) -> RunRequest {
    RunRequest {
        mode,
        config,
        overrides: sets.iter().map(|s| s.to_string()).collect(),
        init: None,
        out,
        resume: false,
    }
}

/// burn-flex keeps one RNG per process: tests that train, or build or load a model (which draws
/// initial weights before loading), in parallel threads would draw from each other's stream.
/// Every such test holds this lock for its whole body.
pub fn serial() -> std::sync::MutexGuard<'static, ()> {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    LOCK.lock().unwrap_or_else(|e| e.into_inner())
}

/// Prepares and trains; the caller holds [`serial`].
pub fn train(req: &RunRequest) -> Summary {
    Run::prepare(req).unwrap().train(&mut Quiet).unwrap()
}

/// The metrics lines with the timing fields removed (they differ from run to run).
pub fn metrics_without_timing(run: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(run.join("metrics.jsonl"))
        .unwrap()
        .lines()
        .map(|l| {
            let mut v: serde_json::Value = serde_json::from_str(l).unwrap();
            let o = v.as_object_mut().unwrap();
            for k in ["windows_per_s", "data_s", "model_s"] {
                o.remove(k);
            }
            v
        })
        .collect()
}

pub fn train_records(run: &Path) -> Vec<serde_json::Value> {
    metrics_without_timing(run)
        .into_iter()
        .filter(|v| v["kind"] == "train")
        .collect()
}
