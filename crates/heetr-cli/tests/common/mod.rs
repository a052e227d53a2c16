//! Helpers the CLI integration tests share: the repository, the `heetr` binary, its output,
//! the venv's Python. Each test file uses a part (`mod common;`).
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The `heetr` binary under test.
pub const BIN: &str = env!("CARGO_BIN_EXE_heetr");

/// The repository root (two levels above this crate).
pub fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .ancestors()
        .nth(2)
        .unwrap()
        .to_path_buf()
}

/// `heetr` run from the repository root with `HEETR_PYTHON` unset, so the env server is found
/// as a user's would be (`--python`, else `<repo>/.venv`). Add args and env, then [`run`].
pub fn heetr_cmd() -> Command {
    let mut cmd = Command::new(BIN);
    cmd.env_remove("HEETR_PYTHON").current_dir(repo_root());
    cmd
}

/// Runs a command to the end; a panic in its stderr fails the test (user errors are not crashes).
pub fn run(cmd: &mut Command) -> Output {
    let out = cmd.output().expect("run heetr");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("panicked"), "heetr panicked: {stderr}");
    out
}

/// `heetr ARGS` as [`heetr_cmd`] sets it up.
pub fn heetr(args: &[&str]) -> Output {
    run(heetr_cmd().args(args))
}

/// `heetr ARGS` with extra environment variables.
pub fn heetr_env(args: &[&str], env: &[(&str, &str)]) -> Output {
    let mut cmd = heetr_cmd();
    cmd.args(args);
    for (k, v) in env {
        cmd.env(k, v);
    }
    run(&mut cmd)
}

/// `heetr ARGS` from another working directory (relative paths in ARGS resolve there).
pub fn heetr_in(cwd: &Path, args: &[&str]) -> Output {
    run(heetr_cmd().current_dir(cwd).args(args))
}

pub fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).to_string()
}

pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).to_string()
}

/// stdout then stderr.
pub fn text(o: &Output) -> String {
    format!("{}{}", stdout(o), stderr(o))
}

/// Asserts success; returns stdout.
pub fn ok(o: &Output) -> String {
    assert!(
        o.status.success(),
        "heetr failed ({}):\nstdout: {}\nstderr: {}",
        o.status,
        stdout(o),
        stderr(o)
    );
    stdout(o)
}

/// Asserts a user error: exit 2, every needle in stderr, no backtrace hint.
pub fn fails(o: &Output, needles: &[&str]) {
    let stderr = stderr(o);
    assert_eq!(
        o.status.code(),
        Some(2),
        "expected exit 2; stderr: {stderr}"
    );
    for n in needles {
        assert!(stderr.contains(n), "stderr lacks {n:?}: {stderr}");
    }
    assert!(!stderr.contains("RUST_BACKTRACE"), "{stderr}");
}

/// The `.mcap` files of a directory, sorted (none if it does not exist).
pub fn episodes(dir: &Path) -> Vec<PathBuf> {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut v: Vec<PathBuf> = rd
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
        .collect();
    v.sort();
    v
}

/// Whether the end-to-end tier runs (the top-level tests/, tests/README.md): `HEETR_SWEEP_E2E=1`
/// runs it, `HEETR_SWEEP_E2E=0` skips it, and otherwise it runs when the single-node Slurm of
/// `scripts/setup_slurm.sh` is up (its `$HEETR_SLURM_DIR/env`, default `/tmp/heetr-slurm/env`),
/// as in CI. `Err` says why not.
pub fn e2e_tier() -> Result<(), String> {
    let slurm_env =
        Path::new(&std::env::var("HEETR_SLURM_DIR").unwrap_or_else(|_| "/tmp/heetr-slurm".into()))
            .join("env");
    match std::env::var("HEETR_SWEEP_E2E").ok().as_deref() {
        Some("1") => Ok(()),
        Some("0") => Err("HEETR_SWEEP_E2E=0".into()),
        _ if slurm_env.is_file() => Ok(()),
        _ => Err(format!(
            "no single-node Slurm ({} missing; scripts/setup_slurm.sh) and HEETR_SWEEP_E2E is not 1",
            slurm_env.display()
        )),
    }
}

/// `bash <repo>/scripts/SCRIPT ARGS` with `HEETR` set to the binary under test, to the end.
pub fn script(name: &str, args: &[&str]) -> Output {
    Command::new("bash")
        .arg(repo_root().join("scripts").join(name))
        .args(args)
        .env("HEETR", BIN)
        .output()
        .unwrap()
}

/// The Python gate every venv-dependent test uses (one file, shared with heetr-env's tests):
/// under `CI` a missing venv fails the test, elsewhere it prints `SKIPPED: <why>`.
#[path = "../../../heetr-env/tests/support/python_gate.rs"]
mod python_gate;

/// `<repo>/.venv/bin/python`, or `None` after saying SKIPPED (a failure under `CI`).
pub fn venv_python() -> Option<PathBuf> {
    python_gate::venv_python(&repo_root())
}

/// The venv's python if `import MODULE` works in it, or `None` after saying SKIPPED (a failure
/// under `CI`).
pub fn venv_python_with(module: &str) -> Option<PathBuf> {
    python_gate::venv_python_with(&repo_root(), module)
}

/// `kill SIG -- TARGET` (a pid, or `-PGID` for a process group); asserts it was delivered.
pub fn kill(sig: &str, target: &str) {
    let st = Command::new("kill")
        .args([sig, "--", target])
        .status()
        .unwrap();
    assert!(st.success(), "kill {sig} {target}");
}

/// Polls `ready` until it says yes, for up to `secs`; panics, naming `what`, when `child` exits
/// first or time runs out (the child is then still running, part way through its work).
pub fn wait_until(
    child: &mut std::process::Child,
    secs: u64,
    what: &str,
    mut ready: impl FnMut() -> bool,
) {
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(secs);
    while !ready() {
        if let Some(status) = child.try_wait().unwrap() {
            panic!("the command ended ({status}) before {what}");
        }
        assert!(
            std::time::Instant::now() < deadline,
            "not {what} within {secs} s"
        );
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
}
