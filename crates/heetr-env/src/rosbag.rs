//! Client of the ROS 2 bag reader, `python -m heetr_env.rosbag` (`mcap` + `mcap-ros2-support`
//! on the Python side: CDR decoding with the bag's own message definitions, no ROS install).
//! `open` reads every mapped message once, synchronises the streams on the primary camera's
//! clock and splits episodes; `start {index}` picks an episode, whose steps then come through
//! [`crate::stream::next_chunk`]. See docs/IMPORT.md.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Duration;

use serde::Deserialize;
use serde_json::{json, Value};

use crate::protocol::Message;
use crate::python::PythonEnv;
use crate::reader::{ReaderError, SourceReader};

pub const MODULE: &str = "heetr_env.rosbag";
/// `open` reads every mapped message of every bag.
const OPEN_TIMEOUT: Duration = Duration::from_secs(3600);
const START_TIMEOUT: Duration = Duration::from_secs(60);
/// One `next` reply decodes up to a chunk of frames.
pub const NEXT_TIMEOUT: Duration = Duration::from_secs(600);

/// One camera of a bag.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
pub struct BagCamera {
    pub name: String,
    pub topic: String,
    /// `sensor_msgs/msg/Image` or `sensor_msgs/msg/CompressedImage`.
    #[serde(rename = "type")]
    pub msg_type: String,
    /// `[height, width]` of its first frame in the bag.
    pub source_shape: Option<Vec<u32>>,
}

/// One bag as `open` found it.
#[derive(Debug, Clone, Deserialize)]
pub struct BagInfo {
    /// Absolute path of the bag (an .mcap file or a rosbag2 directory).
    pub path: String,
    /// Its .mcap files, in order.
    pub files: Vec<String>,
    /// Every topic of the bag and its message type.
    pub topics: BTreeMap<String, String>,
    /// The camera whose frames are the steps.
    pub primary: String,
    /// Frames of the primary camera in the bag.
    pub frames: usize,
    pub cameras: Vec<BagCamera>,
    /// Element names of `proprio` / `action` (joint names, `linear.x`, ...).
    pub names: BTreeMap<String, Vec<String>>,
}

/// One episode: a segment of one bag's primary-camera frames.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct BagEpisode {
    /// Index into [`OpenInfo::bags`].
    pub bag: usize,
    /// Segment of the bag (0 unless a `split_gap` cut it).
    pub segment: usize,
    pub steps: usize,
    /// Frames at the segment's start dropped because a mapped stream had no message yet.
    pub dropped_leading: usize,
    /// Log times of the first and last step, ns.
    pub start_ns: u64,
    pub end_ns: u64,
    /// 1 / median interval of the primary camera's frames in this episode.
    pub control_hz: f64,
}

/// What `open` reports.
#[derive(Debug, Clone, Deserialize)]
pub struct OpenInfo {
    pub bags: Vec<BagInfo>,
    pub episodes: Vec<BagEpisode>,
    pub warnings: Vec<String>,
    /// mcap, mcap_ros2_support, pillow, numpy versions of the reader.
    pub versions: BTreeMap<String, String>,
}

/// A running bag reader.
#[derive(Debug)]
pub struct RosbagReader {
    pub source: SourceReader,
}

impl RosbagReader {
    /// Start the reader and greet it (missing `mcap` / `mcap-ros2-support` is reported here).
    pub fn spawn(python: &PythonEnv, what: String) -> Result<RosbagReader, ReaderError> {
        Ok(RosbagReader {
            source: SourceReader::spawn(python, MODULE, &[], what)?,
        })
    }

    pub fn hello(&self) -> &crate::Hello {
        self.source.hello()
    }

    /// Read and synchronise `bags` as `mapping` says (the JSON form of the mapping TOML:
    /// `cameras [{name, topic, role}]`, `proprio` / `action` `{topic, fields, joints}`).
    pub fn open(
        &mut self,
        bags: &[PathBuf],
        mapping: &Value,
        size: (u32, u32),
        split_gap: Option<f64>,
    ) -> Result<OpenInfo, ReaderError> {
        let bags: Vec<String> = bags.iter().map(|b| b.display().to_string()).collect();
        let msg = Message::new(json!({
            "op": "open", "bags": bags, "mapping": mapping, "size": [size.0, size.1],
            "split_gap": split_gap,
        }));
        let reply = self.source.request("open", msg, OPEN_TIMEOUT)?;
        self.source.parse("open", reply)
    }

    /// Read episode `index` of `open`'s list from its first step: the following `next`
    /// requests ([`crate::stream::next_chunk`]) return its steps.
    pub fn start(&mut self, index: usize) -> Result<(), ReaderError> {
        let msg = Message::new(json!({"op": "start", "index": index}));
        self.source.request("start", msg, START_TIMEOUT)?;
        Ok(())
    }

    pub fn close(self) -> Result<(), ReaderError> {
        self.source.close()
    }
}
