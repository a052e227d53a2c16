//! The expert's rollout from each evaluation start, kept on disk (`heetr eval --expert-cache`).
//!
//! With expert goals every episode first rolls the scripted expert out from its start, for the
//! goal frame and the trajectory the action MSE is scored along. Every checkpoint evaluated on the
//! same task, split and starts needs exactly the same rollout (the env resets a variation
//! bit-identically), and rendering it is a large part of an evaluation where GL is software
//! (docs/BENCHMARKS.md): a sweep's cells share it. One heetr episode per variation, so
//! `heetr data validate DIR` reads the cache like any dataset.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use heetr_data::{
    CameraRole, CameraSpec, EpisodeInfo, EpisodeReader, EpisodeWriter, PolicyInfo, Step, VectorSpec,
};
use heetr_env::EnvInfo;
use sha2::Digest;

use crate::error::{EvalError, Result};
use crate::spec::EvalSpec;

/// Bump when what is stored changes, so old caches are not read.
const FORMAT: &str = "heetr-expert-cache-1";

/// What the expert did from one start: the goal (its first-success frame per camera, or its last
/// frame when it never succeeded) and each observation it acted on with its action.
pub(crate) struct ExpertRollout {
    pub(crate) goal: Vec<Vec<u8>>,
    pub(crate) failed: bool,
    pub(crate) steps: Vec<ExpertStep>,
}

/// One observation of the expert's rollout, as the policy sees it, and the expert's action (f32,
/// as stored, in the cached and the fresh path alike, so both score the same MSE).
pub(crate) struct ExpertStep {
    pub(crate) frames: Vec<Vec<u8>>,
    pub(crate) proprio: Vec<f32>,
    pub(crate) action: Vec<f32>,
}

/// The cache folder of one (suite, task, split, cameras, resolution, step cap, package versions).
pub(crate) struct ExpertCache {
    dir: PathBuf,
    info: EpisodeInfo,
}

impl ExpertCache {
    /// The folder under `root` for this evaluation's key; its `key.json` says what the key is.
    pub(crate) fn open(
        root: &Path,
        spec: &EvalSpec,
        env: &EnvInfo,
        cameras: &[String],
    ) -> Result<Self> {
        let mut key = serde_json::json!({
            "format": FORMAT,
            "suite": env.suite,
            "task": env.task,
            "split": spec.split.as_str(),
            "cameras": cameras,
            "resolution": spec.resolution,
            "max_steps": spec.max_steps,
            "versions": env.versions,
        });
        // only when set, so the caches filled before the option (full meshes) keep their keys
        if spec.mesh_detail != 1.0 {
            key["mesh_detail"] = spec.mesh_detail.into();
        }
        let text = serde_json::to_string_pretty(&key).expect("key serializes");
        let hash = format!("{:x}", sha2::Sha256::digest(text.as_bytes()));
        let name = format!(
            "{}-{}-{}-{}",
            env.suite,
            heetr_data::file_safe(&env.task),
            spec.split.as_str(),
            &hash[..12]
        );
        let dir = root.join(name);
        std::fs::create_dir_all(&dir).map_err(|e| EvalError::Io {
            path: dir.display().to_string(),
            source: e,
        })?;
        let key_file = dir.join("key.json");
        if !key_file.exists() {
            heetr_data::write_atomic(&key_file, text.as_bytes())?;
        }
        Ok(ExpertCache {
            info: template(spec, env, cameras),
            dir,
        })
    }

    fn path(&self, variation: u64) -> PathBuf {
        self.dir.join(format!("v{variation:06}.mcap"))
    }

    /// The stored rollout from `variation`; None when there is none or it cannot be read (then it
    /// is rolled out again and rewritten).
    pub(crate) fn load(&self, variation: u64) -> Option<ExpertRollout> {
        let path = self.path(variation);
        if !path.exists() {
            return None;
        }
        match read(&path, self.info.cameras.len()) {
            Ok(r) => Some(r),
            Err(e) => {
                tracing::warn!("expert cache {}: {e}; rolling out again", path.display());
                None
            }
        }
    }

    /// Stores a rollout (atomically: two evaluations writing the same start write the same bytes).
    pub(crate) fn store(&self, variation: u64, r: &ExpertRollout) -> Result<()> {
        if r.steps.is_empty() {
            return Ok(()); // the expert succeeded at the reset: nothing worth keeping
        }
        let mut info = self.info.clone();
        info.episode_id = format!("{}_v{variation:06}", info.episode_id);
        info.variation = Some(variation);
        let mut w = EpisodeWriter::create(self.path(variation), info)?;
        for s in &r.steps {
            let frames: Vec<&[u8]> = s.frames.iter().map(|f| f.as_slice()).collect();
            w.push(Step {
                images: &frames,
                proprio: (!s.proprio.is_empty()).then_some(s.proprio.as_slice()),
                action: Some(&s.action),
            })?;
        }
        for (cam, g) in r.goal.iter().enumerate() {
            w.set_goal(cam, g)?;
        }
        w.finish(!r.failed, None)?;
        Ok(())
    }
}

/// What every stored rollout's metadata says (the variation is set per episode).
fn template(spec: &EvalSpec, env: &EnvInfo, cameras: &[String]) -> EpisodeInfo {
    let cameras = cameras
        .iter()
        .enumerate()
        .map(|(i, c)| CameraSpec {
            name: c.clone(),
            role: if i == 0 {
                CameraRole::Primary
            } else {
                CameraRole::Other
            },
            height: spec.resolution,
            width: spec.resolution,
        })
        .collect();
    let vector = |names: &[String]| {
        (!names.is_empty()).then(|| VectorSpec {
            names: names.to_vec(),
        })
    };
    let mut extra = BTreeMap::new();
    extra.insert("split".into(), spec.split.as_str().into());
    extra.insert("max_steps".into(), spec.max_steps.to_string());
    extra.insert("purpose".into(), "expert goal cache of heetr eval".into());
    EpisodeInfo {
        episode_id: format!(
            "{}_{}",
            heetr_data::file_safe(&env.task),
            spec.split.as_str()
        ),
        dataset: "expert-cache".into(),
        source: env.suite.clone(),
        task: env.task.clone(),
        variation: None,
        control_hz: env.control_hz,
        cameras,
        proprio: vector(&env.proprio_names),
        action: vector(&env.action_names),
        seed: 0,
        policy: PolicyInfo {
            kind: "expert".into(),
            noise: 0.0,
        },
        versions: env.versions.clone(),
        extra,
    }
}

fn read(path: &Path, cameras: usize) -> std::result::Result<ExpertRollout, String> {
    let data = EpisodeReader::open(path)
        .and_then(|r| r.decode())
        .map_err(|e| e.to_string())?;
    if data.meta.info.cameras.len() != cameras || data.goals.iter().any(|g| g.is_none()) {
        return Err("not an expert rollout of these cameras with goals".into());
    }
    let n = data.num_steps();
    let dim = |v: &Option<Vec<f32>>| v.as_ref().map_or(0, |v| v.len() / n.max(1));
    let (pd, ad) = (dim(&data.proprio), dim(&data.action));
    let action = data.action.as_ref().ok_or("no actions")?;
    let steps = (0..n)
        .map(|t| ExpertStep {
            frames: (0..cameras).map(|c| data.frame(c, t).to_vec()).collect(),
            proprio: data
                .proprio
                .as_ref()
                .map_or(Vec::new(), |p| p[t * pd..(t + 1) * pd].to_vec()),
            action: action[t * ad..(t + 1) * ad].to_vec(),
        })
        .collect();
    Ok(ExpertRollout {
        goal: data.goals.into_iter().flatten().collect(),
        failed: !data.meta.success,
        steps,
    })
}
