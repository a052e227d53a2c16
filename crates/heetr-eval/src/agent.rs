//! What acts in an evaluation episode: the scripted expert, or a learned policy from a checkpoint.

use std::path::{Path, PathBuf};

use heetr_core::{Device, Heetr, ModelConfig, Policy, PolicyOptions};
use heetr_env::Observation;

use crate::error::{EvalError, Result};

/// Something that picks actions from observations.
pub trait Agent {
    /// Starts an episode. `goal` has one frame per camera (None for the expert, which reads the
    /// privileged state instead).
    fn reset(&mut self, goal: Option<&[Vec<u8>]>) -> Result<()>;
    /// The action for `obs`.
    fn act(&mut self, obs: &Observation) -> Result<Vec<f64>>;
    /// Whether the env must send the expert's action with each observation.
    fn wants_expert(&self) -> bool {
        false
    }
}

/// The suite's scripted policy (privileged state, goal injected), through the same rollout path.
pub struct ExpertAgent;

impl Agent for ExpertAgent {
    fn reset(&mut self, _goal: Option<&[Vec<u8>]>) -> Result<()> {
        Ok(())
    }
    fn act(&mut self, obs: &Observation) -> Result<Vec<f64>> {
        obs.expert_action.clone().ok_or(EvalError::NoExpertAction)
    }
    fn wants_expert(&self) -> bool {
        true
    }
}

/// A trained model behind heetr-core's cached [`Policy`]: each control step encodes only the new
/// frame and runs the transformer once.
pub struct PolicyAgent {
    policy: Policy,
    feed_proprio: bool,
    low: Vec<f64>,
    high: Vec<f64>,
}

impl PolicyAgent {
    pub fn new(model: &Heetr, feed_proprio: bool, low: Vec<f64>, high: Vec<f64>) -> Self {
        let opts = PolicyOptions {
            use_proprio: feed_proprio,
            ..PolicyOptions::default()
        };
        PolicyAgent {
            policy: Policy::new(model, opts),
            feed_proprio,
            low,
            high,
        }
    }
}

impl Agent for PolicyAgent {
    fn reset(&mut self, goal: Option<&[Vec<u8>]>) -> Result<()> {
        let goal =
            goal.ok_or_else(|| EvalError::Input("a learned policy needs a goal image".into()))?;
        let refs: Vec<&[u8]> = goal.iter().map(|g| g.as_slice()).collect();
        self.policy.reset(&refs).map_err(EvalError::Model)
    }
    fn act(&mut self, obs: &Observation) -> Result<Vec<f64>> {
        let frames: Vec<&[u8]> = obs.images.iter().map(|i| i.data.as_slice()).collect();
        let proprio: Vec<f32> = obs.proprio.iter().map(|&x| x as f32).collect();
        self.act_on(&frames, &proprio)
    }
}

impl PolicyAgent {
    /// The action for one observation given as frames (one per camera) and proprio, clamped to
    /// the action bounds.
    pub fn act_on(&mut self, frames: &[&[u8]], proprio: &[f32]) -> Result<Vec<f64>> {
        let a = self
            .policy
            .act(frames, self.feed_proprio.then_some(proprio))
            .map_err(EvalError::Model)?;
        Ok(a.iter()
            .enumerate()
            .map(|(i, &x)| self.clamp(i, x as f64))
            .collect())
    }

    /// `x` clamped to action dimension `i`'s bounds.
    pub fn clamp(&self, i: usize, x: f64) -> f64 {
        x.clamp(self.low[i], self.high[i])
    }
}

/// A checkpoint directory (`config.json` + `model.safetensors`), resolved from what the user gave.
#[derive(Debug, Clone)]
pub struct CheckpointRef {
    pub dir: PathBuf,
    /// `final`, `best-val` (the run's best by validation) or `step-NNNNNN` (one of every kept
    /// checkpoint, PLEX's best-of-N protocol).
    pub label: String,
    /// The training step of a `step-NNNNNN` checkpoint.
    pub step: Option<u64>,
    pub config: ModelConfig,
    /// sha256 of `config.json`, recorded with the numbers.
    pub config_hash: String,
}

/// Accepts a checkpoint directory, a file inside one, or a run directory. For a run directory the
/// final checkpoint is used, or with `best` the best by validation loss, labelled `best-val`, so
/// nobody mistakes a selected number for a final one.
pub fn resolve_checkpoint(path: &Path, best: bool) -> Result<CheckpointRef> {
    use heetr_core::checkpoint::{choose, Pick};
    let pick = if best { Pick::Best } else { Pick::Last };
    let heetr_core::checkpoint::Chosen { dir, label } =
        choose(path, pick).map_err(|e| EvalError::Input(e.to_string()))?;
    let cfg_path = dir.join(heetr_core::checkpoint::CONFIG_FILE);
    let bytes = std::fs::read(&cfg_path)
        .map_err(|e| EvalError::Input(format!("{}: {e}", cfg_path.display())))?;
    let config: ModelConfig = serde_json::from_slice(&bytes).map_err(|e| {
        EvalError::Input(format!("{}: not a model config: {e}", cfg_path.display()))
    })?;
    use sha2::Digest;
    let config_hash = format!("{:x}", sha2::Sha256::digest(&bytes));
    Ok(CheckpointRef {
        dir,
        label,
        step: None,
        config,
        config_hash,
    })
}

/// Every step checkpoint a run directory kept, oldest first, each labelled `step-NNNNNN`.
pub fn every_checkpoint(run: &Path) -> Result<Vec<CheckpointRef>> {
    let steps = heetr_core::checkpoint::step_checkpoints(run);
    if steps.is_empty() {
        return Err(EvalError::Input(format!(
            "--every-checkpoint: {} is not a run directory with step checkpoints in {}/",
            run.display(),
            heetr_core::checkpoint::RUN_CHECKPOINTS
        )));
    }
    steps
        .into_iter()
        .map(|(step, dir)| {
            let mut c = resolve_checkpoint(&dir, false)?;
            c.label = format!("{}{step:06}", heetr_core::checkpoint::STEP_PREFIX);
            c.step = Some(step);
            Ok(c)
        })
        .collect()
}

pub fn load_model(ckpt: &CheckpointRef, device: &Device) -> Result<Heetr> {
    Heetr::load(&ckpt.dir, device).map_err(|error| EvalError::Load {
        dir: ckpt.dir.clone(),
        error,
    })
}
