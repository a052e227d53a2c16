//! What every Python-side source reader shares (`python -m heetr_env.<module>`, the env server's
//! framing and request loop with other ops): spawning and greeting it, one request with a time
//! limit, the mapping of its error replies, and typed blob extraction. The ROS 2 bag reader
//! ([`crate::rosbag`]) is built on it.

use std::ffi::OsStr;
use std::time::Duration;

use serde_json::Value;

use crate::client::{EnvClient, Hello, Timeouts};
use crate::error::EnvError;
use crate::protocol::{Blob, Dtype, Message};
use crate::python::PythonEnv;

/// What can go wrong talking to a source reader.
#[derive(Debug, thiserror::Error)]
pub enum ReaderError {
    /// The input cannot be used as it is. The reader's message names the file, the topic or
    /// field, and the fix; `kind` is the reader's error kind (`missing_topic`, `truncated`, ...).
    #[error("{message}")]
    Input { kind: String, message: String },

    /// An unexpected exception in the reader (a bug, a library failure).
    #[error("{what}: {message}; reader stderr (last lines):\n{stderr}")]
    Failed {
        what: String,
        message: String,
        stderr: String,
    },

    /// The reader process itself failed (could not start, died, timed out, garbled a frame).
    #[error("the reader `python -m {module}`: {source}")]
    Process {
        module: &'static str,
        #[source]
        source: EnvError,
    },

    /// A reply that does not match what was asked (a reader and binary of different versions).
    #[error("`python -m {module}` sent an unexpected reply to `{op}`: {message}")]
    Reply {
        module: &'static str,
        op: String,
        message: String,
    },
}

/// A running source reader.
pub struct SourceReader {
    client: EnvClient,
    module: &'static str,
    /// What it reads, for messages ("reading BAG").
    what: String,
}

impl std::fmt::Debug for SourceReader {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SourceReader")
            .field("module", &self.module)
            .field("pid", &self.client.pid())
            .finish()
    }
}

impl SourceReader {
    /// Start `python -m MODULE ARGS` and greet it (a missing package is reported here).
    pub fn spawn(
        python: &PythonEnv,
        module: &'static str,
        args: &[&OsStr],
        what: String,
    ) -> Result<SourceReader, ReaderError> {
        let mut client = EnvClient::start(python, module, args, None, Timeouts::default())
            .map_err(|source| ReaderError::Process { module, source })?;
        if let Err(e) = client.greet(serde_json::json!({"op": "hello"})).map(|_| ()) {
            return Err(classify(module, &what, e, &client));
        }
        Ok(SourceReader {
            client,
            module,
            what,
        })
    }

    pub fn hello(&self) -> &Hello {
        self.client.hello()
    }

    /// One request; error replies become [`ReaderError::Input`] (or `Failed` for exceptions).
    pub fn request(
        &mut self,
        op: &str,
        msg: Message,
        timeout: Duration,
    ) -> Result<Message, ReaderError> {
        match self.client.request(op, msg, timeout) {
            Ok(m) => Ok(m),
            Err(e) => Err(classify(self.module, &self.what, e, &self.client)),
        }
    }

    /// The reply's header as `T`.
    pub fn parse<T: serde::de::DeserializeOwned>(
        &self,
        op: &str,
        reply: Message,
    ) -> Result<T, ReaderError> {
        serde_json::from_value(Value::Object(reply.header))
            .map_err(|e| self.reply_error(op, e.to_string()))
    }

    /// A reply that does not match the request.
    pub fn reply_error(&self, op: &str, message: String) -> ReaderError {
        ReaderError::Reply {
            module: self.module,
            op: op.into(),
            message,
        }
    }

    /// Take blob `name` of exactly `dtype` and `shape` from a reply.
    pub fn take(
        &self,
        op: &str,
        reply: &mut Message,
        name: &str,
        dtype: Dtype,
        shape: &[usize],
    ) -> Result<Blob, ReaderError> {
        let b = reply
            .take_blob(name)
            .ok_or_else(|| self.reply_error(op, format!("no blob {name:?}")))?;
        if b.dtype != dtype || b.shape != shape {
            return Err(self.reply_error(
                op,
                format!(
                    "blob {name:?} is {} {:?}, expected {} {shape:?}",
                    b.dtype.name(),
                    b.shape,
                    dtype.name()
                ),
            ));
        }
        Ok(b)
    }

    /// Stop the reader cleanly.
    pub fn close(self) -> Result<(), ReaderError> {
        let module = self.module;
        self.client
            .close()
            .map_err(|source| ReaderError::Process { module, source })
    }
}

/// The reader's error replies are input errors with their own message; an exception it did not
/// expect carries its stderr (the traceback).
fn classify(module: &'static str, what: &str, e: EnvError, client: &EnvClient) -> ReaderError {
    match e {
        EnvError::Server { kind, message, .. } if kind == "env_error" => ReaderError::Failed {
            what: what.to_string(),
            message,
            stderr: client.stderr_tail(),
        },
        EnvError::Server { kind, message, .. } if kind != "bad_request" => {
            ReaderError::Input { kind, message }
        }
        source => ReaderError::Process { module, source },
    }
}

/// f64 blob values rounded to f32 once.
pub fn f32s(b: &Blob) -> Vec<f32> {
    b.to_f64()
        .unwrap_or_default()
        .into_iter()
        .map(|x| x as f32)
        .collect()
}
