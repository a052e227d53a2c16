//! heetr-core: the HEETR model (paper section 2), its losses, parameter groups, save/load and a
//! cached evaluation [`Policy`]. Built on burn 0.22.1; the backend is chosen by the [`Device`]
//! (`Device::flex()` on CPU, `.autodiff()` for training; `wgpu`/`cuda` behind cargo features).
//! It knows nothing of files formats of episodes or of Python: callers fill a [`ModelInput`]
//! from plain host buffers.
//!
//! ```text
//! let dev = Device::flex().autodiff();
//! let mut model = Heetr::new(&ModelConfig::default(), &dev)?;
//! let mut opt = Optimizer::new(OptimConfig::default());
//! let input = ModelInput::new(&cfg, b, goal, frames, proprio, action, presence, pad_mask, ts)?;
//! let out = model.forward(&input, true)?;
//! let l = losses(&out, &input, LossWeights { action: 1.0, video: Some((1.0, 1)) }, true);
//! (model, _) = opt.step(model, l.total);            // AdamW + warm-up + global-norm clip
//! model = model.set_trainable(&"encoder.corner".parse()?, false)?;   // freeze a group
//! model.save("ckpt/")?; let model = Heetr::load("ckpt/", &dev)?;
//! let mut pol = Policy::new(&model, PolicyOptions::default());
//! pol.reset(&[goal_img])?; let a = pol.act(&[frame], Some(&proprio))?;
//! ```
//!
//! Module map: [`config`] (serde config, PLEX defaults), [`input`] (batch layout), [`encoder`]
//! (crop + ResNet-18/small trunk + spatial softmax), [`transformer`] (GPT blocks), [`model`]
//! (token layout, placeholders, heads), [`loss`], [`groups`] (freezing), [`train`] (AdamW step),
//! [`clip`] (global-norm clipping), [`checkpoint`], [`policy`], [`error`].

pub mod checkpoint;
pub mod clip;
pub mod config;
pub mod encoder;
pub mod error;
pub mod groups;
pub mod input;
pub mod loss;
pub mod model;
pub mod policy;
pub mod train;
pub mod transformer;

pub use burn;
pub use burn::module::Module;
pub use burn::tensor::Device;
pub use config::{ActionHead, Activation, EncoderKind, ModelConfig, NormKind, PositionKind};
pub use error::{HeetrError, Result};
pub use groups::Group;
pub use input::{ModelInput, Presence};
pub use loss::{losses, LossWeights, Losses};
pub use model::{Features, Heetr, Outputs, StepData};
pub use policy::{Policy, PolicyOptions};
pub use train::{OptimConfig, Optimizer, StepStats};
