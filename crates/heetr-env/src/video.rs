//! The video reader, `python -m heetr_env.video` (PyAV: FFmpeg's decoders, AV1 included): one
//! process for every file of a `heetr import video`, one file open at a time. `open` probes a
//! file and sets the output size, frame rate and camera name; the frames then come through
//! [`crate::stream::next_chunk`], resized to cover the size and centre-cropped, resampled to the rate by
//! the nearest frame (python/heetr_env/decode.py states both rules).

use std::path::Path;
use std::time::Duration;

use serde::Deserialize;
use serde_json::json;

use crate::protocol::Message;
use crate::python::PythonEnv;
use crate::reader::{ReaderError, SourceReader};
use crate::robomimic::CameraShape;
use crate::stream::Layout;

pub const MODULE: &str = "heetr_env.video";
const OPEN_TIMEOUT: Duration = Duration::from_secs(120);
/// One `next` reply (decoding and resizing up to a chunk of frames).
pub const NEXT_TIMEOUT: Duration = Duration::from_secs(600);

/// What `open` reports about one video file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct VideoInfo {
    /// Absolute path.
    pub file: String,
    /// FFmpeg's decoder (`h264`, `hevc`, `libdav1d` for AV1, `vp9`, ...).
    pub codec: String,
    /// The source frames' size.
    pub width: u32,
    pub height: u32,
    /// The stream's average frame rate, and the output rate (`--fps`, else the same).
    pub src_fps: f64,
    pub fps: f64,
    /// Seconds and frames as the container states them (not all containers do).
    pub duration: Option<f64>,
    pub frames: Option<u64>,
    pub pix_fmt: Option<String>,
}

/// The running reader.
#[derive(Debug)]
pub struct VideoReader {
    pub source: SourceReader,
}

impl VideoReader {
    /// Start the reader; `source` (the input directory or first file) names it in messages.
    pub fn spawn(python: &PythonEnv, source: &Path) -> Result<VideoReader, ReaderError> {
        let what = format!("reading videos of {}", source.display());
        Ok(VideoReader {
            source: SourceReader::spawn(python, MODULE, &[], what)?,
        })
    }

    /// Open `path`; frames follow as `height x width`, at `fps` (None: the file's rate), under
    /// the name `camera`. Returns the file's facts and the layout of its chunks.
    pub fn open(
        &mut self,
        path: &Path,
        height: u32,
        width: u32,
        fps: Option<f64>,
        camera: &str,
    ) -> Result<(VideoInfo, Layout), ReaderError> {
        let msg = Message::new(json!({
            "op": "open", "path": path, "height": height, "width": width, "fps": fps,
            "camera": camera,
        }));
        let reply = self.source.request("open", msg, OPEN_TIMEOUT)?;
        let info: VideoInfo = self.source.parse("open", reply)?;
        let layout = Layout {
            cameras: vec![CameraShape {
                name: camera.to_string(),
                height,
                width,
            }],
            proprio: None,
            action: None,
        };
        Ok((info, layout))
    }
}
