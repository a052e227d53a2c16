//! The run directory: everything a resumed run needs, nothing else.
//!
//! ```text
//! <out>/config.toml                      the config as resolved (every default, the model, init)
//! <out>/run.json                         {"kind": "pretrain" | "finetune"}
//! <out>/metrics.jsonl                    one JSON object per line (see `metrics`)
//! <out>/checkpoints/step-000250/         model.safetensors + config.json (heetr-core's format,
//!                                        loadable by `heetr finetune --init`, param_ids.json),
//!                                        optimizer.bpk + optimizer.json (heetr-core's AdamW
//!                                        state), state.json (step, best validation loss)
//! <out>/checkpoints/best/                the same, at the lowest validation loss
//! <out>/loss.png                         loss curves, written at the end
//! ```
//! A checkpoint is written into `checkpoints/.tmp-*` and renamed into place, so a kill at any
//! moment leaves either the old checkpoint or the new one.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::error::{Result, TrainError};
use crate::health::CollapseMonitor;

/// Resolved config file name.
pub const CONFIG: &str = "config.toml";
/// Run kind file name.
pub const RUN: &str = "run.json";
/// Metrics file name.
pub const METRICS: &str = "metrics.jsonl";
/// Loss-curve image.
pub const PLOT: &str = "loss.png";
/// Trainer state inside a checkpoint.
pub const STATE: &str = "state.json";

/// What a checkpoint knows besides the weights.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TrainState {
    /// Optimizer steps taken.
    pub step: u64,
    /// Lowest validation loss so far and its step.
    pub best: Option<(f64, u64)>,
    /// Collapse monitor state.
    pub collapse: CollapseMonitor,
}

/// A run directory.
#[derive(Debug, Clone)]
pub struct RunDir {
    /// Its path.
    pub root: PathBuf,
}

fn io(p: &Path) -> impl FnOnce(std::io::Error) -> TrainError + '_ {
    move |source| TrainError::Io {
        path: p.to_path_buf(),
        source,
    }
}

impl RunDir {
    /// Wraps a path (nothing is created).
    pub fn new(root: impl Into<PathBuf>) -> Self {
        Self { root: root.into() }
    }

    /// `<root>/<name>`.
    pub fn path(&self, name: &str) -> PathBuf {
        self.root.join(name)
    }

    /// `<root>/checkpoints`.
    pub fn checkpoints(&self) -> PathBuf {
        self.root.join(heetr_core::checkpoint::RUN_CHECKPOINTS)
    }

    /// The directory of step `step`'s checkpoint.
    pub fn step_dir(&self, step: u64) -> PathBuf {
        let prefix = heetr_core::checkpoint::STEP_PREFIX;
        self.checkpoints().join(format!("{prefix}{step:06}"))
    }

    /// The best checkpoint's directory.
    pub fn best_dir(&self) -> PathBuf {
        self.checkpoints().join(heetr_core::checkpoint::BEST)
    }

    /// True when the directory already holds a run (a resolved config).
    pub fn has_run(&self) -> bool {
        self.path(CONFIG).is_file()
    }

    /// Creates the directories and removes leftovers of an interrupted checkpoint write.
    pub fn prepare(&self) -> Result<()> {
        let c = self.checkpoints();
        std::fs::create_dir_all(&c).map_err(io(&c))?;
        for e in std::fs::read_dir(&c).map_err(io(&c))?.flatten() {
            let n = e.file_name().to_string_lossy().to_string();
            if let Some(orig) = n.strip_prefix(".old-") {
                // Killed between parking the old checkpoint and moving the new one in.
                if !c.join(orig).exists() {
                    std::fs::rename(e.path(), c.join(orig)).map_err(io(&c))?;
                    continue;
                }
            }
            if n.starts_with(".tmp-") || n.starts_with(".old-") {
                let _ = std::fs::remove_dir_all(e.path());
            }
        }
        Ok(())
    }

    /// Resumable step checkpoints on disk (with the trainer state), oldest first.
    pub fn step_checkpoints(&self) -> Vec<(u64, PathBuf)> {
        let mut v: Vec<(u64, PathBuf)> = std::fs::read_dir(self.checkpoints())
            .into_iter()
            .flatten()
            .flatten()
            .filter_map(|e| {
                let n = e.file_name().to_string_lossy().to_string();
                let s = n
                    .strip_prefix(heetr_core::checkpoint::STEP_PREFIX)?
                    .parse()
                    .ok()?;
                e.path().join(STATE).is_file().then(|| (s, e.path()))
            })
            .collect();
        v.sort();
        v
    }

    /// The newest complete checkpoint.
    pub fn last_checkpoint(&self) -> Option<(u64, PathBuf)> {
        self.step_checkpoints().pop()
    }

    /// Writes a checkpoint directory atomically at `dest`: `fill` writes the files into a
    /// temporary directory, which is then renamed over `dest`.
    pub fn write_checkpoint(
        &self,
        dest: &Path,
        fill: impl FnOnce(&Path) -> Result<()>,
    ) -> Result<()> {
        let c = self.checkpoints();
        let name = dest
            .file_name()
            .map(|n| n.to_string_lossy().to_string())
            .unwrap_or_default();
        let tmp = c.join(format!(".tmp-{name}"));
        if tmp.exists() {
            std::fs::remove_dir_all(&tmp).map_err(io(&tmp))?;
        }
        std::fs::create_dir_all(&tmp).map_err(io(&tmp))?;
        fill(&tmp)?;
        for e in std::fs::read_dir(&tmp).map_err(io(&tmp))?.flatten() {
            if let Ok(f) = std::fs::File::open(e.path()) {
                let _ = f.sync_all();
            }
        }
        if dest.exists() {
            // Never a moment without a checkpoint at `dest`: park the old one, then swap.
            let old = c.join(format!(".old-{name}"));
            let _ = std::fs::remove_dir_all(&old);
            std::fs::rename(dest, &old).map_err(io(dest))?;
            std::fs::rename(&tmp, dest).map_err(io(&tmp))?;
            let _ = std::fs::remove_dir_all(&old);
        } else {
            std::fs::rename(&tmp, dest).map_err(io(&tmp))?;
        }
        if let Ok(d) = std::fs::File::open(&c) {
            let _ = d.sync_all();
        }
        Ok(())
    }

    /// Keeps the newest `keep` step checkpoints.
    pub fn prune(&self, keep: usize) -> Result<()> {
        let all = self.step_checkpoints();
        let n = all.len().saturating_sub(keep);
        for (_, p) in all.into_iter().take(n) {
            std::fs::remove_dir_all(&p).map_err(io(&p))?;
        }
        Ok(())
    }

    /// Reads a checkpoint's trainer state.
    pub fn read_state(dir: &Path) -> Result<TrainState> {
        let p = dir.join(STATE);
        let bytes = std::fs::read(&p).map_err(io(&p))?;
        serde_json::from_slice(&bytes).map_err(|e| TrainError::RunDir {
            path: p.clone(),
            msg: format!("unreadable trainer state: {e}"),
        })
    }

    /// Keeps only the metrics lines of steps <= `step` (what the checkpoint being resumed saw).
    pub fn truncate_metrics(&self, step: u64) -> Result<()> {
        let p = self.path(METRICS);
        let Ok(text) = std::fs::read_to_string(&p) else {
            return Ok(());
        };
        let mut keep = String::new();
        for line in text.lines() {
            let s = serde_json::from_str::<serde_json::Value>(line)
                .ok()
                .and_then(|v| v.get("step").and_then(|s| s.as_u64()));
            match s {
                Some(s) if s <= step => {
                    keep.push_str(line);
                    keep.push('\n');
                }
                _ => {}
            }
        }
        heetr_data::write_atomic(&p, keep.as_bytes())?;
        Ok(())
    }
}

/// Resolves `--init`: a checkpoint directory, a file in one, or a run directory (its best
/// checkpoint, else its last).
pub fn resolve_init(path: &Path) -> Result<PathBuf> {
    use heetr_core::checkpoint::{choose, Pick};
    choose(path, Pick::BestElseLast)
        .map(|c| c.dir)
        .map_err(|e| TrainError::Config {
            field: "init".into(),
            msg: e.to_string(),
        })
}
