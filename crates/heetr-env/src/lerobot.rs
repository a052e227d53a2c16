//! The LeRobot reader, `python -m heetr_env.lerobot DIR` (pyarrow for the parquet files, PyAV for
//! the videos): a local LeRobot dataset, codebase v2.0/v2.1 or v3.0. `open` maps its features
//! (video keys to cameras, `observation.state` to proprio, `action` to action) and checks that
//! every file the selected episodes need exists; `start` reads one episode's parquet rows; its
//! steps then come through [`crate::stream::next_chunk`]. See docs/IMPORT.md.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Duration;

use serde::Deserialize;
use serde_json::json;

use crate::protocol::Message;
use crate::python::PythonEnv;
use crate::reader::{ReaderError, SourceReader};
use crate::robomimic::CameraShape;
use crate::stream::Layout;

pub const MODULE: &str = "heetr_env.lerobot";
/// `open` reads the episode metadata and checks that every needed file exists.
const OPEN_TIMEOUT: Duration = Duration::from_secs(600);
/// `start` reads one data file (up to LeRobot's 100 MB default).
const START_TIMEOUT: Duration = Duration::from_secs(600);
/// One `next` reply (decoding and resizing up to a chunk of frames per camera).
pub const NEXT_TIMEOUT: Duration = Duration::from_secs(600);

/// What to map: `None` takes LeRobot's conventional keys where the dataset has them.
#[derive(Debug, Clone, Default)]
pub struct Mapping {
    /// Cameras (the key after `observation.images.`, or a full feature key); `None`: every
    /// video feature.
    pub cameras: Option<Vec<String>>,
    /// The proprio feature (default `observation.state`, when present).
    pub state: Option<String>,
    /// The action feature (default `action`, when present).
    pub action: Option<String>,
    /// The first N episodes in index order.
    pub max_episodes: Option<usize>,
}

/// One camera: a video feature of the dataset.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
pub struct LerobotCamera {
    /// `front` for `observation.images.front`.
    pub name: String,
    pub key: String,
    /// The size frames are delivered at (`--size`), and the size the dataset declares.
    pub height: u32,
    pub width: u32,
    pub src_height: u32,
    pub src_width: u32,
    /// `info.json`'s `video.codec` (`av1`, `h264`, `hevc`), when it says.
    pub codec: Option<String>,
}

/// One selected episode.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
pub struct LerobotEpisode {
    pub index: u64,
    pub steps: usize,
    /// The episode's (first) task string; `None` if the metadata lists none.
    pub task: Option<String>,
    #[serde(default)]
    pub tasks: Vec<String>,
}

/// What `open` reports.
#[derive(Debug, Clone, Deserialize)]
pub struct LerobotInfo {
    /// Absolute path of the dataset root.
    pub root: String,
    /// `codebase_version` (`v2.1`, `v3.0`).
    pub version: String,
    pub fps: f64,
    pub robot_type: Option<String>,
    pub cameras: Vec<LerobotCamera>,
    pub proprio_key: Option<String>,
    pub proprio_names: Option<Vec<String>>,
    pub action_key: Option<String>,
    pub action_names: Option<Vec<String>>,
    pub episodes: Vec<LerobotEpisode>,
    pub total_episodes: usize,
    /// One line per mapped field (`observation.state (6) -> /proprio, names ...`).
    pub mapped: Vec<String>,
    /// One line per field left out, with the reason.
    pub dropped: Vec<String>,
    pub warnings: Vec<String>,
    pub versions: BTreeMap<String, String>,
}

impl LerobotInfo {
    /// The arrays of every episode's chunks.
    pub fn layout(&self) -> Layout {
        Layout {
            cameras: self
                .cameras
                .iter()
                .map(|c| CameraShape {
                    name: c.name.clone(),
                    height: c.height,
                    width: c.width,
                })
                .collect(),
            proprio: self.proprio_names.as_ref().map(Vec::len),
            action: self.action_names.as_ref().map(Vec::len),
        }
    }
}

/// The running reader of one dataset.
#[derive(Debug)]
pub struct LerobotReader {
    pub source: SourceReader,
}

impl LerobotReader {
    pub fn spawn(python: &PythonEnv, root: &Path) -> Result<LerobotReader, ReaderError> {
        let what = format!("reading the LeRobot dataset {}", root.display());
        Ok(LerobotReader {
            source: SourceReader::spawn(python, MODULE, &[root.as_os_str()], what)?,
        })
    }

    /// Map the features and select episodes; frames will come as `height x width`.
    pub fn open(
        &mut self,
        height: u32,
        width: u32,
        m: &Mapping,
    ) -> Result<LerobotInfo, ReaderError> {
        let msg = Message::new(json!({
            "op": "open", "height": height, "width": width, "cameras": m.cameras,
            "state": m.state, "action": m.action, "max_episodes": m.max_episodes,
        }));
        let reply = self.source.request("open", msg, OPEN_TIMEOUT)?;
        self.source.parse("open", reply)
    }

    /// Start reading episode `index` (its steps then come from `next_chunk`).
    pub fn start(&mut self, index: u64) -> Result<(), ReaderError> {
        let msg = Message::new(json!({"op": "start", "episode": index}));
        self.source.request("start", msg, START_TIMEOUT)?;
        Ok(())
    }
}
