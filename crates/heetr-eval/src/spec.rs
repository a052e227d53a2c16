//! What an evaluation is asked to do: the task, the starts, the goal protocol, the policies.
//! Its own module so that the loop (`run`), one episode (`episode`) and the report (`report`)
//! all read it without reading each other.

use std::path::PathBuf;

use heetr_env::Split;

use crate::agent::CheckpointRef;

/// Where an episode's goal image comes from.
#[derive(Debug, Clone, PartialEq)]
pub enum GoalMode {
    /// Roll the scripted expert out from the same initial state (`reset` of the same variation is
    /// bit-identical) and take its first-success frame; then reset again for the policy.
    Expert,
    /// The first-success frame of a random training demonstration of the task (PLEX's protocol:
    /// the goal then shows a different scene configuration than the episode's).
    Demo { dataset: PathBuf },
}

impl GoalMode {
    pub(crate) fn name(&self) -> &'static str {
        match self {
            GoalMode::Expert => "expert",
            GoalMode::Demo { .. } => "demo",
        }
    }
}

/// One group of episodes: the scripted expert, or one training seed's checkpoint.
#[derive(Debug, Clone)]
pub enum PolicySpec {
    Expert,
    Checkpoint(Box<CheckpointRef>),
}

#[derive(Debug, Clone)]
pub struct EvalSpec {
    pub suite: String,
    pub task: String,
    /// Cameras for the expert's videos (a checkpoint's own cameras are used for checkpoints).
    pub cameras: Vec<String>,
    pub resolution: u32,
    /// Meta-World: the fraction of each big mesh's faces the renderer draws (1 = full meshes);
    /// the value the policy's training frames were collected with.
    pub mesh_detail: f64,
    pub episodes: usize,
    pub max_steps: u32,
    /// `info.success` must hold this many consecutive steps. PLEX: 5.
    pub success_hold: u32,
    /// Which variation split the starts come from: `Test` (default; disjoint from the train
    /// split that collection uses for demos) or `Train` (exactly the starts demos were collected
    /// from: episode `i` of `heetr collect` is train variation `i`).
    pub split: Split,
    /// Evaluation variations are `first_variation ..` of `split`.
    pub first_variation: u64,
    pub workers: usize,
    /// Where the policy runs (heetr-core's device names: `cpu`, `cuda:N`, `wgpu`...).
    pub device: String,
    pub goal: GoalMode,
    /// Keep the expert's rollout from each start here and reuse it (expert goals only): every
    /// evaluation of the same task, split, cameras, resolution and step cap shares it.
    pub expert_cache: Option<PathBuf>,
    /// Write GIFs of the first `videos` episodes of each group.
    pub videos: usize,
    pub out: PathBuf,
    /// Seeds the demo-goal choice.
    pub seed: u64,
}

impl EvalSpec {
    /// The suite options of `make`: only what differs from the server's defaults.
    pub fn make_options(&self) -> serde_json::Map<String, serde_json::Value> {
        heetr_env::mesh_options(self.mesh_detail)
    }
}
