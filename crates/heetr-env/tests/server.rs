//! The client against fake servers (always) and the real Meta-World server (when the repo's
//! `.venv` exists; CI creates it with scripts/setup_python.sh before the tests, and without it
//! those tests fail under `CI` and print SKIPPED elsewhere: `support/python_gate.rs`).

#[path = "support/python_gate.rs"]
mod python_gate;

use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::time::Duration;

use heetr_env::{
    EnvClient, EnvError, GlBackend, GlChoice, MakeSpec, PythonEnv, ServerConfig, Split, Timeouts,
};

fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .ancestors()
        .nth(2)
        .unwrap()
        .to_path_buf()
}

fn fake_server(dir: &Path, body: &str) -> ServerConfig {
    let path = dir.join("fake-python");
    std::fs::write(&path, format!("#!/bin/sh\n{body}\n")).unwrap();
    std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o755)).unwrap();
    let mut cfg = ServerConfig::new(PythonEnv {
        python: path,
        package_dir: None,
    });
    cfg.gl = GlChoice::Fixed(GlBackend::Egl);
    cfg.timeouts = Timeouts {
        startup: Duration::from_secs(2),
        ..Timeouts::default()
    };
    cfg
}

#[test]
fn dead_server_reports_exit_and_stderr() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = fake_server(
        dir.path(),
        "echo 'ModuleNotFoundError: No module named heetr_env' >&2; exit 3",
    );
    let err = EnvClient::spawn(&cfg).unwrap_err();
    let msg = err.to_string();
    assert!(matches!(err, EnvError::ServerDied { .. }), "{msg}");
    assert!(
        msg.contains("exit status: 3") && msg.contains("No module named heetr_env"),
        "{msg}"
    );
}

#[test]
fn silent_server_times_out_instead_of_hanging() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = fake_server(dir.path(), "echo starting >&2; exec sleep 30");
    let t0 = std::time::Instant::now();
    let err = EnvClient::spawn(&cfg).unwrap_err();
    assert!(t0.elapsed() < Duration::from_secs(10));
    let msg = err.to_string();
    assert!(
        matches!(err, EnvError::Timeout { .. }) && msg.contains("starting"),
        "{msg}"
    );
}

#[test]
fn garbage_output_is_a_protocol_error() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = fake_server(
        dir.path(),
        "printf 'hello world, not a frame'; exec sleep 30",
    );
    let err = EnvClient::spawn(&cfg).unwrap_err();
    assert!(matches!(err, EnvError::Protocol { .. }), "{err}");
}

#[test]
fn missing_python_is_a_clear_error() {
    let err = heetr_env::python::discover(Some(Path::new("/nonexistent/bin/python"))).unwrap_err();
    assert!(err.to_string().contains("setup_python.sh"), "{err}");
}

fn real_config() -> Option<ServerConfig> {
    let py = python_gate::venv_python(&repo_root())?;
    Some(ServerConfig::new(PythonEnv {
        python: py,
        package_dir: Some(repo_root().join("python")),
    }))
}

fn door_lock(cameras: &[&str], max_steps: u32) -> MakeSpec {
    MakeSpec {
        suite: "metaworld".into(),
        task: "door-lock".into(),
        cameras: cameras.iter().map(|s| s.to_string()).collect(),
        height: 32,
        width: 40,
        max_steps,
        options: Default::default(),
    }
}

#[test]
fn metaworld_round_trip_determinism_and_errors() {
    let Some(cfg) = real_config() else { return };
    let mut env = EnvClient::spawn(&cfg).unwrap();
    assert_eq!(env.hello().protocol, 1);

    // errors are replies, the server keeps serving
    let err = env.reset(Split::Train, 0, false).unwrap_err();
    assert_eq!(err.server_kind(), Some("state_error"), "{err}");
    let mut bad = door_lock(&["corner"], 10);
    bad.task = "no-such-task".into();
    let err = env.make(&bad).unwrap_err();
    assert_eq!(err.server_kind(), Some("unknown_task"), "{err}");
    assert!(
        err.to_string().contains("door-lock-v3"),
        "lists the known tasks: {err}"
    );
    let err = env.make(&door_lock(&["nope"], 10)).unwrap_err();
    assert_eq!(err.server_kind(), Some("unknown_camera"), "{err}");

    let info = env.make(&door_lock(&["corner", "topview"], 5)).unwrap();
    assert_eq!(info.task, "door-lock-v3");
    assert_eq!(info.action_dim, 4);
    assert_eq!(info.proprio_names.len(), 8);
    assert_eq!(info.control_hz, 80.0);
    assert!(
        info.cameras[0].rotated_180,
        "corner renders upside down and is rotated"
    );
    assert!(info.versions.get("mujoco").is_some_and(|v| v == "3.3.0"));

    let o1 = env.reset(Split::Train, 2, true).unwrap();
    assert_eq!(o1.images.len(), 2);
    assert_eq!(
        (
            o1.images[0].height,
            o1.images[0].width,
            o1.images[0].data.len()
        ),
        (32, 40, 32 * 40 * 3)
    );
    assert_eq!(o1.proprio.len(), 8);
    assert_eq!(
        o1.proprio[0..4],
        o1.proprio[4..8],
        "after reset prev == cur"
    );
    let a = o1.expert_action.clone().unwrap();
    assert_eq!(a.len(), 4);
    let v = o1.variation.clone().unwrap();
    assert_eq!((v.split.as_str(), v.index), ("train", 2));
    assert!(v.details.contains_key("rand_vec"));

    let s1 = env.step(&a, false).unwrap();
    assert_eq!(s1.t, 1);
    assert!(s1.expert_action.is_none());
    assert_eq!(env.expert_action().unwrap().len(), 4);
    let err = env.step(&[0.0; 3], false).unwrap_err();
    assert_eq!(err.server_kind(), Some("bad_request"), "{err}");

    // another variation, then back: bit-identical start
    let other = env.reset(Split::Test, 2, false).unwrap();
    assert_ne!(other.proprio, o1.proprio);
    let o2 = env.reset(Split::Train, 2, true).unwrap();
    assert_eq!(o2, o1);
    // max_steps: the 5th step truncates, a 6th is refused
    let mut last = o2;
    for _ in 0..5 {
        last = env.step(&[0.0, 0.0, 0.0, 0.0], false).unwrap();
    }
    assert!(last.truncated);
    let err = env.step(&[0.0; 4], false).unwrap_err();
    assert_eq!(err.server_kind(), Some("state_error"), "{err}");
    env.close().unwrap();
}

#[test]
fn killed_server_is_reported_not_hung() {
    let Some(cfg) = real_config() else { return };
    let mut env = EnvClient::spawn(&cfg).unwrap();
    env.make(&door_lock(&[], 10)).unwrap();
    env.reset(Split::Train, 0, false).unwrap();
    // SAFETY-free kill of our own child by pid
    std::process::Command::new("kill")
        .arg("-9")
        .arg(env.pid().to_string())
        .status()
        .unwrap();
    let err = env.step(&[0.0; 4], false).unwrap_err();
    assert!(matches!(err, EnvError::ServerDied { .. }), "{err}");
    assert!(err.to_string().contains("signal: 9"), "{err}");
    assert!(matches!(
        env.step(&[0.0; 4], false).unwrap_err(),
        EnvError::Closed
    ));
}

/// Jobs 0..6 on 2 servers; job 2 kills its own server first, fails, and is handed out once more
/// (`done` queues a retry): the pool drops the dead server, starts a new one for that worker's
/// next job, and every job finishes.
#[test]
fn pool_respawns_a_dead_server_and_the_others_go_on() {
    use heetr_env::{Dispatch, EnvPool};
    use std::collections::BTreeSet;

    struct Jobs {
        todo: Vec<u32>,
        failed: Vec<u32>,
        ok: BTreeSet<(u32, u32)>,
    }
    impl Dispatch<u32, EnvError> for Jobs {
        type Job = (u32, bool);
        fn next(&mut self) -> Option<(u32, bool)> {
            if let Some(j) = self.failed.pop() {
                return Some((j, true));
            }
            self.todo.pop().map(|j| (j, false))
        }
        fn done(&mut self, (job, _): (u32, bool), result: Result<u32, EnvError>) {
            match result {
                Ok(pid) => assert!(self.ok.insert((job, pid))),
                Err(e) => {
                    assert!(matches!(e, EnvError::ServerDied { .. }), "{e}");
                    self.failed.push(job);
                }
            }
        }
    }

    let Some(cfg) = real_config() else { return };
    let pool = EnvPool::spawn(&cfg, 2).unwrap();
    assert_eq!(pool.len(), 2);
    let jobs = Jobs {
        todo: (0..6).rev().collect(),
        failed: Vec::new(),
        ok: BTreeSet::new(),
    };
    let jobs = pool.run(jobs, |env, made: &mut bool, &(job, retry): &(u32, bool)| {
        if !*made {
            env.make(&door_lock(&[], 10))?;
            *made = true;
        }
        env.reset(Split::Train, job as u64, false)?;
        if job > 2 {
            // Slower than the kill below, so the killed server's worker has jobs left.
            std::thread::sleep(Duration::from_millis(200));
        }
        if job == 2 && !retry {
            std::process::Command::new("kill")
                .args(["-9", &env.pid().to_string()])
                .status()
                .unwrap();
        }
        env.step(&[0.0; 4], false)?;
        Ok(env.pid())
    });
    let done: Vec<u32> = jobs.ok.iter().map(|&(j, _)| j).collect();
    assert_eq!(done, (0..6).collect::<Vec<_>>(), "every job finished once");
    let pids: BTreeSet<u32> = jobs.ok.iter().map(|&(_, p)| p).collect();
    assert_eq!(
        pids.len(),
        3,
        "two servers and the one started after the kill: {pids:?}"
    );
}
