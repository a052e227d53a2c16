//! The HEETR model (paper section 2, Figure 1).
//!
//! # Token layout
//! With C cameras, S = C + 2 tokens per step and N = 1 + W*S tokens:
//! ```text
//! index 0                : goal token     = goal_proj([enc_c(goal_c) for c])        (no position)
//! index 1 + t*S + c      : camera c, step t = image_tokens[c](enc_c(frame_{c,t}))  + pos(t)
//! index 1 + t*S + C      : proprio, step t  = proprio_encoder(p_t)                 + pos(t)
//! index 1 + t*S + C + 1  : action, step t   = action_encoder(a_t)                  + pos(t)
//! ```
//! A modality that is absent for a sample, or a padded step, gets that modality's learnable
//! placeholder instead of its encoder output (before the position is added). The goal token uses
//! the goal placeholder when the sample has no video. A modality in `masked_inputs` always gets its
//! placeholder (it is still a loss target).
//!
//! Heads read the final-LN transformer output:
//! - the action head at the proprio token of step t (the last observation token), so â_t sees the
//!   goal, steps < t and the observations of step t, never a_t itself;
//! - the image-embedding head at the action token of step t (everything known up to t, a_t
//!   included); its output at t is trained against the encoder embedding at t + k.
//!
//! Attention is causal; padded steps' tokens are also blocked as keys. The goal is never padded,
//! so every query row has at least one key.

use std::sync::{Arc, Mutex};

use burn::module::{Module, Param};
use burn::nn::{
    Dropout, DropoutConfig, Embedding, EmbeddingConfig, LayerNorm, LayerNormConfig, Linear,
    LinearConfig,
};
use burn::tensor::activation::{relu, tanh};
use burn::tensor::{Bool, Device, Int, Tensor, TensorData};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::config::{ActionHead, InputModality, ModelConfig, PositionKind};
use crate::encoder::{frames_to_tensor, random_offsets, CameraEncoder};
use crate::error::Result;
use crate::input::{BatchPresence, ModelInput};
use crate::transformer::Gpt;
use heetr_kernels::DropoutRng;

/// One learnable vector per modality (zero init, as PLEX's `impute_style='trainable'`).
#[derive(Module, Debug)]
pub struct Placeholders {
    /// Goal token of a sample without video. [H]
    pub goal: Param<Tensor<1>>,
    /// Camera tokens, one row per camera. [C, H]
    pub video: Param<Tensor<2>>,
    /// Proprio token. [H]
    pub proprio: Param<Tensor<1>>,
    /// Action token. [H]
    pub action: Param<Tensor<1>>,
}

/// Action head: Linear, or Linear-ReLU-Linear-Tanh (PLEX).
#[derive(Module, Debug)]
pub struct ActionHeadModule {
    /// Hidden layer of the MLP head.
    pub hidden: Option<Linear>,
    /// Output layer.
    pub out: Linear,
}

/// Both heads.
#[derive(Module, Debug)]
pub struct Heads {
    /// Predicts a_t.
    pub action: ActionHeadModule,
    /// Predicts the image embedding at t + k. H -> E.
    pub embed: Linear,
}

/// Input embedding machinery owned by the `transformer` group.
#[derive(Module, Debug)]
pub struct Embedder {
    /// Goal features of all cameras (C*F) -> H.
    pub goal_proj: Linear,
    /// Position table: [W, H] (window) or [max_timestep, H] (timestep).
    pub pos: Embedding,
    /// LayerNorm over the input tokens (DT's `embed_ln`).
    pub ln: LayerNorm,
    /// Embedding dropout.
    pub drop: Dropout,
}

/// The whole model. Field names are the checkpoint's tensor path prefixes.
#[derive(Module, Debug)]
pub struct Heetr {
    /// One image encoder per camera (config order).
    pub encoders: Vec<CameraEncoder>,
    /// Per camera: F -> H camera-token projection (in the `encoder.<camera>` group).
    pub image_tokens: Vec<Linear>,
    /// P -> H; `None` when `proprio_dim` is 0 (the token is then always the placeholder).
    pub proprio_encoder: Option<Linear>,
    /// A -> H.
    pub action_encoder: Linear,
    /// Missing-modality placeholders.
    pub placeholders: Placeholders,
    /// Goal projection, positions, input LN and dropout.
    pub embedder: Embedder,
    /// The causal transformer.
    pub gpt: Gpt,
    /// Action and image-embedding heads.
    pub heads: Heads,
    #[module(skip)]
    cfg: ModelConfig,
    /// Crop offsets in training; shared by clones so augmentation keeps advancing.
    #[module(skip)]
    rng: Arc<Mutex<ChaCha8Rng>>,
    /// Dropout masks in training; shared by clones like `rng`.
    #[module(skip)]
    drop_rng: DropoutRng,
}

/// Image features of a batch: what the Policy caches per frame.
#[derive(Debug, Clone)]
pub struct Features {
    /// [B, C*F]: goal features, cameras concatenated.
    pub goal: Tensor<2>,
    /// [B, W, C*F]: step features (zeros where the frame was not encoded).
    pub frames: Tensor<3>,
}

/// Everything but the images: borrowed so the Policy needs no copies.
#[derive(Debug, Clone, Copy)]
pub struct StepData<'a> {
    /// B.
    pub batch: usize,
    /// [B, W, P].
    pub proprio: &'a [f32],
    /// [B, W, A].
    pub action: &'a [f32],
    /// Per-sample presence.
    pub presence: &'a BatchPresence,
    /// [B, W], true = real step.
    pub valid: &'a [bool],
    /// [B, W].
    pub timesteps: &'a [u32],
}

impl<'a> From<&'a ModelInput> for StepData<'a> {
    fn from(i: &'a ModelInput) -> Self {
        Self {
            batch: i.batch,
            proprio: &i.proprio,
            action: &i.action,
            presence: &i.presence,
            valid: &i.valid,
            timesteps: &i.timesteps,
        }
    }
}

/// Forward outputs.
#[derive(Debug, Clone)]
pub struct Outputs {
    /// [B, W, A]: â_t.
    pub action_pred: Tensor<3>,
    /// [B, W, E]: predicted embedding of step t + k, from step t.
    pub embed_pred: Tensor<3>,
    /// [B, W, E]: the encoder's embedding of step t (not detached; `losses` decides).
    pub embed_target: Tensor<3>,
}

impl Heetr {
    /// Random init (seed the device with `device.seed` for reproducible weights).
    pub fn new(cfg: &ModelConfig, device: &Device) -> Result<Self> {
        cfg.validate()?;
        let (h, c) = (cfg.width, cfg.cameras.len());
        let pos_rows = match cfg.position {
            PositionKind::Window => cfg.window,
            PositionKind::Timestep => cfg.max_timestep,
        };
        let zeros1 = || Param::from_tensor(Tensor::<1>::zeros([h], device));
        Ok(Self {
            encoders: (0..c).map(|_| CameraEncoder::new(cfg, device)).collect(),
            image_tokens: (0..c)
                .map(|_| LinearConfig::new(cfg.feature_dim, h).init(device))
                .collect(),
            proprio_encoder: (cfg.proprio_dim > 0)
                .then(|| LinearConfig::new(cfg.proprio_dim, h).init(device)),
            action_encoder: LinearConfig::new(cfg.action_dim, h).init(device),
            placeholders: Placeholders {
                goal: zeros1(),
                video: Param::from_tensor(Tensor::<2>::zeros([c, h], device)),
                proprio: zeros1(),
                action: zeros1(),
            },
            embedder: Embedder {
                goal_proj: LinearConfig::new(cfg.embed_dim(), h).init(device),
                pos: EmbeddingConfig::new(pos_rows, h)
                    .with_initializer(burn::nn::Initializer::Normal {
                        mean: 0.0,
                        std: 0.02,
                    })
                    .init(device),
                ln: LayerNormConfig::new(h).init(device),
                drop: DropoutConfig::new(cfg.embedding_dropout).init(),
            },
            gpt: Gpt::new(cfg, device),
            heads: Heads {
                action: ActionHeadModule {
                    hidden: (cfg.action_head == ActionHead::MlpTanh)
                        .then(|| LinearConfig::new(h, h).init(device)),
                    out: LinearConfig::new(h, cfg.action_dim).init(device),
                },
                embed: LinearConfig::new(h, cfg.embed_dim()).init(device),
            },
            cfg: cfg.clone(),
            rng: Arc::new(Mutex::new(ChaCha8Rng::seed_from_u64(0))),
            drop_rng: DropoutRng::default(),
        })
    }

    /// Syncs BatchNorm running statistics so that saving and `valid()` see the latest values.
    pub fn sync_buffers(&self) {
        self.encoders.iter().for_each(CameraEncoder::sync_buffers);
    }

    /// An inference copy: synced running statistics, no autodiff, no dropout. Prefer this to a
    /// bare `valid()`, which can miss the last BatchNorm update.
    pub fn inference(&self) -> Heetr {
        self.sync_buffers();
        self.valid()
    }

    /// The config the model was built from.
    pub fn config(&self) -> &ModelConfig {
        &self.cfg
    }

    /// Reseeds the training crop RNG.
    pub fn seed_crops(&self, seed: u64) {
        *self.rng.lock().unwrap_or_else(|e| e.into_inner()) = ChaCha8Rng::seed_from_u64(seed);
    }

    /// Reseeds the dropout masks (on the CPU kernels; burn's dropout on other devices draws from
    /// the device's RNG, `Device::seed`).
    pub fn seed_dropout(&self, seed: u64) {
        self.drop_rng.seed(seed);
    }

    /// The device of the parameters.
    pub fn device(&self) -> Device {
        self.action_encoder.weight.val().device()
    }

    /// `train`: random crops, dropout, BatchNorm batch statistics (these last two also need an
    /// autodiff device and an unfrozen layer, burn's rule). `false`: centre crops, no dropout,
    /// running statistics.
    pub fn forward(&self, input: &ModelInput, train: bool) -> Result<Outputs> {
        input.validate(&self.cfg)?;
        let feats = self.encode(input, train);
        Ok(self.forward_features(&feats, StepData::from(input), train))
    }

    /// Encodes the goal and every frame that is real and has video, per camera in one encoder
    /// call (goal + frames together). Frames that are padded or absent are not encoded: their
    /// tokens are placeholders, and skipping them also keeps them out of BatchNorm statistics.
    pub fn encode(&self, input: &ModelInput, train: bool) -> Features {
        let cfg = &self.cfg;
        let (b, w, s) = (input.batch, input.window, cfg.image_size);
        let fsz = s * s * 3;
        let dev = self.device();
        // Which (b, t) to encode, and each one's row in the encoder output.
        let mut rows = Vec::new();
        for bi in 0..b {
            for t in 0..w {
                if input.presence.video[bi] && input.valid[bi * w + t] {
                    rows.push(bi * w + t);
                }
            }
        }
        let mut goal_feats = Vec::new();
        let mut frame_feats = Vec::new();
        for (c, enc) in self.encoders.iter().enumerate() {
            let n = b + rows.len();
            let mut bytes = Vec::with_capacity(n * fsz);
            bytes.extend_from_slice(&input.goal[c]);
            for &r in &rows {
                bytes.extend_from_slice(&input.frames[c][r * fsz..(r + 1) * fsz]);
            }
            let offsets = train.then(|| {
                let mut rng = self.rng.lock().unwrap_or_else(|e| e.into_inner());
                random_offsets(&mut *rng, n, s, cfg.crop_size)
            });
            let x = frames_to_tensor(&bytes, n, cfg, offsets.as_deref(), &dev);
            let f = enc.forward(x, train); // [n, F]
            goal_feats.push(f.clone().narrow(0, 0, b));
            frame_feats.push(f.narrow(0, b, rows.len()));
        }
        let goal = Tensor::cat(goal_feats, 1);
        let e = cfg.embed_dim();
        let enc = Tensor::cat(frame_feats, 1); // [n_rows, E]
                                               // Scatter back to [B*W, E]: row 0 of `padded` is zeros, row 1 + j is encoded row j.
        let mut idx = vec![0i64; b * w];
        for (j, &r) in rows.iter().enumerate() {
            idx[r] = 1 + j as i64;
        }
        let padded = Tensor::cat(vec![Tensor::zeros([1, e], &dev), enc], 0);
        let idx = Tensor::<1, Int>::from_data(TensorData::new(idx, [b * w]), &dev);
        let frames = padded.select(0, idx).reshape([b, w, e]);
        Features { goal, frames }
    }

    /// The transformer part: tokens from features and step data, heads. Shapes must match the
    /// config (checked by [`ModelInput::validate`] or the Policy).
    pub fn forward_features(&self, feats: &Features, d: StepData<'_>, train: bool) -> Outputs {
        let cfg = &self.cfg;
        let (b, w, h) = (d.batch, cfg.window, cfg.width);
        let (nc, fd) = (cfg.cameras.len(), cfg.feature_dim);
        let dev = self.device();
        let keep = |present: &[bool]| -> Tensor<3, Bool> {
            let v: Vec<bool> = (0..b * w).map(|i| present[i / w] && d.valid[i]).collect();
            Tensor::<3, Bool>::from_data(TensorData::new(v, [b, w, 1]), &dev).expand([b, w, h])
        };
        let fill = |ph: Tensor<1>| ph.reshape([1, 1, h]).expand([b, w, h]);

        // Step tokens, in layout order.
        let mut slots: Vec<Tensor<3>> = Vec::with_capacity(nc + 2);
        let keep_v = keep(&d.presence.video);
        for c in 0..nc {
            let f = feats.frames.clone().narrow(2, c * fd, fd);
            let tok = self.image_tokens[c].forward(f);
            let ph = self.placeholders.video.val().narrow(0, c, 1).reshape([h]);
            slots.push(fill(ph).mask_where(keep_v.clone(), tok));
        }
        let masked = |m: InputModality| cfg.masked_inputs.contains(&m);
        let ph_p = fill(self.placeholders.proprio.val());
        slots.push(match &self.proprio_encoder {
            Some(enc) if !masked(InputModality::Proprio) => {
                let p = Tensor::<3>::from_data(
                    TensorData::new(d.proprio.to_vec(), [b, w, cfg.proprio_dim]),
                    &dev,
                );
                ph_p.mask_where(keep(&d.presence.proprio), enc.forward(p))
            }
            _ => ph_p,
        });
        let ph_a = fill(self.placeholders.action.val());
        slots.push(if masked(InputModality::Action) {
            ph_a
        } else {
            let a = Tensor::<3>::from_data(
                TensorData::new(d.action.to_vec(), [b, w, cfg.action_dim]),
                &dev,
            );
            ph_a.mask_where(keep(&d.presence.action), self.action_encoder.forward(a))
        });

        // Positions, added to every token of a step.
        let ids: Vec<i64> = match cfg.position {
            PositionKind::Window => (0..b * w).map(|i| (i % w) as i64).collect(),
            PositionKind::Timestep => d
                .timesteps
                .iter()
                .map(|&t| (t as usize).min(cfg.max_timestep - 1) as i64)
                .collect(),
        };
        let ids = Tensor::<2, Int>::from_data(TensorData::new(ids, [b, w]), &dev);
        let pos = self.embedder.pos.forward(ids); // [B, W, H]
        let s = nc + 2;
        let steps = Tensor::stack::<4>(slots, 2) + pos.unsqueeze_dim::<4>(2); // [B, W, S, H]
        let steps = steps.reshape([b, w * s, h]);

        let goal_tok = self.embedder.goal_proj.forward(feats.goal.clone()); // [B, H]
        let gv: Vec<bool> = d.presence.video.clone();
        let gkeep = Tensor::<2, Bool>::from_data(TensorData::new(gv, [b, 1]), &dev).expand([b, h]);
        let goal_ph = self.placeholders.goal.val().reshape([1, h]).expand([b, h]);
        let goal_tok = goal_ph.mask_where(gkeep, goal_tok).reshape([b, 1, h]);

        let mut x = self
            .embedder
            .ln
            .forward(Tensor::cat(vec![goal_tok, steps], 1));
        let drop_rng = train.then_some(&self.drop_rng);
        if let Some(rng) = drop_rng {
            x = heetr_kernels::dropout(&self.embedder.drop, x, rng);
        }
        let n = 1 + w * s;
        let y = self
            .gpt
            .forward(x, attention_mask(d.valid, b, w, s, &dev), drop_rng);

        let y = y.narrow(1, 1, w * s).reshape([b, w, s, h]);
        let at_obs = y.clone().narrow(2, nc, 1).reshape([b, w, h]);
        let at_act = y.narrow(2, nc + 1, 1).reshape([b, w, h]);
        debug_assert_eq!(n, cfg.seq_len());
        let ah = &self.heads.action;
        let action_pred = match &ah.hidden {
            Some(hid) => tanh(ah.out.forward(relu(hid.forward(at_obs)))),
            None => ah.out.forward(at_obs),
        };
        Outputs {
            action_pred,
            embed_pred: self.heads.embed.forward(at_act),
            embed_target: feats.frames.clone(),
        }
    }
}

/// [B, N, N] true = blocked: key after query (causal), or key a padded step's token.
fn attention_mask(valid: &[bool], b: usize, w: usize, s: usize, dev: &Device) -> Tensor<3, Bool> {
    let n = 1 + w * s;
    let mut m = vec![false; b * n * n];
    for bi in 0..b {
        let key_real: Vec<bool> = (0..n)
            .map(|j| j == 0 || valid[bi * w + (j - 1) / s])
            .collect();
        let base = bi * n * n;
        for i in 0..n {
            for j in 0..n {
                m[base + i * n + j] = j > i || !key_real[j];
            }
        }
    }
    Tensor::<3, Bool>::from_data(TensorData::new(m, [b, n, n]), dev)
}

impl Heetr {
    /// Encodes `n` HWC u8 frames of camera `cam` (centre crop unless `train`). Returns [n, F].
    pub fn encode_camera(&self, cam: usize, bytes: &[u8], n: usize, train: bool) -> Tensor<2> {
        let cfg = &self.cfg;
        let offsets = train.then(|| {
            let mut rng = self.rng.lock().unwrap_or_else(|e| e.into_inner());
            random_offsets(&mut *rng, n, cfg.image_size, cfg.crop_size)
        });
        let x = frames_to_tensor(bytes, n, cfg, offsets.as_deref(), &self.device());
        self.encoders[cam].forward(x, train)
    }
}
