//! Errors of heetr-core. Burn panics on shape errors, so every public entry point validates
//! shapes up front and returns one of these instead.

use thiserror::Error;

/// Everything that can go wrong in heetr-core because of the caller's input or files.
#[derive(Debug, Error)]
pub enum HeetrError {
    /// A configuration value is out of range or inconsistent.
    #[error("invalid model config: {0}")]
    Config(String),
    /// An input buffer has the wrong length or shape.
    #[error("invalid model input: {0}")]
    Input(String),
    /// A checkpoint tensor has a different shape from the model's.
    #[error("checkpoint tensor `{name}` has shape {found:?} but the model expects {expected:?}")]
    ShapeMismatch {
        /// Full tensor path, e.g. `transformer.blocks.0.attn.qkv.weight`.
        name: String,
        /// The model's shape.
        expected: Vec<usize>,
        /// The checkpoint's shape.
        found: Vec<usize>,
    },
    /// Strict loading found tensors missing from the checkpoint or unknown to the model.
    #[error("checkpoint does not match the model: missing {missing:?}, unexpected {unexpected:?}")]
    Mismatch {
        /// In the model, not in the checkpoint.
        missing: Vec<String>,
        /// In the checkpoint, not in the model.
        unexpected: Vec<String>,
    },
    /// A malformed checkpoint file.
    #[error("bad checkpoint {path}: {msg}")]
    Checkpoint {
        /// The file.
        path: String,
        /// What is wrong.
        msg: String,
    },
    /// A device name that is unknown or not built in.
    #[error("device: {0}")]
    Device(String),
    /// An unknown parameter group name.
    #[error("unknown parameter group `{0}` (expected encoder.<camera>, transformer, transformer.last<N>, heads, placeholders, proprio_encoder, action_encoder)")]
    Group(String),
    /// File system error.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// JSON (de)serialisation of the config.
    #[error("config json: {0}")]
    Json(#[from] serde_json::Error),
}

/// Result alias for heetr-core.
pub type Result<T> = std::result::Result<T, HeetrError>;
