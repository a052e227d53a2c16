//! heetr-eval: roll policies out in MuJoCo through the env server and report success with its
//! uncertainty. One protocol and one client serve collection and evaluation (heetr-env); the
//! policy runs in Rust with heetr-core's frame cache.
//!
//! Protocol (documented in `docs/EVAL.md`): each episode starts from a fixed variation of the
//! suite's test split (disjoint from the training demos' train split); its goal image comes from
//! the expert rolled out from the same start (`GoalMode::Expert`, default) or from a training demo
//! (`GoalMode::Demo`, PLEX's protocol); success means `info.success` held for `success_hold`
//! consecutive steps (PLEX: 5).

pub mod agent;
mod episode;
mod error;
mod expert_cache;
mod report;
pub mod run;
mod spec;
pub mod stats;
pub mod video;

pub use agent::{
    every_checkpoint, resolve_checkpoint, Agent, CheckpointRef, ExpertAgent, PolicyAgent,
};
pub use error::{EvalError, Result};
pub use run::{
    checkpoint_groups, evaluate, CheckpointChoice, EpisodeResult, EvalReport, EvalSpec, GoalMode,
    GroupResult, PolicySpec, Progress,
};
pub use stats::{mean_std, wilson95, MeanStd};
