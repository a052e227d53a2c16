//! What an evaluation reports: each episode, each group (one policy) with its Wilson interval,
//! and the spread over groups (training seeds).

use std::collections::BTreeMap;

use heetr_env::EnvInfo;
use serde::Serialize;

use crate::spec::{EvalSpec, PolicySpec};
use crate::stats::{mean_std, wilson95, MeanStd};

#[derive(Debug, Clone, Serialize)]
pub struct EpisodeResult {
    pub index: usize,
    pub variation: u64,
    pub success: bool,
    pub length: u32,
    pub first_success: Option<u32>,
    /// What the env server reports about the start (Meta-World: `benchmark_seed`, `rand_vec`),
    /// the same details `heetr collect` records in each episode's `extra`: with `--split train`
    /// they match the demo collected from that variation.
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub start: BTreeMap<String, String>,
    /// The expert never succeeded from this start, so its last frame was the goal.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub goal_from_failed_expert: bool,
    /// The policy's action MSE along the expert's trajectory from this start (expert goals only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub expert_state_action_mse: Option<f64>,
    /// The same for a policy that always acts 0: the yardstick for the MSE above.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub zero_action_mse: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub video: Option<String>,
}

#[derive(Debug, Clone, Serialize)]
pub struct GroupResult {
    pub name: String,
    pub policy: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub checkpoint: Option<String>,
    /// `final`, `best-val` (the run's best by validation) or `step-NNNNNN` (every checkpoint
    /// evaluated: the max over a run's groups is PLEX's best-of-N).
    pub checkpoint_label: String,
    /// The training step of a `step-NNNNNN` group.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub step: Option<u64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub config_hash: Option<String>,
    pub episodes_run: usize,
    pub successes: usize,
    pub success_rate: f64,
    pub wilson95: (f64, f64),
    /// Mean over episodes of [`EpisodeResult::expert_state_action_mse`].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub expert_state_action_mse: Option<f64>,
    /// Mean over episodes of [`EpisodeResult::zero_action_mse`].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub zero_action_mse: Option<f64>,
    pub episodes: Vec<EpisodeResult>,
    /// Episodes that could not be run (a dead env server, a model error), with the reason.
    pub errors: Vec<String>,
}

#[derive(Debug, Clone, Serialize)]
pub struct EvalReport {
    pub suite: String,
    pub task: String,
    pub goal: String,
    pub success_hold: u32,
    pub max_steps: u32,
    pub episodes_per_group: usize,
    /// `train` or `test`: the variation split the starts came from.
    pub split: String,
    pub variations: String,
    /// Meta-World: the fraction of the meshes' faces rendered (1 = full meshes).
    pub mesh_detail: f64,
    pub versions: BTreeMap<String, String>,
    pub groups: Vec<GroupResult>,
    /// Mean and sample std of the groups' success rates (over training seeds).
    pub over_groups: MeanStd,
    /// The same over the groups' expert-state action MSE (expert goals only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub over_groups_action_mse: Option<MeanStd>,
}

/// An episode's outcome, or why it could not be run.
pub(crate) type Slot = Option<std::result::Result<EpisodeResult, String>>;

/// Mean of the values present, None when there are none.
fn mean_of(xs: impl Iterator<Item = Option<f64>>) -> Option<f64> {
    let v: Vec<f64> = xs.flatten().collect();
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

/// One group's row: what finished, what failed, and the success rate with its interval.
pub(crate) fn group_result(name: &str, policy: &PolicySpec, slots: Vec<Slot>) -> GroupResult {
    let mut episodes = Vec::new();
    let mut errors = Vec::new();
    for s in slots.into_iter().flatten() {
        match s {
            Ok(e) => episodes.push(e),
            Err(m) => errors.push(m),
        }
    }
    let successes = episodes.iter().filter(|e| e.success).count();
    let n = episodes.len();
    let (ckpt, label, hash, pol, step) = match policy {
        PolicySpec::Expert => (None, "n/a".to_string(), None, "expert".to_string(), None),
        PolicySpec::Checkpoint(c) => (
            Some(c.dir.display().to_string()),
            c.label.clone(),
            Some(c.config_hash.clone()),
            "checkpoint".to_string(),
            c.step,
        ),
    };
    GroupResult {
        name: name.to_string(),
        policy: pol,
        checkpoint: ckpt,
        checkpoint_label: label,
        step,
        config_hash: hash,
        episodes_run: n,
        successes,
        success_rate: if n > 0 {
            successes as f64 / n as f64
        } else {
            f64::NAN
        },
        wilson95: wilson95(successes, n),
        expert_state_action_mse: mean_of(episodes.iter().map(|e| e.expert_state_action_mse)),
        zero_action_mse: mean_of(episodes.iter().map(|e| e.zero_action_mse)),
        episodes,
        errors,
    }
}

/// The whole report: the groups, their spread, and what produced them.
pub(crate) fn report(
    spec: &EvalSpec,
    info: &EnvInfo,
    all_expert: bool,
    groups: Vec<GroupResult>,
) -> EvalReport {
    let rates: Vec<f64> = groups
        .iter()
        .filter(|g| g.episodes_run > 0)
        .map(|g| g.success_rate)
        .collect();
    let mses: Vec<f64> = groups
        .iter()
        .filter_map(|g| g.expert_state_action_mse)
        .collect();
    let over_groups_action_mse = (!mses.is_empty()).then(|| mean_std(&mses));
    let mut versions = info.versions.clone();
    versions.insert("heetr".into(), env!("CARGO_PKG_VERSION").into());
    EvalReport {
        suite: info.suite.clone(),
        task: info.task.clone(),
        goal: if all_expert {
            "none (expert)".into()
        } else {
            spec.goal.name().into()
        },
        success_hold: spec.success_hold,
        max_steps: spec.max_steps,
        episodes_per_group: spec.episodes,
        split: spec.split.as_str().into(),
        variations: format!(
            "{} split, variations {}..{}",
            spec.split.as_str(),
            spec.first_variation,
            spec.first_variation + spec.episodes as u64
        ),
        mesh_detail: spec.mesh_detail,
        versions,
        groups,
        over_groups_action_mse,
        over_groups: mean_std(&rates),
    }
}
