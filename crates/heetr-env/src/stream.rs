//! Chunked item streams over a [`SourceReader`], shared by the video reader
//! (`python -m heetr_env.video`, [`crate::video`]) and the LeRobot reader
//! (`python -m heetr_env.lerobot DIR`, [`crate::lerobot`]). Each reader has its own `open` op and
//! both answer `next {max}` with the next at most `max` steps of the item (a video file, an
//! episode) being read: blobs `image/<camera>` u8 `[n, H, W, 3]` and, when the item has them,
//! `proprio` and `action` f64 `[n, D]`, with `{n, done}` in the header.

use std::time::Duration;

use serde_json::{json, Value};

use crate::protocol::{Dtype, Message};
use crate::reader::{f32s, ReaderError, SourceReader};
use crate::robomimic::CameraShape;

/// Bytes of one `next` reply the importers aim for: bounds memory whatever the item's length.
pub const CHUNK_BYTES: usize = 32 << 20;

/// The arrays of one item, as `next` sends them.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Layout {
    pub cameras: Vec<CameraShape>,
    /// Proprio width (`None`: the item has no proprio).
    pub proprio: Option<usize>,
    /// Action width (`None`: the item has no actions).
    pub action: Option<usize>,
}

impl Layout {
    /// Steps per `next` request so one reply stays near [`CHUNK_BYTES`].
    pub fn steps_per_chunk(&self) -> usize {
        let per_step: usize = self
            .cameras
            .iter()
            .map(CameraShape::frame_bytes)
            .sum::<usize>()
            + 8 * (self.proprio.unwrap_or(0) + self.action.unwrap_or(0));
        (CHUNK_BYTES / per_step.max(1)).max(1)
    }
}

/// The next steps of the item being read.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Chunk {
    /// Steps in this chunk (0 is possible with `done`).
    pub n: usize,
    /// No steps follow.
    pub done: bool,
    /// Per camera of the layout: `n * H * W * 3` bytes, upright rgb8.
    pub images: Vec<Vec<u8>>,
    /// Row-major `[n, D]`, rounded from f64 to f32 once.
    pub proprio: Option<Vec<f32>>,
    pub action: Option<Vec<f32>>,
}

/// `next {max}`: the next at most `max` steps, checked against `layout`.
pub fn next_chunk(
    reader: &mut SourceReader,
    max: usize,
    layout: &Layout,
    timeout: Duration,
) -> Result<Chunk, ReaderError> {
    let op = "next";
    let mut reply = reader.request(op, Message::new(json!({"op": op, "max": max})), timeout)?;
    let n = reply.header.get("n").and_then(Value::as_u64);
    let done = reply.header.get("done").and_then(Value::as_bool);
    let (Some(n), Some(done)) = (n, done) else {
        return Err(reader.reply_error(op, "no `n` or `done` in the header".into()));
    };
    let n = n as usize;
    if n > max {
        return Err(reader.reply_error(op, format!("{n} steps for max {max}")));
    }
    let mut images = Vec::with_capacity(layout.cameras.len());
    for c in &layout.cameras {
        let shape = [n, c.height as usize, c.width as usize, 3];
        let name = format!("image/{}", c.name);
        images.push(reader.take(op, &mut reply, &name, Dtype::U8, &shape)?.data);
    }
    let mut vector = |name: &str, dim: Option<usize>| -> Result<Option<Vec<f32>>, ReaderError> {
        match dim {
            None => Ok(None),
            Some(d) => Ok(Some(f32s(&reader.take(
                op,
                &mut reply,
                name,
                Dtype::F64,
                &[n, d],
            )?))),
        }
    };
    let proprio = vector("proprio", layout.proprio)?;
    let action = vector("action", layout.action)?;
    Ok(Chunk {
        n,
        done,
        images,
        proprio,
        action,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chunks_stay_near_the_byte_budget() {
        let cam = |name: &str| CameraShape {
            name: name.into(),
            height: 84,
            width: 84,
        };
        let one = Layout {
            cameras: vec![cam("corner")],
            ..Default::default()
        };
        assert_eq!(one.steps_per_chunk(), CHUNK_BYTES / (84 * 84 * 3));
        let ms = Layout {
            cameras: vec![cam("front"), cam("wrist")],
            proprio: Some(6),
            action: Some(6),
        };
        assert_eq!(ms.steps_per_chunk(), CHUNK_BYTES / (2 * 84 * 84 * 3 + 96));
        assert_eq!(Layout::default().steps_per_chunk(), CHUNK_BYTES);
    }
}
