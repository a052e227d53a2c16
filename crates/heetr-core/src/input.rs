//! The model's input: plain host buffers, validated against the config, so a trainer converts a
//! sampler batch without touching burn. Images stay `u8` until the encoder.

use crate::config::ModelConfig;
use crate::error::{HeetrError, Result};

/// Per-sample presence of each modality in a batch, length B each: the flags of heetr-data's
/// per-episode `Presence` for each window's episode, as the model takes them.
#[derive(Debug, Clone, PartialEq)]
pub struct BatchPresence {
    /// Video (all cameras and the goal image).
    pub video: Vec<bool>,
    /// Proprioceptive state.
    pub proprio: Vec<bool>,
    /// Actions.
    pub action: Vec<bool>,
}

impl BatchPresence {
    /// Every modality present for all `batch` samples (an MS batch).
    pub fn all(batch: usize) -> Self {
        Self {
            video: vec![true; batch],
            proprio: vec![true; batch],
            action: vec![true; batch],
        }
    }
}

/// One batch of B windows of W steps.
///
/// Layouts (row-major):
/// - `goal[c]`: camera `c`'s goal image per sample, `[B, S, S, 3]` u8 (S = `image_size`).
/// - `frames[c]`: camera `c`'s frames, `[B, W, S, S, 3]` u8.
/// - `proprio`: `[B, W, P]`; `action`: `[B, W, A]` (values at absent or padded entries are ignored).
/// - `valid`: `[B, W]`, true = a real step. Padding is on the LEFT (the window ends at the
///   newest step), as PLEX's sampler and the rolling eval window.
/// - `timesteps`: `[B, W]` absolute episode step, used only by `position = timestep`.
#[derive(Debug, Clone)]
pub struct ModelInput {
    /// B.
    pub batch: usize,
    /// W (must equal the config's window).
    pub window: usize,
    /// Goal images per camera.
    pub goal: Vec<Vec<u8>>,
    /// Frames per camera.
    pub frames: Vec<Vec<u8>>,
    /// Proprio values.
    pub proprio: Vec<f32>,
    /// Action values (also the L_A target).
    pub action: Vec<f32>,
    /// Per-sample modality presence.
    pub presence: BatchPresence,
    /// Real (true) or padded (false) step.
    pub valid: Vec<bool>,
    /// Absolute episode timesteps.
    pub timesteps: Vec<u32>,
}

impl ModelInput {
    /// Builds and validates an input from host buffers (layouts on [`ModelInput`]).
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        cfg: &ModelConfig,
        batch: usize,
        goal: Vec<Vec<u8>>,
        frames: Vec<Vec<u8>>,
        proprio: Vec<f32>,
        action: Vec<f32>,
        presence: BatchPresence,
        valid: Vec<bool>,
        timesteps: Vec<u32>,
    ) -> Result<Self> {
        let input = Self {
            batch,
            window: cfg.window,
            goal,
            frames,
            proprio,
            action,
            presence,
            valid,
            timesteps,
        };
        input.validate(cfg)?;
        Ok(input)
    }

    /// A batch of zeros with everything present and real: handy for tests and benchmarks.
    pub fn zeros(cfg: &ModelConfig, batch: usize) -> Self {
        let (w, s) = (cfg.window, cfg.image_size);
        let c = cfg.cameras.len();
        Self {
            batch,
            window: w,
            goal: vec![vec![0; batch * s * s * 3]; c],
            frames: vec![vec![0; batch * w * s * s * 3]; c],
            proprio: vec![0.0; batch * w * cfg.proprio_dim],
            action: vec![0.0; batch * w * cfg.action_dim],
            presence: BatchPresence::all(batch),
            valid: vec![true; batch * w],
            timesteps: (0..batch * w).map(|i| (i % w) as u32).collect(),
        }
    }

    /// Checks every buffer's length against the config.
    pub fn validate(&self, cfg: &ModelConfig) -> Result<()> {
        let (b, w, s) = (self.batch, self.window, cfg.image_size);
        let bad = |m: String| Err(HeetrError::Input(m));
        if b == 0 {
            return bad("batch must be > 0".into());
        }
        if w != cfg.window {
            return bad(format!("window {w} != config window {}", cfg.window));
        }
        let nc = cfg.cameras.len();
        if self.goal.len() != nc || self.frames.len() != nc {
            return bad(format!(
                "{} goal / {} frame buffers for {nc} cameras",
                self.goal.len(),
                self.frames.len()
            ));
        }
        for (c, name) in cfg.cameras.iter().enumerate() {
            if self.goal[c].len() != b * s * s * 3 {
                return bad(format!(
                    "goal[{name}] has {} bytes, expected [B={b}, {s}, {s}, 3] = {}",
                    self.goal[c].len(),
                    b * s * s * 3
                ));
            }
            if self.frames[c].len() != b * w * s * s * 3 {
                return bad(format!(
                    "frames[{name}] has {} bytes, expected [B={b}, W={w}, {s}, {s}, 3] = {}",
                    self.frames[c].len(),
                    b * w * s * s * 3
                ));
            }
        }
        for (name, len, want) in [
            ("proprio", self.proprio.len(), b * w * cfg.proprio_dim),
            ("action", self.action.len(), b * w * cfg.action_dim),
            ("valid", self.valid.len(), b * w),
            ("timesteps", self.timesteps.len(), b * w),
            ("presence.video", self.presence.video.len(), b),
            ("presence.proprio", self.presence.proprio.len(), b),
            ("presence.action", self.presence.action.len(), b),
        ] {
            if len != want {
                return bad(format!("{name} has {len} values, expected {want}"));
            }
        }
        Ok(())
    }
}
