//! The training configuration: one TOML file, typed, unknown keys rejected, every default
//! documented here. Defaults are PLEX's (`plex-code-facts.md` 4.4) and the paper's (section 3).
//!
//! ```toml
//! init = "runs/pre/checkpoints/step-003750"   # finetune only (set by `--init`)
//!
//! [model]                  # heetr_core::ModelConfig; omitted in finetune (taken from `init`)
//! cameras = ["corner"]
//! window = 30              # W, the window length of every dataset's sampler
//!
//! [[datasets]]
//! name = "md"              # metrics key; default: the directory name
//! path = "data/metaworld/md-pretrain"
//! probability = 0.3        # p_D; all p_D sum to 1
//! goal = "same-episode"    # or "other-episode"
//! losses = { video = { weight = 1.0, k = 1 } }
//! filter = { tasks = [], shortest = 10 }   # heetr_data::Filter
//!
//! [train]
//! steps = 3750
//! batch_size = 256
//!
//! [freeze]
//! transformer = "all-but-last-1"
//! ```
//!
//! `--set key=value` overrides apply to the parsed TOML tree before it is typed, so they are
//! checked exactly like the file (`train.steps=10`, `datasets.0.probability=0.5`).

use std::path::PathBuf;

use heetr_core::{Group, ModelConfig, OptimConfig};
use heetr_data::sampler::GoalSource;
use heetr_data::Filter;
use serde::{Deserialize, Serialize};

use crate::error::{Result, TrainError};

/// The whole file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// Checkpoint to start from (a checkpoint directory, or a run directory: its best checkpoint,
    /// else its last). Required by `heetr finetune` (`--init`), absent for pretraining from scratch.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub init: Option<PathBuf>,
    /// The model. Default: `ModelConfig::default()` (PLEX: ResNet-18, width 256, 3 blocks, W=30).
    /// With `init`, the checkpoint's config is used; a `[model]` given as well must equal it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub model: Option<ModelConfig>,
    /// The datasets D with their p_D and losses. At least one.
    pub datasets: Vec<DatasetConfig>,
    /// Optimisation and run cadence.
    #[serde(default)]
    pub train: TrainConfig,
    /// Which parameter groups are frozen. Default: nothing frozen.
    #[serde(default)]
    pub freeze: FreezeConfig,
}

/// One dataset D (paper section 2: M_D, L_D, p_D).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DatasetConfig {
    /// Name used in metrics keys (`<name>/action`). Default: the directory's name.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// Dataset directory (episodes + manifest), relative to the current directory.
    pub path: PathBuf,
    /// p_D: the probability that a step draws its batch from this dataset. Default 1.0 (one
    /// dataset); with several, all must be given and sum to 1.
    #[serde(default = "one")]
    pub probability: f64,
    /// The losses L_D with their weights λ. At least one.
    pub losses: LossesConfig,
    /// Which episodes to use. Default: all.
    #[serde(default)]
    pub filter: Filter,
    /// Where each window's goal image comes from. Default `same-episode`.
    #[serde(default)]
    pub goal: GoalSource,
    /// Validation data for this dataset (another directory, e.g. held-out seeds). Default: none;
    /// then validation uses fixed batches of the training episodes (a de-noised training loss).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub validation: Option<ValidationSet>,
}

fn one() -> f64 {
    1.0
}

/// A validation dataset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ValidationSet {
    /// Dataset directory.
    pub path: PathBuf,
    /// Which episodes. Default: all.
    #[serde(default)]
    pub filter: Filter,
}

/// L_D: each loss present is computed on this dataset's batches, weighted by its λ.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LossesConfig {
    /// λ_A of the action MSE L_A (needs actions). Absent: no action loss.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub action: Option<f64>,
    /// L_V^(k), the image-embedding prediction loss (needs video). Absent: no video loss.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub video: Option<VideoLoss>,
}

/// λ_V and k of L_V^(k).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VideoLoss {
    /// λ_V. Default 1.0.
    #[serde(default = "one")]
    pub weight: f64,
    /// k: predict the embedding k steps ahead. Default 1 (PLEX). Must be < window.
    #[serde(default = "one_usize")]
    pub k: usize,
}

fn one_usize() -> usize {
    1
}

/// `[train]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    /// Optimizer steps in all. Default 3750 (the paper: 15 epochs of 250 batches).
    pub steps: usize,
    /// Windows per batch. Default 256.
    pub batch_size: usize,
    /// Peak learning rate. Default 5e-4.
    pub lr: f64,
    /// Linear warm-up steps, then constant: lr * min((step+1)/warmup, 1). Default 200.
    pub warmup_steps: usize,
    /// AdamW decoupled weight decay. Default 1e-5.
    pub weight_decay: f64,
    /// Global gradient-norm clip; 0 turns clipping off. Default 0.25.
    pub grad_clip: f64,
    /// Adam beta1 / beta2 / epsilon. Defaults (PyTorch): 0.9, 0.999, 1e-8.
    pub beta1: f64,
    /// See `beta1`.
    pub beta2: f64,
    /// See `beta1`.
    pub eps: f64,
    /// Seed of everything: weights, the p_D draws, the samplers, crops and dropout. Default 0.
    pub seed: u64,
    /// Detach the L_V target (PLEX); `false` lets L_V pull the encoder (collapse-prone). Default true.
    pub stop_grad: bool,
    /// A tracing line every this many steps (metrics.jsonl always has every step). Default 50.
    pub log_every: usize,
    /// Checkpoint every this many steps (and always at the last step). Default 250.
    pub checkpoint_every: usize,
    /// Keep the last K step checkpoints (plus `best`). Default 3.
    pub keep_last: usize,
    /// Validate every this many steps (and at the last step); 0 = never. Default 250.
    pub validate_every: usize,
    /// Batches per dataset in each validation. Default 4.
    pub validation_batches: usize,
    /// Which validation number picks `checkpoints/best` (`--init RUN`, `eval --best`): `"action"`
    /// (the action loss; the total when no dataset has one) or `"total"`. Default `"action"`.
    pub best_metric: crate::run_dir::BestMetric,
    /// Effective rank of image embeddings every this many steps; 0 = never. Default 250.
    pub health_every: usize,
    /// Windows whose real frames feed the effective rank. Default 8.
    pub health_windows: usize,
    /// Warn of collapse when the effective rank falls below this fraction of its best so far.
    /// Default 0.5.
    pub health_drop: f64,
    /// Loader worker threads per dataset. Default 2.
    pub loader_threads: usize,
    /// Batches queued per loader thread. Default 2.
    pub prefetch: usize,
    /// Decoded-episode cache, bytes, shared out among the datasets by size. Default 4 GiB.
    pub cache_bytes: u64,
    /// Where the model trains: `cpu` (default), or `cuda[:N]`, `wgpu[:N]`, `vulkan[:N]` in a
    /// heetr built with that cargo feature (docs/TRAINING.md, "GPUs").
    pub device: String,
    /// With `freeze.encoder = true`: encode every frame and goal image of the datasets once, in
    /// inference mode, before the first step, and train on the cached embeddings (no effect
    /// while the encoder trains). `false` re-encodes every step (for an A/B). Default true.
    pub embedding_cache: bool,
    /// Random crops cached per image besides the centre crop: 0 trains on the centre crop
    /// (eval's crop); K > 0 caches K fixed random crops and each step draws one per image.
    /// Default 0 (docs/TRAINING.md, "Encoding each frame once"). At most 64.
    pub embedding_crops: usize,
    /// While the encoder trains: encode each distinct (episode, step) frame and goal of a batch
    /// once and share its embedding among the windows holding it; random crops are then drawn
    /// per distinct image. `false`: every window's frames are encoded separately. Default true.
    pub frame_dedup: bool,
}

impl Default for TrainConfig {
    fn default() -> Self {
        // The optimizer's defaults have one home, heetr-core's `OptimConfig`; the file keeps
        // them flat under [train] (so `train.lr=...` works) and `optim()` maps them back.
        let o = OptimConfig::default();
        Self {
            steps: 3750,
            batch_size: 256,
            lr: o.lr,
            warmup_steps: o.warmup_steps,
            weight_decay: o.weight_decay,
            grad_clip: o.clip_norm.unwrap_or(0.0),
            beta1: o.beta1,
            beta2: o.beta2,
            eps: o.eps,
            seed: 0,
            stop_grad: true,
            log_every: 50,
            checkpoint_every: 250,
            keep_last: 3,
            validate_every: 250,
            validation_batches: 4,
            best_metric: Default::default(),
            health_every: 250,
            health_windows: 8,
            health_drop: 0.5,
            loader_threads: 2,
            prefetch: 2,
            cache_bytes: 4 << 30,
            device: "cpu".into(),
            embedding_cache: true,
            embedding_crops: 0,
            frame_dedup: true,
        }
    }
}

impl TrainConfig {
    /// The optimizer settings.
    pub fn optim(&self) -> OptimConfig {
        OptimConfig {
            lr: self.lr,
            weight_decay: self.weight_decay,
            warmup_steps: self.warmup_steps,
            clip_norm: (self.grad_clip > 0.0).then_some(self.grad_clip),
            beta1: self.beta1,
            beta2: self.beta2,
            eps: self.eps,
        }
    }
}

/// How much of the transformer is frozen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum TransformerFreeze {
    /// Train it all (`"none"`).
    #[default]
    None,
    /// Freeze it all: goal projection, positions, input LN, blocks, final LN (`"all"`).
    All,
    /// Freeze all but the last N blocks and the final LN (`"all-but-last-N"`; PLEX's
    /// fine-tuning `last_block` is `all-but-last-1`).
    AllButLast(usize),
}

impl std::fmt::Display for TransformerFreeze {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::None => write!(f, "none"),
            Self::All => write!(f, "all"),
            Self::AllButLast(n) => write!(f, "all-but-last-{n}"),
        }
    }
}

impl std::str::FromStr for TransformerFreeze {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "none" => Ok(Self::None),
            "all" => Ok(Self::All),
            _ => s
                .strip_prefix("all-but-last-")
                .and_then(|n| n.parse().ok())
                .filter(|&n| n > 0)
                .map(Self::AllButLast)
                .ok_or_else(|| {
                    format!("`{s}`: expected \"none\", \"all\" or \"all-but-last-N\" (N >= 1)")
                }),
        }
    }
}

impl Serialize for TransformerFreeze {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        s.serialize_str(&self.to_string())
    }
}

impl<'de> Deserialize<'de> for TransformerFreeze {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        s.parse().map_err(serde::de::Error::custom)
    }
}

/// `[freeze]`: `true` freezes a group (no gradient, no update). Default: all `false`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FreezeConfig {
    /// Every camera's image encoder (trunk, keypoints, fc, camera-token projection).
    pub encoder: bool,
    /// The transformer: `"none"`, `"all"` or `"all-but-last-N"`.
    pub transformer: TransformerFreeze,
    /// Action and image-embedding heads.
    pub heads: bool,
    /// Missing-modality placeholder vectors.
    pub placeholders: bool,
    /// The proprio linear encoder.
    pub proprio_encoder: bool,
    /// The action linear encoder.
    pub action_encoder: bool,
}

impl FreezeConfig {
    /// Groups to freeze, then groups to unfreeze again (the last blocks), in order.
    pub fn plan(&self, cameras: &[String]) -> (Vec<Group>, Vec<Group>) {
        let mut frozen = Vec::new();
        let mut thawed = Vec::new();
        if self.encoder {
            frozen.extend(cameras.iter().cloned().map(Group::Encoder));
        }
        match self.transformer {
            TransformerFreeze::None => {}
            TransformerFreeze::All => frozen.push(Group::Transformer),
            TransformerFreeze::AllButLast(n) => {
                frozen.push(Group::Transformer);
                thawed.push(Group::TransformerLast(n));
            }
        }
        for (on, g) in [
            (self.heads, Group::Heads),
            (self.placeholders, Group::Placeholders),
            (self.proprio_encoder, Group::ProprioEncoder),
            (self.action_encoder, Group::ActionEncoder),
        ] {
            if on {
                frozen.push(g);
            }
        }
        (frozen, thawed)
    }

    /// True when nothing is frozen.
    pub fn is_empty(&self) -> bool {
        self == &Self::default()
    }
}

impl DatasetConfig {
    /// The metrics name: `name`, else the directory name.
    pub fn display_name(&self) -> String {
        self.name.clone().unwrap_or_else(|| {
            self.path
                .file_name()
                .map(|n| n.to_string_lossy().to_string())
                .unwrap_or_else(|| self.path.display().to_string())
        })
    }
}

/// Parses a TOML file's text, applies `--set` overrides, and types it.
pub fn parse(text: &str, origin: &str, overrides: &[String]) -> Result<Config> {
    let mut tree: toml::Value = toml::from_str(text).map_err(|e| TrainError::Config {
        field: origin.to_string(),
        msg: one_line(&e.to_string()),
    })?;
    for o in overrides {
        apply_override(&mut tree, o)?;
    }
    let cfg: Config = tree
        .try_into()
        .map_err(|e: toml::de::Error| TrainError::Config {
            field: origin.to_string(),
            msg: one_line(&e.to_string()),
        })?;
    if cfg.train.embedding_crops > MAX_EMBEDDING_CROPS {
        return Err(TrainError::Config {
            field: "train.embedding_crops".into(),
            msg: format!(
                "{} is over {MAX_EMBEDDING_CROPS}; each crop is another pass of the encoder over every frame",
                cfg.train.embedding_crops
            ),
        });
    }
    Ok(cfg)
}

/// Upper bound of `train.embedding_crops`.
pub const MAX_EMBEDDING_CROPS: usize = 64;

/// Reads and parses a config file.
pub fn load(path: &std::path::Path, overrides: &[String]) -> Result<Config> {
    let text = std::fs::read_to_string(path).map_err(|e| TrainError::Config {
        field: "--config".into(),
        msg: format!("cannot read {}: {e}", path.display()),
    })?;
    parse(&text, &path.display().to_string(), overrides)
}

/// toml's messages span several lines (a source excerpt); keep one line for the user.
fn one_line(msg: &str) -> String {
    let lines: Vec<&str> = msg
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with('|') && !l.chars().all(|c| c == '^'))
        .collect();
    lines.join("; ")
}

/// `a.b.0.c=value`: the value is TOML (`10`, `0.5`, `true`, `"x"`, `[1, 2]`), else a bare string.
pub fn apply_override(tree: &mut toml::Value, spec: &str) -> Result<()> {
    let bad = |msg: String| TrainError::Config {
        field: format!("--set {spec}"),
        msg,
    };
    let (key, raw) = spec
        .split_once('=')
        .ok_or_else(|| bad("expected key=value, e.g. train.steps=10".into()))?;
    let key = key.trim();
    if key.is_empty() {
        return Err(bad("empty key".into()));
    }
    let value: toml::Value = match toml::from_str::<toml::Table>(&format!("v = {raw}")) {
        Ok(mut t) => t.remove("v").expect("parsed key"),
        Err(_) => toml::Value::String(raw.to_string()),
    };
    let parts: Vec<&str> = key.split('.').collect();
    let mut node = tree;
    for (i, part) in parts.iter().enumerate() {
        let last = i + 1 == parts.len();
        node = match node {
            toml::Value::Table(t) => {
                if last {
                    t.insert(part.to_string(), value);
                    return Ok(());
                }
                t.entry(part.to_string())
                    .or_insert_with(|| toml::Value::Table(Default::default()))
            }
            toml::Value::Array(a) => {
                let idx: usize = part.parse().map_err(|_| {
                    bad(format!(
                        "`{}` is a list; index it with a number",
                        parts[..i].join(".")
                    ))
                })?;
                let len = a.len();
                let slot = a.get_mut(idx).ok_or_else(|| {
                    bad(format!(
                        "`{}` has {len} entries, no index {idx}",
                        parts[..i].join(".")
                    ))
                })?;
                if last {
                    *slot = value;
                    return Ok(());
                }
                slot
            }
            _ => {
                return Err(bad(format!(
                    "`{}` is a value, not a table",
                    parts[..i].join(".")
                )))
            }
        };
    }
    unreachable!("the loop returns at the last part")
}

impl Config {
    /// The resolved config as TOML text (every default written out).
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).expect("config serializes")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn optimizer_defaults_are_heetr_cores() {
        assert_eq!(TrainConfig::default().optim(), OptimConfig::default());
        let off = TrainConfig {
            grad_clip: 0.0,
            ..TrainConfig::default()
        };
        assert_eq!(off.optim().clip_norm, None);
    }

    const MIN: &str = r#"
[[datasets]]
path = "data/x"
losses = { action = 1.0 }
"#;

    #[test]
    fn defaults_are_plex() {
        let c = parse(MIN, "t", &[]).unwrap();
        assert_eq!(c.train, TrainConfig::default());
        assert_eq!(
            (c.train.lr, c.train.batch_size, c.train.grad_clip),
            (5e-4, 256, 0.25)
        );
        assert_eq!(c.datasets[0].probability, 1.0);
        assert!(c.freeze.is_empty());
        // The resolved form parses back to the same config.
        assert_eq!(parse(&c.to_toml(), "t", &[]).unwrap(), c);
    }

    #[test]
    fn overrides_reach_nested_and_indexed_fields() {
        let c = parse(
            MIN,
            "t",
            &[
                "train.steps=10".into(),
                "datasets.0.probability=0.5".into(),
                "datasets.0.losses.video.k=2".into(),
                "freeze.transformer=all-but-last-1".into(),
            ],
        )
        .unwrap();
        assert_eq!(c.train.steps, 10);
        assert_eq!(c.datasets[0].probability, 0.5);
        assert_eq!(c.datasets[0].losses.video.as_ref().unwrap().k, 2);
        assert_eq!(c.freeze.transformer, TransformerFreeze::AllButLast(1));
        let e = parse(MIN, "t", &["datasets.3.probability=0.5".into()]).unwrap_err();
        assert!(e.to_string().contains("no index 3"), "{e}");
        let e = parse(MIN, "t", &["train.stepz=5".into()]).unwrap_err();
        assert!(e.to_string().contains("stepz"), "{e}");
    }
}
