//! Synthetic episodes with recomputable content, for tests, benchmarks and demos of the store
//! without a simulator. Every pixel and value is a function of (salt, camera, step, index), so a
//! reader can check exactly what it got back.

use std::collections::BTreeMap;
use std::path::Path;

use crate::error::Result;
use crate::meta::{CameraRole, CameraSpec, EpisodeInfo, EpisodeMeta, PolicyInfo, VectorSpec};
use crate::writer::{EpisodeWriter, Step};

pub fn camera(name: &str, height: u32, width: u32) -> CameraSpec {
    CameraSpec {
        name: name.into(),
        role: CameraRole::Primary,
        height,
        width,
    }
}

/// An episode description with `proprio`/`action` dims (0 = absent).
pub fn info(
    id: &str,
    task: &str,
    cameras: Vec<CameraSpec>,
    proprio: usize,
    action: usize,
) -> EpisodeInfo {
    let names = |p: &str, n: usize| (0..n).map(|i| format!("{p}{i}")).collect::<Vec<_>>();
    EpisodeInfo {
        episode_id: id.into(),
        dataset: "synthetic".into(),
        source: "synthetic".into(),
        task: task.into(),
        variation: Some(3),
        control_hz: 20.0,
        cameras,
        proprio: (proprio > 0).then(|| VectorSpec {
            names: names("p", proprio),
        }),
        action: (action > 0).then(|| VectorSpec {
            names: names("a", action),
        }),
        seed: 7,
        policy: PolicyInfo {
            kind: "expert".into(),
            noise: 0.0,
        },
        versions: BTreeMap::from([("mujoco".into(), "3.3.0".into())]),
        extra: BTreeMap::from([("split".into(), "train".into())]),
    }
}

pub fn pixel(salt: u32, cam: usize, t: usize, i: usize) -> u8 {
    ((salt as usize * 31 + cam * 101 + t * 7 + i / 3) % 251) as u8
}

pub fn value(salt: u32, t: usize, j: usize) -> f32 {
    salt as f32 * 1000.0 + t as f32 + j as f32 * 0.01
}

/// Writes `steps` steps; proprio is `value`, action is `-value`, frames are `pixel`.
pub fn write_episode(
    path: &Path,
    info: EpisodeInfo,
    steps: usize,
    salt: u32,
    success_at: Option<u32>,
) -> Result<EpisodeMeta> {
    let mut w = EpisodeWriter::create(path, info.clone())?;
    let pdim = info.proprio.as_ref().map_or(0, |s| s.dim());
    let adim = info.action.as_ref().map_or(0, |s| s.dim());
    for t in 0..steps {
        let frames: Vec<Vec<u8>> = info
            .cameras
            .iter()
            .enumerate()
            .map(|(c, cam)| {
                (0..cam.frame_bytes())
                    .map(|i| pixel(salt, c, t, i))
                    .collect()
            })
            .collect();
        let refs: Vec<&[u8]> = frames.iter().map(|f| f.as_slice()).collect();
        let p: Vec<f32> = (0..pdim).map(|j| value(salt, t, j)).collect();
        let a: Vec<f32> = (0..adim).map(|j| -value(salt, t, j)).collect();
        w.push(Step {
            images: &refs,
            proprio: info.proprio.as_ref().map(|_| p.as_slice()),
            action: info.action.as_ref().map(|_| a.as_slice()),
        })?;
    }
    w.finish(success_at.is_some(), success_at)
}
