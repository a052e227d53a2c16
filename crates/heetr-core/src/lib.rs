//! heetr-core: the HEETR model (paper section 2), its losses, parameter groups, save/load and a
//! cached evaluation [`Policy`]. Built on burn 0.22.1; the backend is chosen by the [`Device`]
//! (`Device::flex()` on CPU, `.autodiff()` for training; `wgpu`/`vulkan`/`cuda` behind cargo
//! features, [`device()`] parses the names). The convolutions, norms, pool and dropout call
//! heetr-kernels, which serve CPU tensors and hand every other device to burn's ops.
//! It knows nothing of episode file formats or of Python: callers fill a [`ModelInput`] from
//! plain host buffers (images stay `u8` until the encoder).
//!
//! ```text
//! let dev = Device::flex().autodiff();
//! let mut model = Heetr::new(&ModelConfig::default(), &dev)?;
//! let mut opt = Optimizer::new(OptimConfig::default());
//! let input = ModelInput::new(&cfg, b, goal, frames, proprio, action, presence, valid, ts)?;
//! let out = model.forward(&input, true)?;
//! let l = losses(&out, &input, LossWeights { action: 1.0, video: Some((1.0, 1)) }, true);
//! (model, _) = opt.step(model, l.total);            // AdamW + warm-up + global-norm clip
//! model = model.set_trainable(&"encoder.corner".parse()?, false)?;   // freeze a group
//! model.save("ckpt/")?; opt.save("ckpt/")?;          // resume: Heetr::load + Optimizer::load
//! let model = Heetr::load("ckpt/", &dev)?;           // strict: names, shapes, config JSON
//! let eval = model.inference();                     // synced BN stats, no autodiff/dropout
//! let mut pol = Policy::new(&model, PolicyOptions::default());
//! pol.reset(&[goal_img])?; let a = pol.act(&[frame], Some(&proprio))?;
//! ```
//!
//! Module map: [`config`] (serde config, PLEX defaults), [`device`] (device names), [`input`]
//! (batch layout), [`encoder`] (crop + ResNet-18/small trunk + spatial softmax), [`transformer`]
//! (GPT blocks), [`model`] (token layout, placeholders, heads), [`loss`], [`groups`] (freezing),
//! [`train`] (AdamW step), [`clip`] (global-norm clipping), [`checkpoint`], [`policy`],
//! [`bench`] (step times on a device), [`error`].
//!
//! Train/eval semantics: `forward(.., train = true)` uses random crops, dropout and BatchNorm
//! batch statistics (dropout and batch statistics also need an autodiff device and an unfrozen
//! layer, burn's rule); `train = false` uses centre crops, no dropout and running statistics.
//! Freezing a group ([`Heetr::set_trainable`]) only stops its gradients: BatchNorm statistics
//! keep updating in training, as in PLEX. GPU backends are the optional `wgpu` / `vulkan` / `cuda`
//! features; the model code is device-agnostic. `tests/gpu_backend.rs` (`--features vulkan`, on
//! Mesa's software Vulkan device: scripts/test_gpu_backend.sh) checks a GPU backend against the
//! CPU; it has not yet run, on lavapipe or on a GPU (docs/TRAINING.md, "GPUs").

pub mod bench;
pub mod checkpoint;
pub mod clip;
pub mod config;
pub mod device;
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
pub use config::{
    ActionHead, Activation, EncoderKind, InputModality, ModelConfig, NormKind, PositionKind,
};
pub use device::{device, DEVICE_NAMES};
pub use error::{HeetrError, Result};
pub use groups::Group;
pub use input::{BatchPresence, ModelInput};
pub use loss::{copy_video_loss, losses, LossWeights, Losses};
pub use model::{Features, Heetr, Outputs, StepData};
pub use policy::{Policy, PolicyOptions};
pub use train::{OptimConfig, Optimizer, StepStats};
