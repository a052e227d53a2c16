//! Reading episodes: the metadata and flag cross-check on open (cheap: summary and one metadata
//! record), and full decode into contiguous buffers.

use std::fs::File;
use std::path::{Path, PathBuf};

use foxglove::messages::RawImage;
use mcap::Summary;
use memmap2::Mmap;

use crate::error::{DataError, Result};
use crate::meta::EpisodeMeta;
use crate::schema::{
    camera_topic, goal_topic, FloatVector, ACTION_TOPIC, EPISODE_RECORD, FLOAT_VECTOR_SCHEMA,
    PROPRIO_TOPIC,
};

/// Channel ids of the topics an episode may hold.
#[derive(Debug, Clone, Default)]
struct Channels {
    cameras: Vec<Option<u16>>,
    goals: Vec<Option<u16>>,
    proprio: Option<u16>,
    action: Option<u16>,
}

/// An opened episode: its metadata has been parsed and checked against the file's own index.
pub struct EpisodeReader {
    path: PathBuf,
    mmap: Mmap,
    summary: Summary,
    meta: EpisodeMeta,
    channels: Channels,
    file_size: u64,
}

/// An episode decoded into memory. Frames are rgb8 HxWx3, contiguous per camera ([T, H, W, 3]);
/// vectors are row-major [T, dim].
#[derive(Debug, Clone)]
pub struct EpisodeData {
    pub meta: EpisodeMeta,
    pub frames: Vec<Vec<u8>>,
    pub goals: Vec<Option<Vec<u8>>>,
    pub proprio: Option<Vec<f32>>,
    pub action: Option<Vec<f32>>,
}

impl EpisodeData {
    pub fn num_steps(&self) -> usize {
        self.meta.num_steps as usize
    }
    /// Camera `cam`'s frame at step `t`.
    pub fn frame(&self, cam: usize, t: usize) -> &[u8] {
        let n = self.meta.info.cameras[cam].frame_bytes();
        &self.frames[cam][t * n..(t + 1) * n]
    }
    /// Bytes held in memory, for the cache budget.
    pub fn bytes(&self) -> usize {
        self.frames.iter().map(Vec::len).sum::<usize>()
            + self.goals.iter().flatten().map(Vec::len).sum::<usize>()
            + 4 * (self.proprio.as_ref().map_or(0, Vec::len)
                + self.action.as_ref().map_or(0, Vec::len))
    }
}

/// Low-dimensional topics only; reading them never decompresses an image chunk.
#[derive(Debug, Clone)]
pub struct LowDim {
    pub proprio: Option<Vec<f32>>,
    pub action: Option<Vec<f32>>,
}

impl EpisodeReader {
    pub fn open(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref().to_path_buf();
        let file = File::open(&path).map_err(|e| DataError::io(&path, e))?;
        let file_size = file.metadata().map_err(|e| DataError::io(&path, e))?.len();
        if file_size == 0 {
            return Err(DataError::mcap(&path, "the file is empty"));
        }
        // SAFETY: episodes are immutable once renamed into place; writers never touch them again.
        let mmap = unsafe { Mmap::map(&file) }.map_err(|e| DataError::io(&path, e))?;
        if !mmap.starts_with(mcap::MAGIC) {
            return Err(DataError::mcap(
                &path,
                "wrong magic bytes at the start (not an MCAP file)",
            ));
        }
        if !mmap.ends_with(mcap::MAGIC) {
            return Err(DataError::mcap(
                &path,
                "no MCAP magic at the end: the file is truncated (an interrupted copy or write?)",
            ));
        }
        let summary = Summary::read(&mmap)
            .map_err(|e| DataError::mcap(&path, e))?
            .ok_or_else(|| {
                DataError::mcap(
                    &path,
                    "no summary section; rewrite it with `mcap recover` or re-collect the episode",
                )
            })?;
        let index = summary
            .metadata_indexes
            .iter()
            .find(|i| i.name == EPISODE_RECORD)
            .ok_or_else(|| DataError::MissingMetadata { path: path.clone() })?;
        let record = mcap::read::metadata(&mmap, index).map_err(|e| DataError::mcap(&path, e))?;
        let meta = EpisodeMeta::from_record(&path, &record.metadata)?;
        let channels = check_channels(&path, &summary, &meta)?;
        Ok(EpisodeReader {
            path,
            mmap,
            summary,
            meta,
            channels,
            file_size,
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }
    pub fn meta(&self) -> &EpisodeMeta {
        &self.meta
    }
    pub fn file_size(&self) -> u64 {
        self.file_size
    }
    pub(crate) fn bytes(&self) -> &[u8] {
        &self.mmap
    }

    /// Proprio and action only.
    pub fn read_lowdim(&self) -> Result<LowDim> {
        let mut sink = Sink::new(&self.meta, false);
        self.scan(&mut sink, false)?;
        let d = sink.finish(&self.path, &self.meta)?;
        Ok(LowDim {
            proprio: d.proprio,
            action: d.action,
        })
    }

    /// Everything: frames, goals, proprio, action.
    pub fn decode(&self) -> Result<EpisodeData> {
        let mut sink = Sink::new(&self.meta, true);
        self.scan(&mut sink, true)?;
        sink.finish(&self.path, &self.meta)
    }

    fn scan(&self, sink: &mut Sink, images: bool) -> Result<()> {
        let c = &self.channels;
        let mut wanted: Vec<u16> = c.proprio.into_iter().chain(c.action).collect();
        if images {
            wanted.extend(c.cameras.iter().flatten());
            wanted.extend(c.goals.iter().flatten());
        }
        for chunk in &self.summary.chunk_indexes {
            if !chunk
                .message_index_offsets
                .keys()
                .any(|id| wanted.contains(id))
            {
                continue;
            }
            let messages = self
                .summary
                .stream_chunk(&self.mmap, chunk)
                .map_err(|e| DataError::mcap(&self.path, e))?;
            for msg in messages {
                let msg = msg.map_err(|e| DataError::mcap(&self.path, e))?;
                let id = msg.channel.id;
                let step = msg.sequence as usize;
                if Some(id) == c.proprio || Some(id) == c.action {
                    sink.vector(
                        &self.path,
                        &msg.channel.topic,
                        Some(id) == c.action,
                        step,
                        &msg.data,
                    )?;
                } else if !images {
                    continue;
                } else if let Some(cam) = c.cameras.iter().position(|x| *x == Some(id)) {
                    sink.image(
                        &self.path,
                        &self.meta,
                        &msg.channel.topic,
                        cam,
                        Some(step),
                        &msg.data,
                    )?;
                } else if let Some(cam) = c.goals.iter().position(|x| *x == Some(id)) {
                    sink.image(
                        &self.path,
                        &self.meta,
                        &msg.channel.topic,
                        cam,
                        None,
                        &msg.data,
                    )?;
                }
            }
        }
        Ok(())
    }
}

/// Collects decoded messages into contiguous buffers and remembers which steps arrived.
struct Sink {
    frames: Vec<Vec<u8>>,
    goals: Vec<Option<Vec<u8>>>,
    proprio: Option<Vec<f32>>,
    action: Option<Vec<f32>>,
    seen_frames: Vec<Vec<bool>>,
    seen_proprio: Vec<bool>,
    seen_action: Vec<bool>,
}

impl Sink {
    fn new(meta: &EpisodeMeta, images: bool) -> Self {
        let t = meta.num_steps as usize;
        let cams = &meta.info.cameras;
        Sink {
            frames: if images {
                cams.iter()
                    .map(|c| vec![0u8; t * c.frame_bytes()])
                    .collect()
            } else {
                Vec::new()
            },
            goals: vec![None; cams.len()],
            proprio: meta.info.proprio.as_ref().map(|s| vec![0.0; t * s.dim()]),
            action: meta.info.action.as_ref().map(|s| vec![0.0; t * s.dim()]),
            seen_frames: if images {
                vec![vec![false; t]; cams.len()]
            } else {
                Vec::new()
            },
            seen_proprio: vec![false; t],
            seen_action: vec![false; t],
        }
    }

    fn vector(
        &mut self,
        path: &Path,
        topic: &str,
        is_action: bool,
        seq: usize,
        data: &[u8],
    ) -> Result<()> {
        let bad = |reason: String| DataError::BadMessage {
            path: path.into(),
            topic: topic.into(),
            step: seq as u64,
            reason,
        };
        let v: FloatVector =
            prost::Message::decode(data).map_err(|e| bad(format!("not a FloatVector: {e}")))?;
        let (buf, seen) = if is_action {
            (self.action.as_mut(), &mut self.seen_action)
        } else {
            (self.proprio.as_mut(), &mut self.seen_proprio)
        };
        let buf = buf.expect("channel exists only when declared");
        let steps = seen.len();
        let dim = buf.len() / steps.max(1);
        if v.step as usize != seq {
            return Err(bad(format!(
                "payload step {} differs from the message sequence {seq}",
                v.step
            )));
        }
        if seq >= steps {
            return Err(bad(format!(
                "step past the end of the episode ({steps} steps)"
            )));
        }
        if seen[seq] {
            return Err(bad("step recorded twice".into()));
        }
        if v.data.len() != dim {
            return Err(bad(format!("{} values, expected {dim}", v.data.len())));
        }
        if let Some(i) = v.data.iter().position(|x| !x.is_finite()) {
            return Err(bad(format!("element {i} is {} (not finite)", v.data[i])));
        }
        buf[seq * dim..(seq + 1) * dim].copy_from_slice(&v.data);
        seen[seq] = true;
        Ok(())
    }

    fn image(
        &mut self,
        path: &Path,
        meta: &EpisodeMeta,
        topic: &str,
        cam: usize,
        step: Option<usize>,
        data: &[u8],
    ) -> Result<()> {
        let c = &meta.info.cameras[cam];
        let bad = |reason: String| DataError::BadMessage {
            path: path.into(),
            topic: topic.into(),
            step: step.unwrap_or(0) as u64,
            reason,
        };
        let img = <RawImage as prost::Message>::decode(data)
            .map_err(|e| bad(format!("not a foxglove.RawImage: {e}")))?;
        if img.encoding != "rgb8"
            || img.width != c.width
            || img.height != c.height
            || img.step != c.width * 3
            || img.data.len() != c.frame_bytes()
        {
            return Err(bad(format!(
                "image is {}x{} {} (step {}, {} bytes); the metadata says {}x{} rgb8",
                img.height,
                img.width,
                img.encoding,
                img.step,
                img.data.len(),
                c.height,
                c.width
            )));
        }
        match step {
            None => self.goals[cam] = Some(img.data.to_vec()),
            Some(t) => {
                let seen = &mut self.seen_frames[cam];
                if t >= seen.len() {
                    return Err(bad(format!(
                        "step past the end of the episode ({} steps)",
                        seen.len()
                    )));
                }
                if seen[t] {
                    return Err(bad("step recorded twice".into()));
                }
                let n = c.frame_bytes();
                self.frames[cam][t * n..(t + 1) * n].copy_from_slice(&img.data);
                seen[t] = true;
            }
        }
        Ok(())
    }

    fn finish(self, path: &Path, meta: &EpisodeMeta) -> Result<EpisodeData> {
        let missing = |topic: String, seen: &[bool]| -> Result<()> {
            match seen.iter().position(|s| !s) {
                Some(t) => Err(DataError::BadMessage {
                    path: path.into(),
                    topic,
                    step: t as u64,
                    reason: "step missing: the step sequence has a hole".into(),
                }),
                None => Ok(()),
            }
        };
        for (cam, seen) in self.seen_frames.iter().enumerate() {
            missing(camera_topic(&meta.info.cameras[cam].name), seen)?;
        }
        if self.proprio.is_some() {
            missing(PROPRIO_TOPIC.into(), &self.seen_proprio)?;
        }
        if self.action.is_some() {
            missing(ACTION_TOPIC.into(), &self.seen_action)?;
        }
        Ok(EpisodeData {
            meta: meta.clone(),
            frames: self.frames,
            goals: self.goals,
            proprio: self.proprio,
            action: self.action,
        })
    }
}

/// Maps topics to channels and checks every presence flag against the summary's message counts.
fn check_channels(path: &Path, summary: &Summary, meta: &EpisodeMeta) -> Result<Channels> {
    let stats = summary.stats.as_ref().ok_or_else(|| {
        DataError::mcap(
            path,
            "the summary has no statistics record, so presence flags cannot be checked",
        )
    })?;
    let count = |id: u16| stats.channel_message_counts.get(&id).copied().unwrap_or(0);
    let by_topic = |topic: &str| summary.channels.values().find(|c| c.topic == topic);
    let steps = meta.num_steps as u64;

    let mut ch = Channels::default();
    // Flag false: no message of that modality may exist, under any camera name.
    let video_msgs: u64 = summary
        .channels
        .values()
        .filter(|c| c.topic.starts_with("/camera/"))
        .map(|c| count(c.id))
        .sum();
    let flags = [
        (
            "video",
            meta.has.video,
            "/camera/*/image".to_string(),
            video_msgs,
        ),
        (
            "proprio",
            meta.has.proprio,
            PROPRIO_TOPIC.to_string(),
            by_topic(PROPRIO_TOPIC).map_or(0, |c| count(c.id)),
        ),
        (
            "action",
            meta.has.action,
            ACTION_TOPIC.to_string(),
            by_topic(ACTION_TOPIC).map_or(0, |c| count(c.id)),
        ),
    ];
    for (modality, flag, topic, n) in flags {
        if flag != (n > 0) {
            return Err(DataError::LyingFlag {
                path: path.into(),
                modality,
                flag,
                topic,
                count: n,
            });
        }
    }
    for cam in &meta.info.cameras {
        let topic = camera_topic(&cam.name);
        let c = by_topic(&topic);
        let n = c.map_or(0, |c| count(c.id));
        if n != steps {
            return Err(DataError::StepCount {
                path: path.into(),
                topic,
                expected: steps,
                found: n,
            });
        }
        ch.cameras.push(c.map(|c| c.id));
        let goal = by_topic(&goal_topic(&cam.name)).filter(|c| count(c.id) > 0);
        ch.goals.push(goal.map(|c| c.id));
    }
    for (topic, declared, slot) in [
        (PROPRIO_TOPIC, meta.has.proprio, &mut ch.proprio),
        (ACTION_TOPIC, meta.has.action, &mut ch.action),
    ] {
        if !declared {
            continue;
        }
        let c = by_topic(topic).expect("flag check found messages on this topic");
        let schema = c.schema.as_ref().map(|s| s.name.as_str()).unwrap_or("");
        if schema != FLOAT_VECTOR_SCHEMA {
            return Err(DataError::BadMessage {
                path: path.into(),
                topic: topic.into(),
                step: 0,
                reason: format!("schema `{schema}`, expected `{FLOAT_VECTOR_SCHEMA}`"),
            });
        }
        let n = count(c.id);
        if n != steps {
            return Err(DataError::StepCount {
                path: path.into(),
                topic: topic.into(),
                expected: steps,
                found: n,
            });
        }
        *slot = Some(c.id);
    }
    Ok(ch)
}
