//! heetr-train: heteromodal training from typed configs (paper section 2).
//!
//! [`Run::prepare`] reads a TOML [`Config`], applies `--set` overrides, opens and checks every
//! dataset against the model and the paper's assumptions, and sets up the run directory
//! ([`run_dir`]); [`Run::train`] runs the p_D mixture loop with AdamW, checkpoints (last K plus
//! best), metrics JSONL, validation, the effective-rank collapse monitor and, at the end, a
//! loss-curve PNG. A run resumed from its directory replays exactly what an uninterrupted run
//! would have done.
//!
//! ```no_run
//! use heetr_train::{Mode, Quiet, Run, RunRequest};
//! let run = Run::prepare(&RunRequest {
//!     mode: Mode::Pretrain,
//!     config: Some("configs/metaworld/pretrain-heetr-tiny.toml".into()),
//!     overrides: vec!["train.steps=10".into()],
//!     init: None,
//!     out: "runs/demo".into(),
//!     resume: true,
//! })?;
//! let summary = run.train(&mut Quiet)?;
//! println!("{} windows/s", summary.windows_per_s);
//! # Ok::<(), heetr_train::TrainError>(())
//! ```

pub mod check;
pub mod config;
pub mod data;
pub mod encode;
pub mod error;
pub mod health;
pub mod mixture;
pub mod plot;
pub mod rng;
pub mod run_dir;
pub mod score;
pub mod synthetic;
pub mod trainer;

pub use config::{
    Config, DatasetConfig, FreezeConfig, LossesConfig, TrainConfig, TransformerFreeze, VideoLoss,
};
pub use error::{Result, TrainError};
pub use trainer::{Mode, Observer, Progress, Quiet, Run, RunRequest, Summary};
