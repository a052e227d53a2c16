//! Evaluation-time policy: a rolling window over a running episode.
//!
//! Each frame is encoded once, when it arrives, and its features are cached for the W steps it
//! stays in the window; a control step then encodes only the new frame(s) and runs the
//! transformer once. PLEX re-encodes all 30 frames every step (`cache_frames = false` does that,
//! for comparison). Crops are centred (see `encoder.rs`), so the cached features are exactly the
//! ones a full forward pass computes, and the actions equal the full-window forward pass.
//!
//! Until W steps have passed the window is left-padded, as in training. The action history holds
//! the policy's own past actions (as PLEX); they are fed only if `use_actions` is set.

use std::collections::VecDeque;

use burn::tensor::Tensor;

use crate::error::{HeetrError, Result};
use crate::input::BatchPresence;
use crate::model::{Features, Heetr, StepData};

/// What the policy feeds the model.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PolicyOptions {
    /// Feed proprio (when given to `act`); otherwise its placeholder.
    pub use_proprio: bool,
    /// Feed the policy's own past actions; otherwise the action placeholder (PLEX masks them).
    pub use_actions: bool,
    /// Cache each frame's encoder output (true) or re-encode the window every step (PLEX).
    pub cache_frames: bool,
}

impl Default for PolicyOptions {
    fn default() -> Self {
        Self {
            use_proprio: true,
            use_actions: false,
            cache_frames: true,
        }
    }
}

/// A running episode's state.
pub struct Policy {
    model: Heetr,
    opts: PolicyOptions,
    goal: Option<Tensor<2>>,
    feats: VecDeque<Tensor<2>>,
    raw: VecDeque<Vec<Vec<u8>>>,
    proprio: VecDeque<Vec<f32>>,
    actions: VecDeque<Vec<f32>>,
    timesteps: VecDeque<u32>,
    t: u32,
}

impl Policy {
    /// Wraps an inference copy of `model` (`inference()`: no autodiff, no dropout, BN running stats).
    pub fn new(model: &Heetr, opts: PolicyOptions) -> Self {
        Self {
            model: model.inference(),
            opts,
            goal: None,
            feats: VecDeque::new(),
            raw: VecDeque::new(),
            proprio: VecDeque::new(),
            actions: VecDeque::new(),
            timesteps: VecDeque::new(),
            t: 0,
        }
    }

    /// The wrapped model.
    pub fn model(&self) -> &Heetr {
        &self.model
    }

    fn check_images(&self, imgs: &[&[u8]], what: &str) -> Result<()> {
        let cfg = self.model.config();
        let s = cfg.image_size;
        if imgs.len() != cfg.cameras.len() {
            return Err(HeetrError::Input(format!(
                "{what}: {} images for {} cameras",
                imgs.len(),
                cfg.cameras.len()
            )));
        }
        for (i, im) in imgs.iter().enumerate() {
            if im.len() != s * s * 3 {
                return Err(HeetrError::Input(format!(
                    "{what}[{}]: {} bytes, expected {s}x{s}x3",
                    cfg.cameras[i],
                    im.len()
                )));
            }
        }
        Ok(())
    }

    fn encode_step(&self, imgs: &[&[u8]]) -> Tensor<2> {
        let f: Vec<Tensor<2>> = imgs
            .iter()
            .enumerate()
            .map(|(c, im)| self.model.encode_camera(c, im, 1, false))
            .collect();
        Tensor::cat(f, 1)
    }

    /// Starts an episode with one goal image per camera (HWC u8).
    pub fn reset(&mut self, goal: &[&[u8]]) -> Result<()> {
        self.check_images(goal, "goal")?;
        self.goal = Some(self.encode_step(goal));
        self.feats.clear();
        self.raw.clear();
        self.proprio.clear();
        self.actions.clear();
        self.timesteps.clear();
        self.t = 0;
        Ok(())
    }

    /// One control step: the newest frame per camera and, optionally, proprio. Returns a_t.
    pub fn act(&mut self, frames: &[&[u8]], proprio: Option<&[f32]>) -> Result<Vec<f32>> {
        let goal = self
            .goal
            .clone()
            .ok_or_else(|| HeetrError::Input("Policy::act before reset".into()))?;
        self.check_images(frames, "frames")?;
        let cfg = self.model.config().clone();
        let (w, p, a, e) = (cfg.window, cfg.proprio_dim, cfg.action_dim, cfg.embed_dim());
        if let Some(pv) = proprio {
            if pv.len() != p {
                return Err(HeetrError::Input(format!(
                    "proprio has {} values, expected {p}",
                    pv.len()
                )));
            }
        }
        if self.feats.len() == w || self.raw.len() == w {
            self.feats.pop_front();
            self.raw.pop_front();
            self.proprio.pop_front();
            self.actions.pop_front();
            self.timesteps.pop_front();
        }
        if self.opts.cache_frames {
            self.feats.push_back(self.encode_step(frames));
        } else {
            self.raw
                .push_back(frames.iter().map(|f| f.to_vec()).collect());
        }
        self.proprio
            .push_back(proprio.map_or_else(|| vec![0.0; p], |v| v.to_vec()));
        self.actions.push_back(vec![0.0; a]); // a_t is unknown; causality keeps it out of â_t
        self.timesteps.push_back(self.t);
        let n = self.proprio.len();
        let pad = w - n;
        let dev = self.model.device();

        let steps = if self.opts.cache_frames {
            self.feats.iter().cloned().collect::<Vec<_>>()
        } else {
            // Re-encode the whole window, one encoder call per camera.
            let mut per_cam = Vec::new();
            for c in 0..cfg.cameras.len() {
                let bytes: Vec<u8> = self.raw.iter().flat_map(|s| s[c].iter().copied()).collect();
                per_cam.push(self.model.encode_camera(c, &bytes, n, false));
            }
            vec![Tensor::cat(per_cam, 1)]
        };
        let mut rows = Vec::with_capacity(steps.len() + 1);
        if pad > 0 {
            rows.push(Tensor::<2>::zeros([pad, e], &dev));
        }
        rows.extend(steps);
        let feats = Features {
            goal,
            frames: Tensor::cat(rows, 0).reshape([1, w, e]),
        };

        let mut pv = vec![0.0f32; pad * p];
        self.proprio.iter().for_each(|v| pv.extend_from_slice(v));
        let mut av = vec![0.0f32; pad * a];
        self.actions.iter().for_each(|v| av.extend_from_slice(v));
        let mut mask = vec![false; pad];
        mask.extend(std::iter::repeat_n(true, n));
        let mut ts = vec![0u32; pad];
        ts.extend(self.timesteps.iter().copied());
        let presence = BatchPresence {
            video: vec![true],
            proprio: vec![self.opts.use_proprio && proprio.is_some()],
            action: vec![self.opts.use_actions],
        };
        let d = StepData {
            batch: 1,
            proprio: &pv,
            action: &av,
            presence: &presence,
            valid: &mask,
            timesteps: &ts,
        };
        let out = self.model.forward_features(&feats, d, false);
        let act: Vec<f32> = out
            .action_pred
            .narrow(1, w - 1, 1)
            .reshape([a])
            .into_data()
            .try_to_vec::<f32>()
            .map_err(|e| HeetrError::Input(format!("reading the action: {e:?}")))?;
        *self.actions.back_mut().expect("pushed above") = act.clone();
        self.t += 1;
        Ok(act)
    }
}
