//! One env server process and the typed requests it answers.

use std::collections::{BTreeMap, VecDeque};
use std::ffi::OsStr;
use std::io::{BufRead, BufReader, Write};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use serde::Deserialize;
use serde_json::{json, Value};

use crate::error::{EnvError, Result};
use crate::protocol::{Blob, Dtype, Message, PROTOCOL_VERSION};
use crate::python::PythonEnv;

/// How many stderr lines of the server are kept for error messages.
const STDERR_LINES: usize = 40;

/// Offscreen GL backend (`MUJOCO_GL`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GlBackend {
    Egl,
    Osmesa,
}

impl GlBackend {
    pub fn as_str(self) -> &'static str {
        match self {
            GlBackend::Egl => "egl",
            GlBackend::Osmesa => "osmesa",
        }
    }
}

/// Which backend to use: `Auto` tries EGL and falls back to OSMesa when EGL cannot make a context.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GlChoice {
    Auto,
    Fixed(GlBackend),
}

impl GlChoice {
    /// `MUJOCO_GL=egl|osmesa` in the environment fixes the backend; otherwise `Auto`.
    pub fn from_env() -> GlChoice {
        match std::env::var("MUJOCO_GL").ok().as_deref().map(str::trim) {
            Some("egl") => GlChoice::Fixed(GlBackend::Egl),
            Some("osmesa") => GlChoice::Fixed(GlBackend::Osmesa),
            _ => GlChoice::Auto,
        }
    }
}

/// Per-request time limits. A request that runs past its limit kills the server (never a hang).
#[derive(Debug, Clone, Copy)]
pub struct Timeouts {
    /// Process start, imports and `hello` (with the GL probe).
    pub startup: Duration,
    /// `make` (env construction, renderer, GL context) and `tasks`.
    pub make: Duration,
    /// `reset` (the first reset of a task builds its variation list: a few seconds).
    pub reset: Duration,
    /// `step`, `expert`, `close`.
    pub step: Duration,
}

impl Default for Timeouts {
    fn default() -> Self {
        Timeouts {
            startup: Duration::from_secs(120),
            make: Duration::from_secs(180),
            reset: Duration::from_secs(180),
            step: Duration::from_secs(60),
        }
    }
}

/// How to start a server.
#[derive(Debug, Clone)]
pub struct ServerConfig {
    pub python: PythonEnv,
    pub gl: GlChoice,
    /// Probe GL at startup (set when any camera will be rendered), so a broken GL install fails
    /// fast and `Auto` can fall back to OSMesa.
    pub probe_gl: bool,
    pub timeouts: Timeouts,
}

impl ServerConfig {
    pub fn new(python: PythonEnv) -> ServerConfig {
        ServerConfig {
            python,
            gl: GlChoice::from_env(),
            probe_gl: true,
            timeouts: Timeouts::default(),
        }
    }
}

/// What `hello` reports.
#[derive(Debug, Clone, Deserialize)]
pub struct Hello {
    pub protocol: u64,
    pub server: String,
    pub python: String,
    #[serde(default)]
    pub versions: BTreeMap<String, String>,
    #[serde(default)]
    pub suites: Vec<String>,
    #[serde(default)]
    pub gl_backend: String,
}

/// Variation split: three disjoint seeded sequences of starts. Train for demos, val for every
/// choice (recipe, steps, checkpoint), test only for the numbers reported.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Split {
    Train,
    Val,
    Test,
}

impl Split {
    pub fn as_str(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Val => "val",
            Split::Test => "test",
        }
    }
}

/// What to build: `make`.
#[derive(Debug, Clone)]
pub struct MakeSpec {
    /// `metaworld` (later `robosuite`).
    pub suite: String,
    /// Suite task name (`door-lock` or `door-lock-v3` for Meta-World).
    pub task: String,
    /// Cameras to render, in order; empty renders nothing.
    pub cameras: Vec<String>,
    pub height: u32,
    pub width: u32,
    /// Steps after which an episode reports `truncated`.
    pub max_steps: u32,
    /// Suite-specific options (a JSON object), e.g. `{"fast_render": true}`.
    pub options: serde_json::Map<String, Value>,
}

/// `make`'s suite options for a Meta-World mesh detail (the fraction of each big mesh's faces the
/// renderer draws): empty at 1, the full meshes and the server's default, so a server or suite
/// that does not know the option never sees it.
pub fn mesh_options(detail: f64) -> serde_json::Map<String, Value> {
    let mut o = serde_json::Map::new();
    if detail != 1.0 {
        o.insert("mesh_detail".into(), detail.into());
    }
    o
}

/// Why `detail` is not a mesh detail, in the words of the `--mesh-detail` flag; None when it is.
pub fn mesh_detail_error(detail: f64) -> Option<String> {
    (!(detail > 0.0 && detail <= 1.0)).then(|| {
        format!("--mesh-detail {detail} is out of range: a fraction of the faces in (0, 1], 1 = full meshes")
    })
}

/// One camera of a built env.
#[derive(Debug, Clone, Deserialize, PartialEq)]
pub struct CameraInfo {
    pub name: String,
    pub height: u32,
    pub width: u32,
    /// The server rotated this camera's frames 180 degrees to make them upright.
    #[serde(default)]
    pub rotated_180: bool,
}

/// What `make` reports about the env.
#[derive(Debug, Clone, Deserialize, PartialEq)]
pub struct EnvInfo {
    pub suite: String,
    /// Canonical task name (`door-lock-v3`).
    pub task: String,
    pub control_hz: f64,
    pub max_steps: u32,
    pub action_dim: usize,
    pub action_low: Vec<f64>,
    pub action_high: Vec<f64>,
    pub action_names: Vec<String>,
    pub proprio_names: Vec<String>,
    pub cameras: Vec<CameraInfo>,
    #[serde(default)]
    pub versions: BTreeMap<String, String>,
}

/// One upright RGB frame, `height * width * 3` bytes, row-major HWC.
#[derive(Debug, Clone, PartialEq)]
pub struct Image {
    pub camera: String,
    pub height: u32,
    pub width: u32,
    pub data: Vec<u8>,
}

/// Which variation a reset produced.
#[derive(Debug, Clone, PartialEq)]
pub struct VariationInfo {
    pub split: String,
    pub index: u64,
    /// Suite-specific details as strings (Meta-World: `benchmark_seed`, `rand_vec`).
    pub details: BTreeMap<String, String>,
}

/// An observation: after `reset` (t = 0) or after a `step`.
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    /// Steps taken since the reset.
    pub t: u32,
    pub reward: f64,
    pub success: bool,
    /// The episode hit `max_steps`; further steps are refused.
    pub truncated: bool,
    /// One per camera, in `MakeSpec::cameras` order.
    pub images: Vec<Image>,
    pub proprio: Vec<f64>,
    /// The scripted expert's action for this observation, when asked for.
    pub expert_action: Option<Vec<f64>>,
    /// Present on reset replies.
    pub variation: Option<VariationInfo>,
}

/// What `tasks` reports: benchmark name -> task names, and the suite's package versions.
#[derive(Debug, Clone, Deserialize)]
pub struct SuiteTasks {
    pub benchmarks: BTreeMap<String, Vec<String>>,
    #[serde(default)]
    pub versions: BTreeMap<String, String>,
}

/// A running env server.
pub struct EnvClient {
    child: Child,
    stdin: Option<ChildStdin>,
    rx: Receiver<std::io::Result<Message>>,
    stderr: Arc<Mutex<VecDeque<String>>>,
    stderr_done: Arc<AtomicBool>,
    hello: Hello,
    backend: GlBackend,
    cameras: Vec<CameraInfo>,
    timeouts: Timeouts,
    dead: bool,
    /// The op of a request sent but not yet answered.
    pending: Option<String>,
}

impl std::fmt::Debug for EnvClient {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EnvClient")
            .field("pid", &self.child.id())
            .field("backend", &self.backend)
            .finish()
    }
}

impl EnvClient {
    /// Start a server and greet it. With `GlChoice::Auto` and `probe_gl`, a server whose EGL
    /// cannot make a context is replaced by one on OSMesa.
    pub fn spawn(cfg: &ServerConfig) -> Result<EnvClient> {
        match cfg.gl {
            GlChoice::Fixed(b) => EnvClient::spawn_with(cfg, b),
            GlChoice::Auto => match EnvClient::spawn_with(cfg, GlBackend::Egl) {
                Err(e) if e.server_kind() == Some("gl_error") => {
                    tracing::warn!("EGL unavailable ({e}); falling back to MUJOCO_GL=osmesa");
                    EnvClient::spawn_with(cfg, GlBackend::Osmesa)
                }
                other => other,
            },
        }
    }

    fn spawn_with(cfg: &ServerConfig, backend: GlBackend) -> Result<EnvClient> {
        let mut client = EnvClient::start(
            &cfg.python,
            "heetr_env.server",
            &[],
            Some(backend),
            cfg.timeouts,
        )?;
        client.greet(json!({"op": "hello", "gl": cfg.probe_gl}))?;
        Ok(client)
    }

    /// Send `hello` (within the startup limit) and check the protocol version.
    pub(crate) fn greet(&mut self, request: Value) -> Result<&Hello> {
        let t = self.timeouts.startup;
        let reply = self.request("hello", Message::new(request), t)?;
        let hello: Hello = parse_header(&reply, "hello")?;
        if hello.protocol != PROTOCOL_VERSION {
            return Err(EnvError::Version {
                expected: PROTOCOL_VERSION,
                got: hello.protocol,
            });
        }
        self.hello = hello;
        Ok(&self.hello)
    }

    /// Start `python -u -m MODULE ARGS...` speaking the framed protocol on its stdin/stdout,
    /// without greeting it: the reader threads, the stderr tail and the time limits that every
    /// Python helper of heetr shares (the env server, the robomimic reader). `gl` sets
    /// `MUJOCO_GL`; `None` leaves it unset (a helper that renders nothing).
    pub(crate) fn start(
        py: &PythonEnv,
        module: &str,
        args: &[&OsStr],
        gl: Option<GlBackend>,
        timeouts: Timeouts,
    ) -> Result<EnvClient> {
        let mut cmd = Command::new(&py.python);
        cmd.args(["-u", "-m", module])
            .args(args)
            .env("PYTHONDONTWRITEBYTECODE", "1")
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        if let Some(dir) = &py.package_dir {
            let mut paths = vec![dir.clone()];
            if let Some(old) = std::env::var_os("PYTHONPATH") {
                paths.extend(std::env::split_paths(&old));
            }
            cmd.env(
                "PYTHONPATH",
                std::env::join_paths(paths).unwrap_or_else(|_| dir.clone().into_os_string()),
            );
        }
        if let Some(b) = gl {
            cmd.env("MUJOCO_GL", b.as_str());
        }
        let mut child = cmd.spawn().map_err(|source| EnvError::Spawn {
            python: py.python.clone(),
            module: module.to_string(),
            source,
        })?;
        tracing::debug!(pid = child.id(), python = %py.python.display(), module, "python helper started");
        let stdin = child.stdin.take();
        let mut stdout = child.stdout.take().expect("piped stdout");
        let stderr_pipe = child.stderr.take().expect("piped stderr");

        let (tx, rx) = mpsc::channel();
        std::thread::Builder::new()
            .name("heetr-env-reader".into())
            .spawn(move || loop {
                match Message::read_from(&mut stdout) {
                    Ok(Some(m)) => {
                        if tx.send(Ok(m)).is_err() {
                            break;
                        }
                    }
                    Ok(None) => break,
                    Err(e) => {
                        let _ = tx.send(Err(e));
                        break;
                    }
                }
            })
            .expect("spawn reader thread");

        let stderr = Arc::new(Mutex::new(VecDeque::new()));
        let stderr_done = Arc::new(AtomicBool::new(false));
        {
            let stderr = Arc::clone(&stderr);
            let done = Arc::clone(&stderr_done);
            let pid = child.id();
            std::thread::Builder::new()
                .name("heetr-env-stderr".into())
                .spawn(move || {
                    for line in BufReader::new(stderr_pipe).lines() {
                        let Ok(line) = line else { break };
                        tracing::debug!(target: "heetr_env::server", pid, "{line}");
                        let mut q = stderr.lock().unwrap_or_else(|p| p.into_inner());
                        if q.len() == STDERR_LINES {
                            q.pop_front();
                        }
                        q.push_back(line);
                    }
                    done.store(true, Ordering::SeqCst);
                })
                .expect("spawn stderr thread");
        }

        Ok(EnvClient {
            child,
            stdin,
            rx,
            stderr,
            stderr_done,
            hello: Hello {
                protocol: 0,
                server: String::new(),
                python: String::new(),
                versions: BTreeMap::new(),
                suites: Vec::new(),
                gl_backend: String::new(),
            },
            // only the env server renders; the field is meaningless for other helpers
            backend: gl.unwrap_or(GlBackend::Egl),
            cameras: Vec::new(),
            timeouts,
            dead: false,
            pending: None,
        })
    }

    pub fn hello(&self) -> &Hello {
        &self.hello
    }

    /// The GL backend this server runs on.
    pub fn backend(&self) -> GlBackend {
        self.backend
    }

    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// The last lines the server wrote to stderr.
    pub fn stderr_tail(&self) -> String {
        let q = self.stderr.lock().unwrap_or_else(|p| p.into_inner());
        q.iter().cloned().collect::<Vec<_>>().join("\n")
    }

    /// Task lists of a suite's benchmarks (`ml45-train`, `ml45-test`, ..., `all`) and its versions.
    pub fn tasks(&mut self, suite: &str) -> Result<SuiteTasks> {
        let t = self.timeouts.make;
        let reply = self.request(
            "tasks",
            Message::new(json!({"op": "tasks", "suite": suite})),
            t,
        )?;
        parse_header(&reply, "tasks")
    }

    /// Build the env (replacing any previous one in this server).
    pub fn make(&mut self, spec: &MakeSpec) -> Result<EnvInfo> {
        let msg = Message::new(json!({
            "op": "make", "suite": spec.suite, "task": spec.task, "cameras": spec.cameras,
            "height": spec.height, "width": spec.width, "max_steps": spec.max_steps,
            "options": Value::Object(spec.options.clone()),
        }));
        let t = self.timeouts.make;
        let reply = self.request("make", msg, t)?;
        #[derive(Deserialize)]
        struct Made {
            env: EnvInfo,
        }
        let made: Made = parse_header(&reply, "make")?;
        self.cameras = made.env.cameras.clone();
        Ok(made.env)
    }

    /// Reset to variation `index` of `split`. The same (task, split, index) gives a bit-identical
    /// initial state in any process.
    pub fn reset(&mut self, split: Split, index: u64, want_expert: bool) -> Result<Observation> {
        let msg = Message::new(
            json!({"op": "reset", "split": split.as_str(), "variation": index, "expert": want_expert}),
        );
        let t = self.timeouts.reset;
        let reply = self.request("reset", msg, t)?;
        self.observation(reply, "reset")
    }

    /// Apply `action`; with `want_expert` the reply carries the expert's action for the new
    /// observation (saves a round trip per step).
    pub fn step(&mut self, action: &[f64], want_expert: bool) -> Result<Observation> {
        let msg = Message::new(json!({"op": "step", "expert": want_expert}))
            .with_blob(Blob::f64s("action", action));
        let t = self.timeouts.step;
        let reply = self.request("step", msg, t)?;
        self.observation(reply, "step")
    }

    /// Send a `step` without waiting: the server simulates and renders while the caller does
    /// other work (e.g. writes the previous frame). Collect the reply with [`EnvClient::step_finish`].
    pub fn step_start(&mut self, action: &[f64], want_expert: bool) -> Result<()> {
        let msg = Message::new(json!({"op": "step", "expert": want_expert}))
            .with_blob(Blob::f64s("action", action));
        self.send("step", &msg)
    }

    /// The reply to the `step` sent by [`EnvClient::step_start`].
    pub fn step_finish(&mut self) -> Result<Observation> {
        if self.pending.as_deref() != Some("step") {
            return Err(EnvError::Protocol {
                op: "step".into(),
                message: "no step in flight".into(),
                stderr: String::new(),
            });
        }
        let t = self.timeouts.step;
        let reply = self.recv("step", t)?;
        self.observation(reply, "step")
    }

    /// The scripted expert's action for the current observation.
    pub fn expert_action(&mut self) -> Result<Vec<f64>> {
        let t = self.timeouts.step;
        let reply = self.request("expert", Message::new(json!({"op": "expert"})), t)?;
        vector(&reply, "action", "expert")
    }

    /// Close the env and stop the server cleanly.
    pub fn close(mut self) -> Result<()> {
        let t = self.timeouts.step;
        let r = self.request("close", Message::new(json!({"op": "close"})), t);
        self.stdin.take();
        let deadline = Instant::now() + Duration::from_secs(5);
        while Instant::now() < deadline {
            if let Ok(Some(_)) = self.child.try_wait() {
                self.dead = true;
                return r.map(|_| ());
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        r.map(|_| ())
    }

    /// Send one request and wait for its reply (at most `timeout`). Error replies become
    /// `EnvError::Server`; a dead, silent or garbled server is killed and reported with its stderr.
    pub fn request(&mut self, op: &str, msg: Message, timeout: Duration) -> Result<Message> {
        self.send(op, &msg)?;
        self.recv(op, timeout)
    }

    fn send(&mut self, op: &str, msg: &Message) -> Result<()> {
        if self.dead {
            return Err(EnvError::Closed);
        }
        if let Some(p) = &self.pending {
            return Err(EnvError::Protocol {
                op: op.into(),
                message: format!("a `{p}` request is still waiting for its reply"),
                stderr: String::new(),
            });
        }
        let written = match self.stdin.as_mut() {
            Some(w) => w.write_all(&msg.encode()).and_then(|_| w.flush()),
            None => return Err(EnvError::Closed),
        };
        if written.is_err() {
            return Err(self.died(op));
        }
        self.pending = Some(op.to_string());
        Ok(())
    }

    fn recv(&mut self, op: &str, timeout: Duration) -> Result<Message> {
        self.pending = None;
        match self.rx.recv_timeout(timeout) {
            Ok(Ok(reply)) => {
                if reply.header.get("ok").and_then(Value::as_bool) == Some(true) {
                    return Ok(reply);
                }
                let err = reply.header.get("error").cloned().unwrap_or(Value::Null);
                let kind = err
                    .get("kind")
                    .and_then(Value::as_str)
                    .unwrap_or("unknown")
                    .to_string();
                let message = err
                    .get("message")
                    .and_then(Value::as_str)
                    .unwrap_or("(no message)")
                    .to_string();
                if kind == "protocol" {
                    self.kill();
                    return Err(EnvError::Protocol {
                        op: op.into(),
                        message,
                        stderr: self.stderr_tail(),
                    });
                }
                Err(EnvError::Server {
                    op: op.into(),
                    kind,
                    message,
                })
            }
            Ok(Err(e)) => {
                self.kill();
                Err(EnvError::Protocol {
                    op: op.into(),
                    message: e.to_string(),
                    stderr: self.stderr_tail(),
                })
            }
            Err(RecvTimeoutError::Timeout) => {
                self.kill();
                Err(EnvError::Timeout {
                    op: op.into(),
                    secs: timeout.as_secs_f64(),
                    stderr: self.stderr_tail(),
                })
            }
            Err(RecvTimeoutError::Disconnected) => Err(self.died(op)),
        }
    }

    /// The server went away: collect its exit status and the rest of its stderr.
    fn died(&mut self, op: &str) -> EnvError {
        self.dead = true;
        self.stdin.take();
        let deadline = Instant::now() + Duration::from_secs(3);
        let mut status = None;
        while Instant::now() < deadline {
            if let Ok(Some(s)) = self.child.try_wait() {
                status = Some(s);
                break;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        let status = match status {
            Some(s) => s.to_string(),
            None => {
                self.kill();
                "closed its output and was killed".to_string()
            }
        };
        while !self.stderr_done.load(Ordering::SeqCst)
            && Instant::now() < deadline + Duration::from_secs(1)
        {
            std::thread::sleep(Duration::from_millis(10));
        }
        EnvError::ServerDied {
            op: op.into(),
            status,
            stderr: self.stderr_tail(),
        }
    }

    fn kill(&mut self) {
        self.dead = true;
        self.stdin.take();
        let _ = self.child.kill();
        let _ = self.child.wait();
        let deadline = Instant::now() + Duration::from_secs(1);
        while !self.stderr_done.load(Ordering::SeqCst) && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    fn observation(&self, mut reply: Message, op: &str) -> Result<Observation> {
        let proto = |message: String| EnvError::Protocol {
            op: op.into(),
            message,
            stderr: String::new(),
        };
        let h = &reply.header;
        let t = h
            .get("t")
            .and_then(Value::as_u64)
            .ok_or_else(|| proto("observation without 't'".into()))? as u32;
        let reward = h.get("reward").and_then(Value::as_f64).unwrap_or(0.0);
        let success = h.get("success").and_then(Value::as_bool).unwrap_or(false);
        let truncated = h.get("truncated").and_then(Value::as_bool).unwrap_or(false);
        let variation = h.get("variation_info").map(|v| {
            let mut details = BTreeMap::new();
            if let Some(m) = v.as_object() {
                for (k, val) in m {
                    if k != "split" && k != "index" {
                        details.insert(
                            k.clone(),
                            val.as_str()
                                .map(str::to_string)
                                .unwrap_or_else(|| val.to_string()),
                        );
                    }
                }
            }
            VariationInfo {
                split: v
                    .get("split")
                    .and_then(Value::as_str)
                    .unwrap_or("")
                    .to_string(),
                index: v.get("index").and_then(Value::as_u64).unwrap_or(0),
                details,
            }
        });
        let mut images = Vec::with_capacity(self.cameras.len());
        for cam in &self.cameras {
            let b = reply
                .take_blob(&format!("image/{}", cam.name))
                .ok_or_else(|| {
                    proto(format!(
                        "observation lacks the image of camera {:?}",
                        cam.name
                    ))
                })?;
            if b.dtype != Dtype::U8 || b.shape != [cam.height as usize, cam.width as usize, 3] {
                return Err(proto(format!(
                    "camera {:?}: expected u8 {}x{}x3, got {} {:?}",
                    cam.name,
                    cam.height,
                    cam.width,
                    b.dtype.name(),
                    b.shape
                )));
            }
            images.push(Image {
                camera: cam.name.clone(),
                height: cam.height,
                width: cam.width,
                data: b.data,
            });
        }
        let proprio = vector(&reply, "proprio", op)?;
        let expert_action = match reply.blob("expert_action") {
            Some(_) => Some(vector(&reply, "expert_action", op)?),
            None => None,
        };
        Ok(Observation {
            t,
            reward,
            success,
            truncated,
            images,
            proprio,
            expert_action,
            variation,
        })
    }
}

impl Drop for EnvClient {
    fn drop(&mut self) {
        if self.dead {
            return;
        }
        // EOF on stdin makes the server close its env and exit; kill it if it lingers.
        self.stdin.take();
        let deadline = Instant::now() + Duration::from_secs(2);
        while Instant::now() < deadline {
            if let Ok(Some(_)) = self.child.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn parse_header<T: serde::de::DeserializeOwned>(reply: &Message, op: &str) -> Result<T> {
    serde_json::from_value(Value::Object(reply.header.clone())).map_err(|e| EnvError::Protocol {
        op: op.into(),
        message: format!("unexpected reply: {e}"),
        stderr: String::new(),
    })
}

fn vector(reply: &Message, name: &str, op: &str) -> Result<Vec<f64>> {
    reply
        .blob(name)
        .and_then(Blob::to_f64)
        .ok_or_else(|| EnvError::Protocol {
            op: op.into(),
            message: format!("reply lacks a float blob {name:?}"),
            stderr: String::new(),
        })
}
