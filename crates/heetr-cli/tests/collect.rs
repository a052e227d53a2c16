//! `heetr collect metaworld` end to end against the real env server. Needs `<repo>/.venv`
//! (CI runs scripts/setup_python.sh first); without it these tests print SKIPPED and pass,
//! except under CI, where a missing venv is a failure.
//! Episodes are capped at a few steps: CI has 2 cores.

mod common;

use std::path::Path;
use std::process::Output;

use common::{episodes, fails, heetr, ok, stderr, stdout, venv_python, venv_python_with};
use heetr_data::EpisodeReader;

fn collect(out: &Path, extra: &[&str]) -> Output {
    let out_s = out.to_str().unwrap();
    let mut args = vec![
        "collect",
        "metaworld",
        "--tasks",
        "door-unlock",
        "--max-steps",
        "12",
        "--resolution",
        "24",
        "--noise",
        "0.1",
        "--out",
        out_s,
    ];
    for (flag, default) in [("--seed", "7"), ("--episodes", "2")] {
        if !extra.contains(&flag) {
            args.extend_from_slice(&[flag, default]);
        }
    }
    args.extend_from_slice(extra);
    heetr(&args)
}

#[test]
fn ms_and_md_episodes_validate_are_deterministic_and_resume() {
    let Some(_py) = venv_python() else { return };
    let tmp = tempfile::tempdir().unwrap();
    let a_ms = tmp.path().join("a/ms");
    let a_md = tmp.path().join("a/md");
    let b_ms = tmp.path().join("b/ms");

    ok(&collect(&a_ms, &[]));
    ok(&collect(&a_md, &["--modalities", "video"]));
    ok(&collect(&b_ms, &["--workers", "2"]));

    // valid episodes with the right presence flags
    for dir in [&a_ms, &a_md] {
        ok(&heetr(&["data", "validate", dir.to_str().unwrap()]));
        assert!(
            dir.join("manifest.json").is_file(),
            "collect indexes the dataset"
        );
    }
    let ms = episodes(&a_ms);
    let md = episodes(&a_md);
    assert_eq!((ms.len(), md.len()), (2, 2));
    for p in &ms {
        let r = EpisodeReader::open(p).unwrap();
        let m = r.meta();
        assert!(
            m.has.video && m.has.proprio && m.has.action,
            "{}: {:?}",
            p.display(),
            m.has
        );
        assert_eq!(m.info.task, "door-unlock-v3");
        assert_eq!(m.info.extra.get("split").map(String::as_str), Some("train"));
        assert!(m.info.extra.contains_key("rand_vec"));
        assert_eq!(
            m.info.versions.get("mujoco").map(String::as_str),
            Some("3.3.0")
        );
        assert_eq!(m.num_steps, 13, "12 actions -> 13 observations");
        let d = r.decode().unwrap();
        assert_eq!(d.proprio.as_ref().unwrap().len(), 13 * 8);
        assert_eq!(d.action.as_ref().unwrap().len(), 13 * 4);
        assert!(d
            .action
            .as_ref()
            .unwrap()
            .iter()
            .all(|a| (-1.0..=1.0).contains(a)));
        assert_eq!(d.frames[0].len(), 13 * 24 * 24 * 3);
    }
    for p in &md {
        let r = EpisodeReader::open(p).unwrap();
        let m = r.meta();
        assert!(
            m.has.video && !m.has.proprio && !m.has.action,
            "{}: {:?}",
            p.display(),
            m.has
        );
        assert!(m.info.proprio.is_none() && m.info.action.is_none());
        let d = r.decode().unwrap();
        assert!(d.proprio.is_none() && d.action.is_none());
    }
    // variations differ between episodes
    let v: Vec<_> = ms
        .iter()
        .map(|p| EpisodeReader::open(p).unwrap().meta().info.variation)
        .collect();
    assert_eq!(v, vec![Some(0), Some(1)]);

    // determinism: same seed, another run (and another worker count), same payload
    let decode = |p: &Path| EpisodeReader::open(p).unwrap().decode().unwrap();
    let b = episodes(&b_ms);
    assert_eq!(b.len(), 2);
    for (pa, pb) in ms.iter().zip(&b) {
        assert_eq!(pa.file_name(), pb.file_name());
        let (da, db) = (decode(pa), decode(pb));
        assert_eq!(da.frames, db.frames, "{}", pa.display());
        assert_eq!(da.proprio, db.proprio);
        assert_eq!(da.action, db.action);
        assert_eq!(da.goals, db.goals);
        assert_eq!(da.meta.info, db.meta.info);
    }
    // the MD episodes are the same rollouts without the low-dim channels
    assert_eq!(decode(&md[0]).frames, decode(&ms[0]).frames);
    // another seed gives other noise
    let c_ms = tmp.path().join("c/ms");
    ok(&collect(&c_ms, &["--seed", "8", "--episodes", "1"]));
    assert_ne!(decode(&episodes(&c_ms)[0]).action, decode(&ms[0]).action);

    // resume: a complete dataset is left alone; a missing or broken episode is made again
    let reference = decode(&ms[1]);
    std::fs::remove_file(&ms[1]).unwrap();
    let f = std::fs::OpenOptions::new()
        .write(true)
        .open(&ms[0])
        .unwrap();
    f.set_len(100).unwrap();
    drop(f);
    let stdout = ok(&collect(&a_ms, &[]));
    assert!(stdout.contains("2 episodes (0 already there)"), "{stdout}");
    assert_eq!(decode(&ms[1]).action, reference.action);
    let stdout = ok(&collect(&a_ms, &[]));
    assert!(
        stdout.contains("2 episodes (2 already there)") && stdout.contains("rolled out 0 steps"),
        "{stdout}"
    );
    let stdout = ok(&collect(&a_ms, &["--episodes", "3"]));
    assert!(stdout.contains("3 episodes (2 already there)"), "{stdout}");

    // rerunning into the same directory with other settings is refused
    fails(&collect(&a_ms, &["--seed", "9"]), &["different settings"]);

    // simplified meshes: recorded, the same physics (proprio, actions), and not mixed in
    let d_ms = tmp.path().join("d/ms");
    ok(&collect(
        &d_ms,
        &["--mesh-detail", "0.1", "--episodes", "1"],
    ));
    let low = decode(&episodes(&d_ms)[0]);
    assert_eq!(
        low.meta.info.extra.get("mesh_detail").map(String::as_str),
        Some("0.1")
    );
    assert!(!decode(&ms[0]).meta.info.extra.contains_key("mesh_detail"));
    assert_eq!(low.proprio, decode(&ms[0]).proprio);
    assert_eq!(low.action, decode(&ms[0]).action);
    fails(
        &collect(&a_ms, &["--mesh-detail", "0.1"]),
        &["different settings", "extra.mesh_detail"],
    );
}

#[test]
fn only_successful_keeps_successes() {
    let Some(_py) = venv_python() else { return };
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("succ");
    // door-unlock succeeds in ~50 steps; a 12-step cap fails every attempt, so nothing is kept
    // and the attempt cap ends the run with a warning, not an endless loop
    let o = heetr(&[
        "collect",
        "metaworld",
        "--tasks",
        "door-unlock",
        "--episodes",
        "1",
        "--max-steps",
        "3",
        "--resolution",
        "16",
        "--modalities",
        "proprio,action",
        "--only-successful",
        "--out",
        out.to_str().unwrap(),
    ]);
    let stdout = ok(&o);
    assert!(stdout.contains("0 episodes"), "{stdout}");
    assert!(String::from_utf8_lossy(&o.stderr).contains("only 0 of 1 episodes succeeded"));
    assert!(episodes(&out).is_empty());
    // the failed attempts are remembered: a rerun rolls nothing out
    let stdout = ok(&heetr(&[
        "collect",
        "metaworld",
        "--tasks",
        "door-unlock",
        "--episodes",
        "1",
        "--max-steps",
        "3",
        "--resolution",
        "16",
        "--modalities",
        "proprio,action",
        "--only-successful",
        "--out",
        out.to_str().unwrap(),
    ]));
    assert!(stdout.contains("rolled out 0 steps"), "{stdout}");
}

#[test]
fn bad_input_is_a_clear_error() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("x");
    let out_s = out.to_str().unwrap();
    fails(
        &heetr(&[
            "collect",
            "metaworld",
            "--tasks",
            "door-unlock",
            "--modalities",
            "video,depth",
            "--out",
            out_s,
        ]),
        &["unknown modality `depth`"],
    );
    fails(
        &heetr(&[
            "collect",
            "metaworld",
            "--tasks",
            "door-unlock",
            "--mesh-detail",
            "0",
            "--out",
            out_s,
        ]),
        &["--mesh-detail 0 is out of range"],
    );
    fails(
        &heetr(&[
            "collect",
            "metaworld",
            "--tasks",
            "door-unlock",
            "--python",
            "/nonexistent/bin/python",
            "--out",
            out_s,
        ]),
        &["setup_python.sh"],
    );
    fails(
        &heetr(&[
            "collect",
            "metaworld",
            "--tasks",
            "door-unlock",
            "--max-steps",
            "501",
            "--out",
            out_s,
        ]),
        &["--max-steps"],
    );
    let file = tmp.path().join("a-file");
    std::fs::write(&file, b"").unwrap();
    let under_file = file.join("sub");
    fails(
        &heetr(&[
            "collect",
            "metaworld",
            "--tasks",
            "door-unlock",
            "--out",
            under_file.to_str().unwrap(),
        ]),
        &["cannot create the output directory"],
    );
    if venv_python().is_some() {
        fails(
            &heetr(&[
                "collect",
                "metaworld",
                "--tasks",
                "door-unlok",
                "--out",
                out_s,
            ]),
            &["unknown Meta-World task `door-unlok`"],
        );
        fails(
            &heetr(&[
                "collect",
                "metaworld",
                "--benchmark",
                "ml99",
                "--out",
                out_s,
            ]),
            &["unknown benchmark `ml99`"],
        );
    }
}

/// The venv's python, if robosuite imports in it.
fn robosuite_python() -> Option<std::path::PathBuf> {
    venv_python_with("robosuite")
}

#[test]
fn robosuite_lift_episode_validates_and_resumes() {
    let Some(_py) = robosuite_python() else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("lift");
    let out_s = out.to_str().unwrap();
    let args = [
        "collect",
        "robosuite",
        "--tasks",
        "lift",
        "--episodes",
        "1",
        "--cameras",
        "agentview,robot0_eye_in_hand",
        "--resolution",
        "32",
        "--max-steps",
        "80",
        "--out",
        out_s,
    ];
    let stdout = ok(&heetr(&args));
    assert!(stdout.contains("success 1/1"), "{stdout}");
    let files = episodes(&out);
    assert_eq!(files.len(), 1, "{files:?}");
    let r = EpisodeReader::open(&files[0]).unwrap();
    let meta = r.meta();
    assert_eq!(meta.info.source, "robosuite");
    assert_eq!(meta.info.task, "Lift");
    assert_eq!(meta.info.control_hz, 20.0);
    assert_eq!(meta.info.cameras.len(), 2);
    assert_eq!(meta.info.cameras[0].height, 32);
    assert_eq!(meta.info.proprio.as_ref().unwrap().dim(), 9);
    assert_eq!(meta.info.action.as_ref().unwrap().dim(), 7);
    assert_eq!(
        meta.info.extra.get("split").map(String::as_str),
        Some("train")
    );
    assert!(meta.success, "the Lift expert succeeds within 80 steps");
    assert!(meta.first_success_step.is_some());
    let v = heetr(&["data", "validate", out_s]);
    assert!(
        v.status.success(),
        "validate failed: {}{}",
        String::from_utf8_lossy(&v.stdout),
        String::from_utf8_lossy(&v.stderr)
    );
    // a rerun finds the episode and rolls nothing out
    let again = ok(&heetr(&args));
    assert!(again.contains("1 already there"), "{again}");
    assert!(again.contains("rolled out 0 steps"), "{again}");

    // determinism: another run with the same seed (same dataset name) writes the same bytes.
    // Its server makes the env twice (the camera probe, then the worker's make), which once left
    // every image uninitialised memory.
    let out_b = tmp.path().join("b/lift");
    let out_b_s = out_b.to_str().unwrap();
    let args_b: Vec<&str> = args
        .iter()
        .map(|&a| if a == out_s { out_b_s } else { a })
        .collect();
    ok(&heetr(&args_b));
    let files_b = episodes(&out_b);
    assert_eq!(files_b.len(), 1, "{files_b:?}");
    assert_eq!(files[0].file_name(), files_b[0].file_name());
    let (da, db) = (
        r.decode().unwrap(),
        EpisodeReader::open(&files_b[0]).unwrap().decode().unwrap(),
    );
    for (cam, (fa, fb)) in da.frames.iter().zip(&db.frames).enumerate() {
        let first = fa.iter().zip(fb).position(|(x, y)| x != y);
        assert!(
            first.is_none(),
            "camera {cam}: frames differ from byte {first:?}"
        );
    }
    assert_eq!(da.proprio, db.proprio);
    assert_eq!(da.action, db.action);
    assert_eq!(da.goals, db.goals);
    assert_eq!(da.meta.info, db.meta.info);
    assert!(
        std::fs::read(&files[0]).unwrap() == std::fs::read(&files_b[0]).unwrap(),
        "same seed, same settings: the episode files differ"
    );
}

#[test]
fn robosuite_bad_input_is_a_clear_error() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("x");
    let out_s = out.to_str().unwrap();
    fails(
        &heetr(&[
            "collect",
            "robosuite",
            "--tasks",
            "Lift",
            "--max-steps",
            "0",
            "--out",
            out_s,
        ]),
        &["--max-steps"],
    );
    if robosuite_python().is_none() {
        return;
    }
    fails(
        &heetr(&[
            "collect",
            "robosuite",
            "--tasks",
            "Lfit",
            "--episodes",
            "1",
            "--out",
            out_s,
        ]),
        &["unknown robosuite task `Lfit`; known tasks: Lift, Stack, Door"],
    );
    fails(
        &heetr(&[
            "collect",
            "robosuite",
            "--tasks",
            "Lift",
            "--episodes",
            "1",
            "--cameras",
            "agentview,corner",
            "--out",
            out_s,
        ]),
        &["robosuite has no camera 'corner'"],
    );
    assert!(episodes(&out).is_empty());
}

/// `heetr collect metaworld` of `episodes` door-unlock episodes into `out`, slow enough to be
/// caught running (150 steps at 48x48 each), started in a process group of its own so that a
/// signal can be sent to it and its env servers together, as Ctrl-C in a terminal does. With
/// `ignore_sigint` it starts with SIGINT ignored, as a job started with `&` from a script does
/// (how `heetr collect` once went on to the end through a SIGINT sent to its group).
fn spawn_collect(out: &Path, episodes: u32, ignore_sigint: bool) -> std::process::Child {
    use std::os::unix::process::CommandExt;
    let args = slow_args(out, episodes);
    let mut cmd = if ignore_sigint {
        let mut c = std::process::Command::new("sh");
        c.args(["-c", "trap '' INT; exec \"$0\" \"$@\"", common::BIN]);
        c
    } else {
        std::process::Command::new(common::BIN)
    };
    cmd.args(args)
        .env_remove("HEETR_PYTHON")
        .current_dir(common::repo_root())
        .process_group(0)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped());
    cmd.spawn().expect("spawn heetr collect")
}

/// The arguments of [`spawn_collect`].
fn slow_args(out: &Path, episodes: u32) -> Vec<String> {
    let episodes = episodes.to_string();
    [
        "collect",
        "metaworld",
        "--tasks",
        "door-unlock",
        "--episodes",
        &episodes,
        "--max-steps",
        "150",
        "--resolution",
        "48",
        "--seed",
        "7",
        "--out",
        out.to_str().unwrap(),
    ]
    .map(String::from)
    .to_vec()
}

/// [`spawn_collect`]'s collection run to the end.
fn slow_collect(out: &Path, episodes: u32) -> Output {
    let args = slow_args(out, episodes);
    heetr(&args.iter().map(String::as_str).collect::<Vec<_>>())
}

/// Waits up to `secs` for `n` episode files in `dir` (the run is then mid-collection).
fn wait_for_episodes(child: &mut std::process::Child, dir: &Path, n: usize, secs: u64) {
    let what = format!("{n} episode(s) were in {}", dir.display());
    common::wait_until(child, secs, &what, || episodes(dir).len() >= n);
}

/// The child's output once it exits, killing it after `secs`.
fn finish(mut child: std::process::Child, secs: u64) -> Output {
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(secs);
    while child.try_wait().unwrap().is_none() {
        if std::time::Instant::now() > deadline {
            let _ = child.kill();
            let o = child.wait_with_output().unwrap();
            panic!(
                "heetr collect did not stop within {secs} s: {}",
                String::from_utf8_lossy(&o.stderr)
            );
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    child.wait_with_output().unwrap()
}

/// Hidden temp files (`.NAME.PID.tmp`) left in `dir`.
fn temp_files(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
        .filter(|n| n.ends_with(".tmp"))
        .collect()
}

#[test]
fn a_second_writer_is_refused_and_a_killed_writers_lock_does_not_block() {
    let Some(_py) = venv_python() else { return };
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("ds");
    let mut first = spawn_collect(&out, 30, false);
    wait_for_episodes(&mut first, &out, 1, 120);
    // a second collection into the same directory stops at once and names the first
    let second = slow_collect(&out, 30);
    let err = stderr(&second);
    assert!(!second.status.success(), "{err}");
    assert!(
        err.contains("is in use by another writer")
            && err.contains(&format!("pid {} on ", first.id()))
            && err.contains("heetr collect metaworld")
            && err.contains(" UTC"),
        "{err}"
    );
    assert!(!err.contains("No such file or directory"), "{err}");
    // so does `heetr data index`
    let index = heetr(&["data", "index", out.to_str().unwrap()]);
    assert!(!index.status.success());
    assert!(
        stderr(&index).contains(&format!("pid {} on ", first.id())),
        "{}",
        stderr(&index)
    );
    // kill -9 leaves the lock file (and maybe a temp file) behind: neither blocks a rerun
    common::kill("-KILL", &first.id().to_string());
    let _ = first.wait();
    assert!(out.join(heetr_data::LOCK_FILE).is_file());
    let done = episodes(&out).len();
    let stdout = ok(&slow_collect(&out, done as u32 + 1));
    assert!(
        stdout.contains(&format!("{} episodes ({done} already there)", done + 1)),
        "{stdout}"
    );
    assert_eq!(temp_files(&out), Vec::<String>::new());
    ok(&heetr(&["data", "validate", out.to_str().unwrap()]));
}

#[test]
fn sigint_and_sigterm_stop_a_collection_cleanly_and_the_rerun_resumes() {
    let Some(_py) = venv_python() else { return };
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("ds");

    // SIGINT to the whole process group (heetr and its env servers), as Ctrl-C sends it, to a
    // heetr started with SIGINT ignored
    let mut run = spawn_collect(&out, 30, true);
    wait_for_episodes(&mut run, &out, 1, 120);
    common::kill("-INT", &format!("-{}", run.id()));
    let o = finish(run, 60);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(130), "{err}");
    let n = episodes(&out).len();
    assert!((1..30).contains(&n), "{n} episodes: {err}");
    assert!(
        err.contains(&format!(
            "stopped by SIGINT: {n} of 30 episodes written ({n} by this run)"
        )) && err.contains("rerun the same command to resume"),
        "{err}"
    );
    assert_eq!(temp_files(&out), Vec::<String>::new(), "{err}");
    ok(&heetr(&["data", "validate", out.to_str().unwrap()]));

    // SIGTERM to heetr alone (its servers get EOF): the rerun resumes, then stops with 143
    let mut run = spawn_collect(&out, 30, false);
    wait_for_episodes(&mut run, &out, n + 1, 120);
    common::kill("-TERM", &run.id().to_string());
    let o = finish(run, 60);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(143), "{err}");
    let m = episodes(&out).len();
    assert!((n + 1..30).contains(&m), "{m} episodes after {n}: {err}");
    assert!(
        err.contains(&format!(
            "stopped by SIGTERM: {m} of 30 episodes written ({} by this run)",
            m - n
        )),
        "{err}"
    );
    assert_eq!(temp_files(&out), Vec::<String>::new(), "{err}");

    // the same settings resume from there
    let stdout = ok(&slow_collect(&out, m as u32 + 1));
    assert!(
        stdout.contains(&format!("{} episodes ({m} already there)", m + 1)),
        "{stdout}"
    );
    ok(&heetr(&["data", "validate", out.to_str().unwrap()]));
}

/// A full disk, for real: the dataset directory is a 64 KiB tmpfs in a mount namespace of the
/// command's own (`unshare`), so the episode's writes fail with ENOSPC. Skipped where no tmpfs
/// can be mounted (no user namespaces, no root).
#[test]
fn a_full_disk_says_no_space_left_on_device() {
    let Some(_py) = venv_python() else { return };
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("full");
    std::fs::create_dir_all(&out).unwrap();
    let probe = std::process::Command::new("unshare")
        .args(["--user", "--map-root-user", "--mount", "sh", "-c"])
        .arg("mount -t tmpfs -o size=64k tmpfs \"$0\"")
        .arg(&out)
        .output();
    if !probe.as_ref().is_ok_and(|o| o.status.success()) {
        eprintln!(
            "SKIPPED: cannot mount a tmpfs with unshare ({}) (a_full_disk_says_no_space_left_on_device)",
            probe.map_or_else(|e| e.to_string(), |o| stderr(&o))
        );
        return;
    }
    // mount, collect, then list what is left there (the tmpfs vanishes with the namespace)
    let script = "mount -t tmpfs -o size=64k tmpfs \"$0\" || exit 99; \"$@\"; rc=$?; \
                  echo; echo LEFT:; ls -A \"$0\"; exit $rc";
    let o = common::run(
        std::process::Command::new("unshare")
            .args(["--user", "--map-root-user", "--mount", "sh", "-c", script])
            .arg(&out)
            .arg(common::BIN)
            .args([
                "collect",
                "metaworld",
                "--tasks",
                "door-unlock",
                "--episodes",
                "1",
                "--max-steps",
                "100",
                "--resolution",
                "64",
                "--out",
            ])
            .arg(&out)
            .env_remove("HEETR_PYTHON")
            .current_dir(common::repo_root()),
    );
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("No space left on device (os error 28)"),
        "{err}"
    );
    assert!(!err.contains("not a readable MCAP file"), "{err}");
    assert_eq!(
        err.matches("No space left on device").count(),
        1,
        "said once: {err}"
    );
    // nothing half-written is left: no episode, no temp file
    let left = stdout(&o);
    let left = left.split("LEFT:").nth(1).unwrap_or_default();
    assert!(!left.contains(".mcap"), "left on the full disk: {left}");
}
