//! Synthetic episodes for the tests, plus a rewriter that makes broken files on purpose.
#![allow(dead_code)]

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

use heetr_data::*;

pub fn camera(name: &str, h: u32, w: u32) -> CameraSpec {
    CameraSpec {
        name: name.into(),
        role: CameraRole::Primary,
        height: h,
        width: w,
    }
}

pub fn info(
    id: &str,
    task: &str,
    cams: Vec<CameraSpec>,
    proprio: usize,
    action: usize,
) -> EpisodeInfo {
    let names = |p: &str, n: usize| (0..n).map(|i| format!("{p}{i}")).collect::<Vec<_>>();
    EpisodeInfo {
        episode_id: id.into(),
        dataset: "test".into(),
        source: "synthetic".into(),
        task: task.into(),
        variation: Some(3),
        control_hz: 20.0,
        cameras: cams,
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

/// Pixel value of (episode salt, camera, step, byte) so every test can recompute what it wrote.
pub fn pixel(salt: u32, cam: usize, t: usize, i: usize) -> u8 {
    ((salt as usize * 31 + cam * 101 + t * 7 + i / 3) % 251) as u8
}

pub fn value(salt: u32, t: usize, j: usize) -> f32 {
    salt as f32 * 1000.0 + t as f32 + j as f32 * 0.01
}

/// Writes an episode of `steps` steps with recomputable content.
pub fn write_episode(
    path: &Path,
    info: EpisodeInfo,
    steps: usize,
    salt: u32,
    success_at: Option<u32>,
) -> EpisodeMeta {
    let mut w = EpisodeWriter::create(path, info.clone()).unwrap();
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
        let p: Vec<f32> = (0..info.proprio.as_ref().map_or(0, |s| s.dim()))
            .map(|j| value(salt, t, j))
            .collect();
        let a: Vec<f32> = (0..info.action.as_ref().map_or(0, |s| s.dim()))
            .map(|j| -value(salt, t, j))
            .collect();
        w.push(Step {
            images: &refs,
            proprio: info.proprio.as_ref().map(|_| p.as_slice()),
            action: info.action.as_ref().map(|_| a.as_slice()),
        })
        .unwrap();
    }
    w.finish(success_at.is_some(), success_at).unwrap()
}

pub fn ms_info(id: &str) -> EpisodeInfo {
    info(id, "door-lock-v3", vec![camera("corner", 12, 16)], 8, 4)
}

pub fn md_info(id: &str) -> EpisodeInfo {
    info(id, "reach-v3", vec![camera("corner", 12, 16)], 0, 0)
}

/// Copies an MCAP file through the official writer, letting the test change the metadata record,
/// drop topics or change payloads. `edit_msg` returns None to drop a message.
pub fn rewrite(
    src: &Path,
    dst: &Path,
    edit_meta: impl Fn(&mut BTreeMap<String, String>),
    edit_msg: impl Fn(&str, u32, &[u8]) -> Option<Vec<u8>>,
) {
    let bytes = std::fs::read(src).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let mut w = mcap::WriteOptions::new()
        .create(BufWriter::new(File::create(dst).unwrap()))
        .unwrap();
    for msg in mcap::MessageStream::new(&bytes).unwrap() {
        let msg = msg.unwrap();
        if let Some(data) = edit_msg(&msg.channel.topic, msg.sequence, &msg.data) {
            w.write(&mcap::Message {
                data: Cow::Owned(data),
                ..msg
            })
            .unwrap();
        }
    }
    for idx in &summary.metadata_indexes {
        let mut m = mcap::read::metadata(&bytes, idx).unwrap();
        edit_meta(&mut m.metadata);
        w.write_metadata(&m).unwrap();
    }
    w.finish().unwrap();
}
