//! Streaming, atomic episode writer.
//!
//! Frames go straight into zstd chunks as they arrive, so memory stays bounded by one chunk even
//! for long real-robot episodes. The low-dimensional topics are tiny: they are held until
//! [`EpisodeWriter::finish`] and written as their own chunk run, so a reader of actions or proprio
//! never decompresses an image chunk. Everything is written to a hidden temp file beside the
//! target, fsynced and renamed, so a crash never leaves a file that looks like a whole episode.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use foxglove::messages::{RawImage, Timestamp};
use foxglove::Encode;
use mcap::records::{MessageHeader, Metadata};
use mcap::{Compression, WriteOptions, Writer};

use crate::error::{DataError, Result};
use crate::meta::{EpisodeInfo, EpisodeMeta, Presence, SCHEMA_VERSION};
use crate::schema::{
    camera_topic, float_vector_descriptor_set, goal_topic, FloatVector, ACTION_TOPIC,
    EPISODE_RECORD, FLOAT_VECTOR_SCHEMA, PROPRIO_TOPIC,
};

/// Uncompressed chunk target: about 12 frames of 84x84, so a window read touches few bytes.
pub const CHUNK_SIZE: u64 = 256 << 10;

/// One control step. `action` is the action taken at this step's observation.
pub struct Step<'a> {
    /// One rgb8 HxWx3 frame per camera, in the order of [`EpisodeInfo::cameras`].
    pub images: &'a [&'a [u8]],
    pub proprio: Option<&'a [f32]>,
    pub action: Option<&'a [f32]>,
}

pub struct EpisodeWriter {
    path: PathBuf,
    tmp: PathBuf,
    writer: Option<Writer<BufWriter<File>>>,
    info: EpisodeInfo,
    camera_channels: Vec<u16>,
    goal_channels: Vec<u16>,
    goals: Vec<Option<Vec<u8>>>,
    proprio_channel: Option<u16>,
    action_channel: Option<u16>,
    proprio: Vec<f32>,
    action: Vec<f32>,
    steps: u32,
    dt_ns: u64,
    buf: Vec<u8>,
}

fn check_name(path: &Path, what: &str, name: &str) -> Result<()> {
    let ok = !name.is_empty()
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
    if ok {
        Ok(())
    } else {
        Err(DataError::meta(
            path,
            what,
            format!("`{name}`: use letters, digits, `_` or `-`"),
        ))
    }
}

impl EpisodeWriter {
    pub fn create(path: impl AsRef<Path>, info: EpisodeInfo) -> Result<Self> {
        let path = path.as_ref().to_path_buf();
        validate_info(&path, &info)?;
        let file_name = path
            .file_name()
            .ok_or_else(|| DataError::Invalid(format!("{}: not a file path", path.display())))?
            .to_string_lossy()
            .to_string();
        let dir = match path.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
        let tmp = dir.join(format!(".{file_name}.{}.tmp", std::process::id()));
        let file = File::create(&tmp).map_err(|e| DataError::io(&tmp, e))?;
        // Removed on an error below (the header's first write can already find the disk full).
        let mut temp = TempFile(Some(tmp.clone()));
        let mut writer = WriteOptions::new()
            .compression(Some(Compression::Zstd))
            .chunk_size(Some(CHUNK_SIZE))
            // Collectors run many writers in parallel: one thread each.
            .compression_threads(0)
            .profile("")
            .library(concat!("heetr ", env!("CARGO_PKG_VERSION")))
            .create(BufWriter::with_capacity(1 << 20, file))
            .map_err(|e| DataError::mcap_write(&tmp, e))?;
        let m = |e| DataError::mcap_write(&tmp, e);

        let mut camera_channels = Vec::new();
        let mut goal_channels = Vec::new();
        if !info.cameras.is_empty() {
            let s = RawImage::get_schema().expect("RawImage has a schema");
            let sid = writer
                .add_schema(&s.name, &s.encoding, &s.data)
                .map_err(m)?;
            for c in &info.cameras {
                let meta = BTreeMap::from([
                    ("role".to_string(), format!("{:?}", c.role).to_lowercase()),
                    ("convention".to_string(), "upright".to_string()),
                    ("shape".to_string(), format!("{}x{}x3", c.height, c.width)),
                ]);
                camera_channels.push(
                    writer
                        .add_channel(sid, &camera_topic(&c.name), "protobuf", &meta)
                        .map_err(m)?,
                );
                goal_channels.push(
                    writer
                        .add_channel(sid, &goal_topic(&c.name), "protobuf", &meta)
                        .map_err(m)?,
                );
            }
        }
        let mut vector_channel = |topic: &str, spec: &Option<crate::VectorSpec>| -> Result<_> {
            let Some(spec) = spec else { return Ok(None) };
            let sid = writer
                .add_schema(
                    FLOAT_VECTOR_SCHEMA,
                    "protobuf",
                    &float_vector_descriptor_set(),
                )
                .map_err(m)?;
            let meta = BTreeMap::from([
                ("dim".to_string(), spec.dim().to_string()),
                ("names".to_string(), spec.names.join(",")),
            ]);
            Ok(Some(
                writer
                    .add_channel(sid, topic, "protobuf", &meta)
                    .map_err(m)?,
            ))
        };
        let proprio_channel = vector_channel(PROPRIO_TOPIC, &info.proprio)?;
        let action_channel = vector_channel(ACTION_TOPIC, &info.action)?;
        let dt_ns = (1e9 / info.control_hz).round() as u64;
        temp.0 = None; // from here `Drop` removes it
        Ok(EpisodeWriter {
            path,
            tmp,
            writer: Some(writer),
            goals: vec![None; info.cameras.len()],
            info,
            camera_channels,
            goal_channels,
            proprio_channel,
            action_channel,
            proprio: Vec::new(),
            action: Vec::new(),
            steps: 0,
            dt_ns,
            buf: Vec::new(),
        })
    }

    pub fn info(&self) -> &EpisodeInfo {
        &self.info
    }

    pub fn steps(&self) -> u32 {
        self.steps
    }

    pub fn push(&mut self, step: Step<'_>) -> Result<()> {
        let t = self.steps;
        let bad = |reason: String| DataError::BadStep {
            path: self.path.clone(),
            reason: format!("step {t}: {reason}"),
        };
        if step.images.len() != self.info.cameras.len() {
            return Err(bad(format!(
                "{} image(s) given for {} camera(s)",
                step.images.len(),
                self.info.cameras.len()
            )));
        }
        for (img, cam) in step.images.iter().zip(&self.info.cameras) {
            if img.len() != cam.frame_bytes() {
                return Err(bad(format!(
                    "camera `{}`: frame of {} bytes, expected {}x{}x3 = {}",
                    cam.name,
                    img.len(),
                    cam.height,
                    cam.width,
                    cam.frame_bytes()
                )));
            }
        }
        for (name, spec, value) in [
            ("proprio", &self.info.proprio, step.proprio),
            ("action", &self.info.action, step.action),
        ] {
            match (spec, value) {
                (None, None) => {}
                (Some(s), Some(v)) if v.len() == s.dim() => {
                    if let Some(i) = v.iter().position(|x| !x.is_finite()) {
                        return Err(bad(format!("{name}[{i}] = {} is not finite", v[i])));
                    }
                }
                (Some(s), Some(v)) => {
                    return Err(bad(format!(
                        "{name} has {} values, expected {}",
                        v.len(),
                        s.dim()
                    )))
                }
                (Some(_), None) => {
                    return Err(bad(format!(
                        "{name} is declared for this episode but missing"
                    )))
                }
                (None, Some(_)) => {
                    return Err(bad(format!(
                        "{name} given but the episode declares no {name}"
                    )))
                }
            }
        }
        let log_time = t as u64 * self.dt_ns;
        for i in 0..self.camera_channels.len() {
            self.write_image(self.camera_channels[i], i, t, log_time, step.images[i])?;
        }
        if let Some(p) = step.proprio {
            self.proprio.extend_from_slice(p);
        }
        if let Some(a) = step.action {
            self.action.extend_from_slice(a);
        }
        self.steps += 1;
        Ok(())
    }

    /// The goal frame for camera `camera` (index into `cameras`), e.g. the first-success frame.
    pub fn set_goal(&mut self, camera: usize, image: &[u8]) -> Result<()> {
        let cam = self.info.cameras.get(camera).ok_or_else(|| {
            DataError::Invalid(format!(
                "{}: goal for camera #{camera}, but the episode has {} camera(s)",
                self.path.display(),
                self.info.cameras.len()
            ))
        })?;
        if image.len() != cam.frame_bytes() {
            return Err(DataError::BadStep {
                path: self.path.clone(),
                reason: format!(
                    "goal image for `{}` has {} bytes, expected {}",
                    cam.name,
                    image.len(),
                    cam.frame_bytes()
                ),
            });
        }
        self.goals[camera] = Some(image.to_vec());
        Ok(())
    }

    fn write_image(
        &mut self,
        channel: u16,
        cam: usize,
        step: u32,
        log_time: u64,
        frame: &[u8],
    ) -> Result<()> {
        let c = &self.info.cameras[cam];
        let msg = RawImage {
            timestamp: Some(Timestamp::new(
                (log_time / 1_000_000_000) as u32,
                (log_time % 1_000_000_000) as u32,
            )),
            frame_id: c.name.clone(),
            width: c.width,
            height: c.height,
            encoding: "rgb8".into(),
            step: c.width * 3,
            data: foxglove::bytes::Bytes::copy_from_slice(frame),
        };
        self.buf.clear();
        Encode::encode(&msg, &mut self.buf).expect("Vec<u8> grows as needed");
        let header = MessageHeader {
            channel_id: channel,
            sequence: step,
            log_time,
            publish_time: log_time,
        };
        self.writer
            .as_mut()
            .expect("writer is open until finish")
            .write_to_known_channel(&header, &self.buf)
            .map_err(|e| DataError::mcap_write(&self.tmp, e))
    }

    /// Writes the low-dim run, the goals and the metadata, then fsyncs and renames into place.
    pub fn finish(mut self, success: bool, first_success_step: Option<u32>) -> Result<EpisodeMeta> {
        if self.steps == 0 {
            return Err(DataError::BadStep {
                path: self.path.clone(),
                reason: "an episode needs at least one step".into(),
            });
        }
        if let Some(s) = first_success_step {
            if s >= self.steps || !success {
                return Err(DataError::BadStep {
                    path: self.path.clone(),
                    reason: format!(
                        "first success at step {s} of {} steps (success = {success})",
                        self.steps
                    ),
                });
            }
        }
        let tmp = self.tmp.clone();
        let m = |e| DataError::mcap_write(&tmp, e);
        for cam in 0..self.goal_channels.len() {
            if let Some(goal) = self.goals[cam].take() {
                self.write_image(self.goal_channels[cam], cam, 0, 0, &goal)?;
            }
        }
        // From here the writer is out of `self`, so `Drop` no longer removes the temp file: this
        // does, on every error below (a full disk must not keep a half-written temp file).
        let mut temp = TempFile(Some(self.tmp.clone()));
        let mut w = self.writer.take().expect("writer is open until finish");
        // Close the image chunk so the low-dimensional topics start a chunk run of their own.
        w.flush().map_err(m)?;
        for (channel, spec, data) in [
            (self.proprio_channel, &self.info.proprio, &self.proprio),
            (self.action_channel, &self.info.action, &self.action),
        ] {
            let (Some(channel), Some(spec)) = (channel, spec) else {
                continue;
            };
            for (t, row) in data.chunks_exact(spec.dim()).enumerate() {
                let log_time = t as u64 * self.dt_ns;
                let msg = FloatVector {
                    step: t as u32,
                    data: row.to_vec(),
                };
                self.buf.clear();
                prost::Message::encode(&msg, &mut self.buf).expect("Vec<u8> grows as needed");
                let header = MessageHeader {
                    channel_id: channel,
                    sequence: t as u32,
                    log_time,
                    publish_time: log_time,
                };
                w.write_to_known_channel(&header, &self.buf).map_err(m)?;
            }
        }
        w.flush().map_err(m)?;
        let meta = EpisodeMeta {
            schema_version: SCHEMA_VERSION,
            has: Presence {
                video: !self.info.cameras.is_empty(),
                proprio: self.info.proprio.is_some(),
                action: self.info.action.is_some(),
            },
            info: self.info.clone(),
            num_steps: self.steps,
            success,
            first_success_step,
            t0_ns: 0,
        };
        w.write_metadata(&Metadata {
            name: EPISODE_RECORD.into(),
            metadata: meta.to_record(),
        })
        .map_err(m)?;
        w.finish().map_err(m)?;
        let file = w
            .into_inner()
            .into_inner()
            .map_err(|e| DataError::io(&tmp, e.into_error()))?;
        file.sync_all().map_err(|e| DataError::io(&tmp, e))?;
        drop(file);
        std::fs::rename(&tmp, &self.path).map_err(|e| DataError::io(&self.path, e))?;
        temp.0 = None;
        if let Some(dir) = self.path.parent() {
            // Make the rename itself durable.
            if let Ok(d) = File::open(if dir.as_os_str().is_empty() {
                Path::new(".")
            } else {
                dir
            }) {
                let _ = d.sync_all();
            }
        }
        Ok(meta)
    }
}

impl std::fmt::Debug for EpisodeWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EpisodeWriter")
            .field("path", &self.path)
            .field("steps", &self.steps)
            .finish_non_exhaustive()
    }
}

impl Drop for EpisodeWriter {
    fn drop(&mut self) {
        // Not finished: an error or a panic mid-episode. Leave nothing that could pass for data.
        if self.writer.take().is_some() {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

/// Removes the temp file when dropped, unless disarmed (`.0 = None`) once it is renamed.
struct TempFile(Option<PathBuf>);

impl Drop for TempFile {
    fn drop(&mut self) {
        if let Some(p) = self.0.take() {
            let _ = std::fs::remove_file(p);
        }
    }
}

fn validate_info(path: &Path, info: &EpisodeInfo) -> Result<()> {
    if !(info.control_hz.is_finite() && info.control_hz > 0.0) {
        return Err(DataError::meta(path, "control_hz", "must be positive"));
    }
    if info.task.is_empty() || info.task.contains([',', '\n', '\0']) {
        return Err(DataError::meta(
            path,
            "task",
            format!("`{}` is not a task name", info.task),
        ));
    }
    let mut seen = std::collections::HashSet::new();
    for c in &info.cameras {
        check_name(path, "cameras", &c.name)?;
        if !seen.insert(&c.name) {
            return Err(DataError::meta(
                path,
                "cameras",
                format!("camera `{}` listed twice", c.name),
            ));
        }
        if c.height == 0 || c.width == 0 {
            return Err(DataError::meta(
                path,
                "cameras",
                format!("camera `{}` has an empty frame", c.name),
            ));
        }
    }
    for (field, spec) in [("proprio", &info.proprio), ("action", &info.action)] {
        if let Some(s) = spec {
            if s.names.is_empty() {
                return Err(DataError::meta(path, field, "dimension 0"));
            }
            if let Some(n) = s.names.iter().find(|n| n.is_empty() || n.contains(',')) {
                return Err(DataError::meta(
                    path,
                    field,
                    format!("element name `{n}` must be non-empty and without commas"),
                ));
            }
        }
    }
    if info.cameras.is_empty() && info.proprio.is_none() && info.action.is_none() {
        return Err(DataError::meta(
            path,
            "has",
            "an episode must hold at least one modality",
        ));
    }
    for (k, v) in info.extra.iter().chain(info.versions.iter()) {
        if k.is_empty() || v.contains('\0') {
            return Err(DataError::meta(path, k, "bad key or value"));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use crate::fixtures;

    /// A full disk for real: the writer's temp file is a link to /dev/full, whose every write
    /// fails with ENOSPC. The error must say so (it said "not a readable MCAP file (I/O error
    /// from writing, or reading a compression stream)") and nothing may be left behind.
    #[test]
    fn a_full_disk_is_reported_as_such() {
        let tmp = tempfile::tempdir().unwrap();
        let path = tmp.path().join("ep.mcap");
        let temp = tmp
            .path()
            .join(format!(".ep.mcap.{}.tmp", std::process::id()));
        std::os::unix::fs::symlink("/dev/full", &temp).unwrap();
        let info = fixtures::info(
            "ep",
            "door-lock-v3",
            vec![fixtures::camera("corner", 64, 64)],
            4,
            4,
        );
        let err = fixtures::write_episode(&path, info, 40, 1, None).unwrap_err();
        let msg = err.to_string();
        assert_eq!(
            err.io_kind(),
            Some(std::io::ErrorKind::StorageFull),
            "{msg}"
        );
        assert!(msg.contains("No space left on device"), "{msg}");
        assert!(msg.contains(&temp.display().to_string()), "{msg}");
        assert!(!path.exists(), "no episode file after a failed write");
        assert!(
            std::fs::symlink_metadata(&temp).is_err(),
            "the temp file is removed"
        );
    }
}
