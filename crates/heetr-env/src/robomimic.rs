//! Client of the robomimic reader, `python -m heetr_env.robomimic FILE` (h5py on the Python side;
//! no libhdf5 in the Rust build). Same process machinery and framing as the env server; the ops
//! are `open` (select and check demos) and `demo` (a range of one demo's steps), so a multi-GB
//! file streams in bounded chunks. See docs/IMPORT.md.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

use serde::Deserialize;
use serde_json::json;

use crate::client::Hello;
use crate::error::EnvError;
use crate::protocol::{Dtype, Message};
use crate::python::PythonEnv;
use crate::reader::{f32s, ReaderError, SourceReader};

/// Proprio width: robot0_eef_pos (3) + robot0_eef_quat (4) + robot0_gripper_qpos (2).
pub const PROPRIO_DIM: usize = 9;
/// Action width: OSC_POSE `dx dy dz dax day daz gripper`.
pub const ACTION_DIM: usize = 7;
/// Bytes of one `demo` reply the importer aims for: bounds memory whatever the demo length.
pub const CHUNK_BYTES: usize = 32 << 20;

/// `open` checks every selected demo's shapes and actions: allow for big files.
const OPEN_TIMEOUT: Duration = Duration::from_secs(900);
const DEMO_TIMEOUT: Duration = Duration::from_secs(300);

/// What can go wrong reading a robomimic file.
#[derive(Debug, thiserror::Error)]
pub enum RobomimicError {
    /// The file cannot be imported as it is. The reader's message names the file, the HDF5 group
    /// or field and the fix; `kind` is `not_found`, `not_hdf5`, `bad_layout`, `no_obs`,
    /// `bad_field`, `unknown_camera`, `unknown_filter_key` or `import_error` (h5py missing).
    #[error("{message}")]
    Input { kind: String, message: String },

    /// An unexpected exception in the reader (a corrupt chunk, an h5py bug).
    #[error("reading {}: {message}; reader stderr (last lines):\n{stderr}", .file.display())]
    Failed {
        file: PathBuf,
        message: String,
        stderr: String,
    },

    /// The reader process itself failed (could not start, died, timed out, garbled a frame).
    #[error("the robomimic reader (`python -m heetr_env.robomimic`): {0}")]
    Process(#[from] EnvError),

    /// A reply that does not match what was asked (a reader and binary of different versions).
    #[error("the robomimic reader sent an unexpected reply to `{op}`: {message}")]
    Reply { op: String, message: String },
}

pub type Result<T, E = RobomimicError> = std::result::Result<T, E>;

impl From<ReaderError> for RobomimicError {
    fn from(e: ReaderError) -> RobomimicError {
        match e {
            ReaderError::Input { kind, message } => RobomimicError::Input { kind, message },
            ReaderError::Failed {
                what,
                message,
                stderr,
            } => RobomimicError::Failed {
                file: what.into(),
                message,
                stderr,
            },
            ReaderError::Process { source, .. } => RobomimicError::Process(source),
            ReaderError::Reply { op, message, .. } => RobomimicError::Reply { op, message },
        }
    }
}

/// Which demos and cameras to import.
#[derive(Debug, Clone, Default)]
pub struct Selection {
    /// Camera names (`agentview`; `agentview_image` is accepted too); `None`: every image key.
    pub cameras: Option<Vec<String>>,
    /// Only the demos listed under `/mask/<key>`.
    pub filter_key: Option<String>,
    /// At most this many demos, the first in integer order.
    pub max_demos: Option<usize>,
}

/// One camera of the file: `obs/<name>_image`, uint8 `[N, height, width, 3]`.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
pub struct CameraShape {
    pub name: String,
    pub height: u32,
    pub width: u32,
}

impl CameraShape {
    pub fn frame_bytes(&self) -> usize {
        self.height as usize * self.width as usize * 3
    }
}

/// One selected demo, already checked by the reader.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct DemoInfo {
    /// `demo_<i>`.
    pub name: String,
    pub steps: usize,
    /// All three proprio keys are present (else the episode has no proprio).
    pub proprio: bool,
    #[serde(default)]
    pub proprio_missing: Vec<String>,
    /// From the rewards (robomimic's reward at t is that of the state after action t).
    pub success: bool,
    /// The first transition whose next state is a success.
    pub first_success: Option<usize>,
    /// The transition whose `next_obs` frames are the goal images (when the file has next_obs).
    pub goal: Option<usize>,
    /// The filter keys (`/mask/...`) that list this demo.
    #[serde(default)]
    pub filter_keys: Vec<String>,
}

/// What `open` reports about the file and the selected demos.
#[derive(Debug, Clone, Deserialize)]
pub struct DatasetInfo {
    /// Absolute path of the file.
    pub file: String,
    /// `env_args.env_name` (the task, e.g. `Lift`), when the file has env_args.
    pub env_name: Option<String>,
    pub env_version: Option<String>,
    /// `env_args.env_kwargs.control_freq` (robosuite's default 20 when absent).
    pub control_freq: f64,
    /// `env_kwargs.controller_configs` type (`OSC_POSE`, or `BASIC/OSC_POSE` for robosuite 1.5).
    pub controller: Option<String>,
    /// Selected cameras, in the order asked for (the file's sorted image keys by default).
    pub cameras: Vec<CameraShape>,
    pub available_cameras: Vec<String>,
    /// Selected demos, integer-sorted (`demo_2` before `demo_10`).
    pub demos: Vec<DemoInfo>,
    /// Demos in the whole file.
    pub total_demos: usize,
    /// Filter key -> number of demos it lists.
    pub filter_keys: BTreeMap<String, usize>,
    /// What the import leaves out (`states`, `rewards`, `obs/object`, ...).
    pub dropped: Vec<String>,
    pub warnings: Vec<String>,
    /// h5py, hdf5, numpy versions of the reader.
    pub versions: BTreeMap<String, String>,
}

impl DatasetInfo {
    /// Steps per `demo` request so one reply stays near [`CHUNK_BYTES`].
    pub fn steps_per_chunk(&self) -> usize {
        let per_step: usize = self
            .cameras
            .iter()
            .map(CameraShape::frame_bytes)
            .sum::<usize>()
            + 8 * (PROPRIO_DIM + ACTION_DIM);
        (CHUNK_BYTES / per_step).max(1)
    }
}

/// Steps `[start, stop)` of one demo. Frames are upright rgb8, row-major, contiguous per camera.
#[derive(Debug, Clone, PartialEq)]
pub struct DemoChunk {
    pub start: usize,
    pub stop: usize,
    /// Per selected camera: `(stop - start) * H * W * 3` bytes.
    pub images: Vec<Vec<u8>>,
    /// Row-major `[n, 7]`, rounded from the file's float64 to f32 once.
    pub actions: Vec<f32>,
    /// Row-major `[n, 9]` when the demo has proprio.
    pub proprio: Option<Vec<f32>>,
    /// Per camera, the goal frame, when asked for.
    pub goal: Option<Vec<Vec<u8>>>,
}

impl DemoChunk {
    pub fn len(&self) -> usize {
        self.stop - self.start
    }
    pub fn is_empty(&self) -> bool {
        self.stop == self.start
    }
}

/// A running reader for one file (on the shared [`SourceReader`]).
pub struct RobomimicReader {
    source: SourceReader,
    file: PathBuf,
    cameras: Vec<CameraShape>,
}

impl std::fmt::Debug for RobomimicReader {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RobomimicReader")
            .field("file", &self.file)
            .field("source", &self.source)
            .finish()
    }
}

impl RobomimicReader {
    /// Start the reader on `file` and greet it (a missing h5py is reported here).
    pub fn spawn(python: &PythonEnv, file: &Path) -> Result<RobomimicReader> {
        // `what` is the file: an unexpected exception reads "reading FILE: ..."
        let source = SourceReader::spawn(
            python,
            "heetr_env.robomimic",
            &[file.as_os_str()],
            file.display().to_string(),
        )?;
        Ok(RobomimicReader {
            source,
            file: file.to_path_buf(),
            cameras: Vec::new(),
        })
    }

    pub fn hello(&self) -> &Hello {
        self.source.hello()
    }

    /// Open the file, select demos and cameras, and check every selected demo.
    pub fn open(&mut self, sel: &Selection) -> Result<DatasetInfo> {
        let msg = Message::new(json!({
            "op": "open", "cameras": sel.cameras, "filter_key": sel.filter_key,
            "max_demos": sel.max_demos,
        }));
        let reply = self.source.request("open", msg, OPEN_TIMEOUT)?;
        let info: DatasetInfo = self.source.parse("open", reply)?;
        self.cameras = info.cameras.clone();
        Ok(info)
    }

    /// Steps `[start, stop)` of `demo`; `with_goal` adds the demo's goal frames.
    pub fn read(
        &mut self,
        demo: &DemoInfo,
        start: usize,
        stop: usize,
        with_goal: bool,
    ) -> Result<DemoChunk> {
        let goal = demo.goal.filter(|_| with_goal);
        let msg = Message::new(json!({
            "op": "demo", "name": demo.name, "start": start, "stop": stop, "goal": goal,
        }));
        let mut reply = self.source.request("demo", msg, DEMO_TIMEOUT)?;
        let n = stop - start;
        let src = &self.source;
        let mut take = |name: &str, dtype: Dtype, shape: &[usize]| {
            src.take("demo", &mut reply, name, dtype, shape)
        };
        let mut images = Vec::with_capacity(self.cameras.len());
        for c in &self.cameras {
            let shape = [n, c.height as usize, c.width as usize, 3];
            images.push(take(&format!("image/{}", c.name), Dtype::U8, &shape)?.data);
        }
        let floats = |b: crate::protocol::Blob| f32s(&b);
        let actions = floats(take("action", Dtype::F64, &[n, ACTION_DIM])?);
        let proprio = if demo.proprio {
            Some(floats(take("proprio", Dtype::F64, &[n, PROPRIO_DIM])?))
        } else {
            None
        };
        let goal = match goal {
            None => None,
            Some(_) => {
                let mut g = Vec::with_capacity(self.cameras.len());
                for c in &self.cameras {
                    let shape = [c.height as usize, c.width as usize, 3];
                    g.push(take(&format!("goal/{}", c.name), Dtype::U8, &shape)?.data);
                }
                Some(g)
            }
        };
        Ok(DemoChunk {
            start,
            stop,
            images,
            actions,
            proprio,
            goal,
        })
    }

    /// Stop the reader cleanly.
    pub fn close(self) -> Result<()> {
        self.source.close()?;
        Ok(())
    }
}
