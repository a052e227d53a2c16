//! Episode videos as GIF (pure Rust, no ffmpeg): the goal image on the left, the camera view on
//! the right, scaled 2x so an 84-pixel frame is watchable.

use std::path::Path;

use crate::error::{EvalError, Result};

pub struct VideoRecorder {
    pub width: usize,
    pub height: usize,
    goal: Vec<u8>,
    frames: Vec<Vec<u8>>,
}

const SCALE: usize = 2;
/// Longer episodes are subsampled to at most this many GIF frames.
const MAX_FRAMES: usize = 200;

impl VideoRecorder {
    pub fn new(width: usize, height: usize, goal: Option<&[u8]>) -> Self {
        VideoRecorder {
            width,
            height,
            goal: goal.map_or_else(|| vec![0; width * height * 3], |g| g.to_vec()),
            frames: Vec::new(),
        }
    }
    pub fn set_goal(&mut self, goal: &[u8]) {
        self.goal = goal.to_vec();
    }
    pub fn push(&mut self, frame: &[u8]) {
        self.frames.push(frame.to_vec());
    }

    fn compose(&self, frame: &[u8]) -> Vec<u8> {
        let (w, h) = (self.width, self.height);
        let ow = 2 * w * SCALE + 4;
        let mut out = vec![255u8; ow * h * SCALE * 3];
        for (img, x0) in [(&self.goal[..], 0usize), (frame, w * SCALE + 4)] {
            for y in 0..h * SCALE {
                for x in 0..w * SCALE {
                    let s = ((y / SCALE) * w + x / SCALE) * 3;
                    let d = (y * ow + x0 + x) * 3;
                    out[d..d + 3].copy_from_slice(&img[s..s + 3]);
                }
            }
        }
        out
    }

    /// Writes the GIF (temp file + rename).
    pub fn write_gif(&self, path: &Path, fps: f64) -> Result<()> {
        let every = self.frames.len().div_ceil(MAX_FRAMES).max(1);
        let (ow, oh) = (2 * self.width * SCALE + 4, self.height * SCALE);
        let mut bytes = Vec::new();
        {
            let mut enc = gif::Encoder::new(&mut bytes, ow as u16, oh as u16, &[])
                .map_err(|e| EvalError::Input(format!("{}: {e}", path.display())))?;
            enc.set_repeat(gif::Repeat::Infinite)
                .map_err(|e| EvalError::Input(format!("{}: {e}", path.display())))?;
            let delay = ((100.0 * every as f64 / fps.max(1.0)).round() as u16).clamp(2, 100);
            for f in self.frames.iter().step_by(every) {
                let mut frame =
                    gif::Frame::from_rgb_speed(ow as u16, oh as u16, &self.compose(f), 10);
                frame.delay = delay;
                enc.write_frame(&frame)
                    .map_err(|e| EvalError::Input(format!("{}: {e}", path.display())))?;
            }
        }
        heetr_data::write_atomic(path, &bytes)?;
        Ok(())
    }
}
