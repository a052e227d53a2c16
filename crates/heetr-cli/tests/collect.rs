//! `heetr collect metaworld` end to end against the real env server. Needs `<repo>/.venv`
//! (CI runs scripts/setup_python.sh first); without it these tests print SKIPPED and pass,
//! except under CI, where a missing venv is a failure.
//! Episodes are capped at a few steps: CI has 2 cores.

mod common;

use std::path::Path;
use std::process::Output;

use common::{episodes, fails, heetr, ok, venv_python, venv_python_with};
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
