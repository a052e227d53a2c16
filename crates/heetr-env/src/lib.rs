//! `heetr-env`: the client side of the HEETR env server.
//!
//! The server (`python -m heetr_env.server`, in the repository's `python/`) runs one simulated
//! env (Meta-World now, robosuite later) and answers framed binary requests on stdin/stdout:
//! `make`, `reset`, `step`, `expert`, `close` (docs/ENV_PROTOCOL.md). This crate finds the Python
//! env, spawns servers, speaks the protocol with time limits, and turns every failure (unknown
//! task, import error, crash, EOF, silence) into an [`EnvError`] that carries the server's stderr.
//! It knows nothing of models or episode files.
//!
//! The same process machinery runs the robomimic reader (`python -m heetr_env.robomimic FILE`,
//! module [`robomimic`]), which streams a robomimic HDF5 dataset demo by demo for `heetr import`,
//! and the ROS 2 bag reader (`python -m heetr_env.rosbag`, module [`rosbag`], on the shared
//! [`reader::SourceReader`]).
//!
//! ```no_run
//! use heetr_env::{EnvClient, MakeSpec, ServerConfig, Split};
//! # fn main() -> Result<(), heetr_env::EnvError> {
//! let cfg = ServerConfig::new(heetr_env::python::discover(None)?);
//! let mut env = EnvClient::spawn(&cfg)?;
//! let info = env.make(&MakeSpec {
//!     suite: "metaworld".into(), task: "door-lock".into(), cameras: vec!["corner".into()],
//!     height: 84, width: 84, max_steps: 500, options: Default::default(),
//! })?;
//! let mut obs = env.reset(Split::Train, 3, true)?;
//! while !obs.success && !obs.truncated {
//!     let a = obs.expert_action.clone().unwrap();
//!     obs = env.step(&a, true)?;
//! }
//! # let _ = info; Ok(()) }
//! ```

mod client;
mod error;
pub mod lerobot;
pub mod lerobot_export;
mod pool;
pub mod protocol;
pub mod python;
pub mod reader;
pub mod robomimic;
pub mod rosbag;
pub mod stream;
pub mod video;

pub use client::{
    mesh_detail_error, mesh_options, CameraInfo, EnvClient, EnvInfo, GlBackend, GlChoice, Hello,
    Image, MakeSpec, Observation, ServerConfig, Split, SuiteTasks, Timeouts, VariationInfo,
};
pub use error::{EnvError, Result};
pub use pool::{Dispatch, EnvPool};
pub use python::PythonEnv;
