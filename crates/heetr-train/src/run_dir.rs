//! The run directory: everything a resumed run needs, nothing else.
//!
//! ```text
//! <out>/config.toml                      the config as resolved (every default, the model, init)
//! <out>/run.json                         {"kind": "pretrain" | "finetune", "init": InitRecord,
//!                                        "machine": `machine()`}
//! <out>/data.json                        the episodes used, per dataset and task (`data::DataReport`)
//! <out>/metrics.jsonl                    one JSON object per line (see `metrics`)
//! <out>/checkpoints/step-000250/         model.safetensors + config.json (heetr-core's format,
//!                                        loadable by `heetr finetune --init`, param_ids.json),
//!                                        optimizer.bpk + optimizer.json (heetr-core's AdamW
//!                                        state), state.json (step, best validation score)
//! <out>/checkpoints/best/                the same, at the lowest validation score by
//!                                        `train.best_metric` (default: the action loss)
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

/// What a run's floats depend on besides its seed and config: the CPU (the matmul library picks
/// its kernel by SIMD feature and its blocking by cache size, so two machines round differently
/// and, over hundreds of steps, train different weights from the same seed) and the threads.
/// Same machine, same record: the same bits.
pub fn machine() -> serde_json::Value {
    let info = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let field = |name: &str| {
        info.lines()
            .find(|l| l.starts_with(name))
            .and_then(|l| l.split_once(':'))
            .map(|(_, v)| v.trim().to_string())
    };
    #[allow(unused_mut)]
    let mut simd: Vec<&str> = Vec::new();
    #[cfg(target_arch = "x86_64")]
    for (name, has) in [
        ("avx2", std::arch::is_x86_feature_detected!("avx2")),
        ("fma", std::arch::is_x86_feature_detected!("fma")),
        ("avx512f", std::arch::is_x86_feature_detected!("avx512f")),
    ] {
        if has {
            simd.push(name);
        }
    }
    let threads = std::env::var("RAYON_NUM_THREADS")
        .ok()
        .and_then(|v| v.parse::<usize>().ok())
        .filter(|&n| n > 0)
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    serde_json::json!({
        "cpu": field("model name"),
        "cache": field("cache size"),
        "arch": std::env::consts::ARCH,
        "simd": simd,
        "threads": threads,
        "heetr": env!("CARGO_PKG_VERSION"),
    })
}

/// What a checkpoint knows besides the weights.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TrainState {
    /// Optimizer steps taken.
    pub step: u64,
    /// Lowest validation score so far (by `best_metric`) and its step.
    pub best: Option<(f64, u64)>,
    /// The metric `best` was chosen by; absent in runs made before `train.best_metric`
    /// (they chose by the validation total).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub best_metric: Option<BestMetric>,
    /// Collapse monitor state.
    pub collapse: CollapseMonitor,
}

/// `train.best_metric`: which validation number picks `checkpoints/best`, and so the checkpoint
/// that `heetr finetune --init RUN` and `heetr eval --best` take.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BestMetric {
    /// The action validation loss: the p_D-weighted mean of L_A over the datasets with an
    /// action loss (what the policy is for; the total when no dataset has one). Default.
    #[default]
    Action,
    /// The validation total, sum over D of p_D * sum of λ L (the video loss included, which can
    /// favour early checkpoints whose image embeddings are easy to predict).
    Total,
}

impl BestMetric {
    /// `action` or `total`.
    pub fn name(self) -> &'static str {
        match self {
            BestMetric::Action => "action",
            BestMetric::Total => "total",
        }
    }

    /// The score a validation is ranked by (lower is better), and the metric it really is:
    /// `Action` falls back to `Total` when no dataset has an action loss. `per` holds the
    /// validation losses by metrics key (`<dataset>/action`), `datasets` each dataset's name, p_D
    /// and whether it has an action loss.
    pub fn score(
        self,
        per: &serde_json::Map<String, serde_json::Value>,
        datasets: &[(String, f64, bool)],
        total: f64,
    ) -> (f64, BestMetric) {
        if self == BestMetric::Action {
            let (mut sum, mut weight) = (0.0, 0.0);
            for (name, p, has_action) in datasets {
                if let (true, Some(v)) = (
                    *has_action,
                    per.get(&format!("{name}/action")).and_then(|v| v.as_f64()),
                ) {
                    sum += p * v;
                    weight += p;
                }
            }
            if weight > 0.0 {
                return (sum / weight, BestMetric::Action);
            }
        }
        (total, BestMetric::Total)
    }
}

/// How a fine-tuning run's `init` checkpoint was chosen, from the checkpoint itself: written to
/// `run.json` (`init`) and printed by `heetr finetune`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InitRecord {
    /// The checkpoint directory.
    pub checkpoint: PathBuf,
    /// `best` (the run's `checkpoints/best`) or `step` (a step checkpoint: given as such, or the
    /// newest of a run without `best`).
    pub chosen_as: String,
    /// The step it was saved at (from its `state.json`; absent for a bare model checkpoint).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub step: Option<u64>,
    /// For `best`: the metric it is best by (`total` for runs made before `train.best_metric`)
    /// and its validation value.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub best_metric: Option<BestMetric>,
    /// See `best_metric`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub best_value: Option<f64>,
}

impl InitRecord {
    /// Reads what `ckpt` (a resolved checkpoint directory) says about itself.
    pub fn of(ckpt: &Path) -> Self {
        let state = RunDir::read_state(ckpt).ok();
        let is_best = ckpt
            .file_name()
            .is_some_and(|n| n == heetr_core::checkpoint::BEST);
        let best = state.as_ref().filter(|_| is_best).and_then(|s| {
            s.best
                .map(|(v, _)| (s.best_metric.unwrap_or(BestMetric::Total), v))
        });
        InitRecord {
            checkpoint: ckpt.to_path_buf(),
            chosen_as: if is_best { "best" } else { "step" }.into(),
            step: state.as_ref().map(|s| s.step),
            best_metric: best.map(|b| b.0),
            best_value: best.map(|b| b.1),
        }
    }
}

impl std::fmt::Display for InitRecord {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}", self.checkpoint.display())?;
        match (self.best_metric, self.best_value, self.step) {
            (Some(m), Some(v), step) => {
                write!(f, " (best by validation {} loss {v:.5}", m.name())?;
                if let Some(s) = step {
                    write!(f, " at step {s}")?;
                }
                write!(f, ")")
            }
            (_, _, Some(s)) if self.chosen_as == "best" => write!(f, " (best, step {s})"),
            (_, _, Some(s)) => write!(f, " (step {s})"),
            _ => Ok(()),
        }
    }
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

    /// The step checkpoints on disk, oldest first, complete by heetr-core's one rule
    /// ([`heetr_core::checkpoint::step_checkpoints`]: config and weights; the trainer writes each
    /// atomically, its state included): the same list eval and `--init` choose from.
    pub fn step_checkpoints(&self) -> Vec<(u64, PathBuf)> {
        heetr_core::checkpoint::step_checkpoints(&self.root)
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
/// checkpoint by the pretraining run's `train.best_metric`, else its last).
pub fn resolve_init(path: &Path) -> Result<PathBuf> {
    use heetr_core::checkpoint::{choose, Pick};
    choose(path, Pick::BestElseLast)
        .map(|c| c.dir)
        .map_err(|e| TrainError::Config {
            field: "init".into(),
            msg: e.to_string(),
        })
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::{json, Map, Value};

    fn per(v: Value) -> Map<String, Value> {
        v.as_object().unwrap().clone()
    }

    /// Resume (`last_checkpoint`) and eval (`choose(.., Pick::Last)`) take the same checkpoint:
    /// the newest with config and weights, whatever else a step directory holds.
    #[test]
    fn resume_and_eval_agree_on_the_last_checkpoint() {
        use heetr_core::checkpoint::{choose, Pick, CONFIG_FILE, WEIGHTS_FILE};
        let tmp = tempfile::tempdir().unwrap();
        let run = RunDir::new(tmp.path());
        let full: &[&str] = &[CONFIG_FILE, WEIGHTS_FILE, STATE];
        for (step, files) in [(10, full), (20, &[STATE][..]), (30, &[CONFIG_FILE][..])] {
            let d = run.step_dir(step);
            std::fs::create_dir_all(&d).unwrap();
            for f in files {
                std::fs::write(d.join(f), b"{}").unwrap();
            }
        }
        let (step, dir) = run.last_checkpoint().unwrap();
        assert_eq!(step, 10);
        assert_eq!(choose(tmp.path(), Pick::Last).unwrap().dir, dir);
        assert_eq!(run.step_checkpoints().len(), 1);
    }

    #[test]
    fn best_metric_ranks_by_the_action_loss_unless_told_or_there_is_none() {
        let ds = [
            ("md".to_string(), 0.3, false),
            ("ms".to_string(), 0.7, true),
        ];
        // An early checkpoint: low video loss, blind actions; a later one: the reverse.
        let early = per(json!({"md/video": 0.01, "ms/action": 0.40, "ms/video": 0.01}));
        let late = per(json!({"md/video": 0.90, "ms/action": 0.10, "ms/video": 0.90}));
        let (te, tl) = (0.3 * 0.01 + 0.7 * 0.41, 0.3 * 0.9 + 0.7 * 1.0);
        let a = BestMetric::Action;
        let close = |(x, m): (f64, BestMetric), (y, n): (f64, BestMetric)| {
            assert!((x - y).abs() < 1e-12 && m == n, "{x} {m:?} vs {y} {n:?}")
        };
        close(a.score(&early, &ds, te), (0.40, BestMetric::Action));
        close(a.score(&late, &ds, tl), (0.10, BestMetric::Action));
        assert!(a.score(&late, &ds, tl).0 < a.score(&early, &ds, te).0);
        let t = BestMetric::Total;
        assert!(t.score(&early, &ds, te).0 < t.score(&late, &ds, tl).0);
        assert_eq!(t.score(&late, &ds, tl).1, BestMetric::Total);
        // p_D-weighted mean over the datasets with an action loss.
        let two = [("a".to_string(), 0.25, true), ("b".to_string(), 0.75, true)];
        let p = per(json!({"a/action": 1.0, "b/action": 3.0}));
        close(a.score(&p, &two, 9.0), (2.5, BestMetric::Action));
        // No action loss anywhere: the total, and it says so.
        let video_only = [("md".to_string(), 1.0, false)];
        let p = per(json!({"md/video": 0.2}));
        assert_eq!(a.score(&p, &video_only, 0.2), (0.2, BestMetric::Total));
        // The config spelling.
        #[derive(Deserialize)]
        struct K {
            m: BestMetric,
        }
        let k: K = toml::from_str("m = \"total\"").unwrap();
        assert_eq!(k.m, BestMetric::Total);
        assert!(toml::from_str::<K>("m = \"video\"").is_err());
    }

    #[test]
    fn init_record_says_how_the_checkpoint_was_chosen() {
        let t = tempfile::tempdir().unwrap();
        let run = RunDir::new(t.path());
        let write = |dir: &Path, st: &TrainState| {
            std::fs::create_dir_all(dir).unwrap();
            std::fs::write(dir.join(STATE), serde_json::to_vec(st).unwrap()).unwrap();
        };
        let st = |metric| TrainState {
            step: 500,
            best: Some((0.0123, 500)),
            best_metric: metric,
            collapse: CollapseMonitor::default(),
        };
        write(&run.best_dir(), &st(Some(BestMetric::Action)));
        let r = InitRecord::of(&run.best_dir());
        assert_eq!(
            (r.chosen_as.as_str(), r.step, r.best_metric),
            ("best", Some(500), Some(BestMetric::Action))
        );
        assert!(
            r.to_string()
                .ends_with("(best by validation action loss 0.01230 at step 500)"),
            "{r}"
        );
        // A run from before train.best_metric chose by the total.
        write(&run.best_dir(), &st(None));
        assert_eq!(
            InitRecord::of(&run.best_dir()).best_metric,
            Some(BestMetric::Total)
        );
        write(&run.step_dir(600), &st(Some(BestMetric::Action)));
        let r = InitRecord::of(&run.step_dir(600));
        assert_eq!((r.chosen_as.as_str(), r.best_metric), ("step", None));
        assert!(r.to_string().ends_with("(step 500)"), "{r}");
    }
}
