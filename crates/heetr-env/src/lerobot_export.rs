//! Client of the LeRobot v3.0 writer, `python -m heetr_env.lerobot_export` (pyarrow + PyAV on
//! the Python side). The Rust side reads the HEETR episodes and sends their frames and vectors;
//! Python encodes the videos and writes the parquet files and metadata. See docs/IMPORT.md,
//! section "Export to LeRobot".

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Duration;

use serde::Deserialize;
use serde_json::json;

use crate::protocol::{Blob, Dtype, Message};
use crate::python::PythonEnv;
use crate::reader::{ReaderError, SourceReader};

pub const MODULE: &str = "heetr_env.lerobot_export";
/// Bytes of frames per `frames` request.
pub const CHUNK_BYTES: usize = 32 << 20;
const SHORT: Duration = Duration::from_secs(120);
/// Encoding a chunk of frames (AV1 is slow on 2 cores) or writing the parquet files.
const LONG: Duration = Duration::from_secs(1800);

/// One camera of the export: `observation.images.<name>`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ExportCamera {
    pub name: String,
    pub height: u32,
    pub width: u32,
}

/// What the dataset will hold.
#[derive(Debug, Clone)]
pub struct CreateSpec<'a> {
    pub root: &'a Path,
    pub fps: f64,
    pub robot_type: Option<&'a str>,
    /// `av1` (libsvtav1, LeRobot's default), `h264` or `hevc`.
    pub codec: &'a str,
    pub crf: u32,
    pub cameras: &'a [ExportCamera],
    /// Element names of `observation.state` / `action`, when the episodes have them.
    pub state: Option<&'a [String]>,
    pub action: Option<&'a [String]>,
}

/// What `finish` reports.
#[derive(Debug, Clone, Deserialize)]
pub struct Finished {
    pub episodes: usize,
    pub frames: usize,
    pub tasks: usize,
    pub files: Vec<String>,
}

/// A running writer.
#[derive(Debug)]
pub struct LerobotWriter {
    pub source: SourceReader,
    /// pyarrow, av, numpy versions.
    pub versions: BTreeMap<String, String>,
}

impl LerobotWriter {
    pub fn spawn(python: &PythonEnv, what: String) -> Result<LerobotWriter, ReaderError> {
        Ok(LerobotWriter {
            source: SourceReader::spawn(python, MODULE, &[], what)?,
            versions: BTreeMap::new(),
        })
    }

    pub fn create(&mut self, spec: &CreateSpec<'_>) -> Result<(), ReaderError> {
        let fps = if (spec.fps - spec.fps.round()).abs() < 1e-9 {
            json!(spec.fps.round() as i64)
        } else {
            json!(spec.fps)
        };
        let cams: Vec<_> = spec
            .cameras
            .iter()
            .map(|c| json!({"name": c.name, "height": c.height, "width": c.width}))
            .collect();
        let msg = Message::new(json!({
            "op": "create", "root": spec.root, "fps": fps, "robot_type": spec.robot_type,
            "codec": spec.codec, "crf": spec.crf, "cameras": cams, "state": spec.state,
            "action": spec.action,
        }));
        let reply = self.source.request("create", msg, SHORT)?;
        if let Some(v) = reply.header.get("versions") {
            self.versions = serde_json::from_value(v.clone()).unwrap_or_default();
        }
        Ok(())
    }

    pub fn episode(&mut self, index: usize, task: &str, length: usize) -> Result<(), ReaderError> {
        let msg =
            Message::new(json!({"op": "episode", "index": index, "task": task, "length": length}));
        self.source.request("episode", msg, SHORT)?;
        Ok(())
    }

    /// `n` frames: per camera `n * H * W * 3` bytes, and row-major `[n, D]` vectors.
    pub fn frames(
        &mut self,
        n: usize,
        cameras: &[ExportCamera],
        images: &[&[u8]],
        state: Option<&[f32]>,
        action: Option<&[f32]>,
    ) -> Result<(), ReaderError> {
        let mut msg = Message::new(json!({"op": "frames"}));
        for (c, im) in cameras.iter().zip(images) {
            msg = msg.with_blob(Blob {
                name: format!("image/{}", c.name),
                dtype: Dtype::U8,
                shape: vec![n, c.height as usize, c.width as usize, 3],
                data: im.to_vec(),
            });
        }
        for (name, v) in [("state", state), ("action", action)] {
            if let Some(v) = v {
                msg = msg.with_blob(Blob {
                    name: name.into(),
                    dtype: Dtype::F32,
                    shape: vec![n, v.len() / n.max(1)],
                    data: v.iter().flat_map(|x| x.to_le_bytes()).collect(),
                });
            }
        }
        self.source.request("frames", msg, LONG)?;
        Ok(())
    }

    pub fn end_episode(&mut self) -> Result<(), ReaderError> {
        self.source.request(
            "end_episode",
            Message::new(json!({"op": "end_episode"})),
            LONG,
        )?;
        Ok(())
    }

    /// Flush the videos and write the parquet files and metadata.
    pub fn finish(&mut self) -> Result<Finished, ReaderError> {
        let reply = self
            .source
            .request("finish", Message::new(json!({"op": "finish"})), LONG)?;
        self.source.parse("finish", reply)
    }

    pub fn close(self) -> Result<(), ReaderError> {
        self.source.close()
    }
}
