//! One collected episode's file, failure marker and metadata.

use std::collections::BTreeMap;
use std::path::PathBuf;

use heetr_data::{CameraSpec, EpisodeInfo, Modality, PolicyInfo, VectorSpec};
use heetr_env::{EnvInfo, Split};

use crate::plan::Plan;
use crate::seed::episode_seed;
use crate::settings::Settings;

pub(crate) fn episode_file(plan: &Plan, task: &str, split: Split, attempt: u64) -> PathBuf {
    plan.dir
        .join(format!("{task}_{}_{attempt:05}.mcap", split.as_str()))
}

pub(crate) fn failed_marker(plan: &Plan, task: &str, split: Split, attempt: u64) -> PathBuf {
    plan.dir
        .join(".collect")
        .join(format!("{task}_{}_{attempt:05}.failed", split.as_str()))
}

/// What an episode's metadata must say for a rerun to reuse it.
pub(crate) fn expected_info(
    plan: &Plan,
    s: &Settings,
    env: Option<&EnvInfo>,
    task: &str,
    attempt: u64,
) -> EpisodeInfo {
    let video = plan.modalities.contains(&Modality::Video);
    let cameras = if video {
        s.cameras
            .iter()
            .map(|c| CameraSpec {
                name: c.clone(),
                role: s.suite.camera_role(c),
                height: s.resolution,
                width: s.resolution,
            })
            .collect()
    } else {
        Vec::new()
    };
    let names = |v: Option<&Vec<String>>, fallback: &[&str]| VectorSpec {
        names: v
            .cloned()
            .unwrap_or_else(|| fallback.iter().map(|s| s.to_string()).collect()),
    };
    let proprio = plan
        .modalities
        .contains(&Modality::Proprio)
        .then(|| names(env.map(|e| &e.proprio_names), s.suite.proprio_names()));
    let action = plan
        .modalities
        .contains(&Modality::Action)
        .then(|| names(env.map(|e| &e.action_names), s.suite.action_names()));
    let mut extra = BTreeMap::new();
    extra.insert("split".into(), s.split.as_str().into());
    extra.insert("variation_index".into(), attempt.to_string());
    extra.insert("collect_seed".into(), s.seed.to_string());
    extra.insert("success_hold".into(), s.success_hold.to_string());
    extra.insert("max_steps".into(), s.max_steps.to_string());
    extra.insert("only_successful".into(), s.only_successful.to_string());
    extra.insert("image_convention".into(), "upright".into());
    extra.insert("expert".into(), s.suite.expert().into());
    // Only when set, so datasets collected before the option (full meshes) still resume.
    if s.mesh_detail != 1.0 {
        extra.insert("mesh_detail".into(), s.mesh_detail.to_string());
    }
    EpisodeInfo {
        episode_id: format!("{task}_{}_{attempt:05}", s.split.as_str()),
        dataset: plan.name.clone(),
        source: s.suite.name().into(),
        task: task.to_string(),
        variation: Some(attempt),
        control_hz: env
            .map(|e| e.control_hz)
            .unwrap_or(s.suite.default_control_hz()),
        cameras,
        proprio,
        action,
        seed: episode_seed(s.seed, task, attempt),
        policy: PolicyInfo {
            kind: "expert".into(),
            noise: s.noise as f32,
        },
        versions: BTreeMap::new(),
        extra,
    }
}
