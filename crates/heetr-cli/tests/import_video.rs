//! `heetr import video` end to end: python/tests/make_videos.py writes small clips (frame t is
//! flat grey of level 16 + 20 t, so a decoded frame's index reads back from its mean) in H.264,
//! VP9 and AV1, and one corrupt file; the binary imports them, heetr-data reads the result back,
//! `heetr data validate` passes, a rerun resumes; and Meta-World renders made into a folder of
//! videos by `heetr_env.render_videos` import and train with configs/metaworld/pretrain-byod-cpu.toml
//! (docs/IMPORT.md, "Pretrain on your own videos"). Needs `<repo>/.venv` with PyAV and Meta-World
//! (scripts/setup_python.sh); without it the tests print SKIPPED and pass, except under CI.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use common::{episodes, heetr, heetr_in, ok, repo_root, stderr, stdout, venv_python_with};
use heetr_data::{CameraRole, Dataset, EpisodeReader};

fn venv_python() -> Option<PathBuf> {
    venv_python_with("av")
}

/// make_videos.py OUT --codec C --frames N --fps F --size HxW.
fn make(py: &Path, out: &Path, codec: &str, frames: usize, fps: usize) {
    let o = Command::new(py)
        .arg(repo_root().join("python/tests/make_videos.py"))
        .arg(out)
        .args(["--codec", codec, "--frames", &frames.to_string()])
        .args(["--fps", &fps.to_string(), "--size", "48x64"])
        .output()
        .expect("run make_videos.py");
    assert!(
        o.status.success(),
        "make_videos.py: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

/// The generator's level of frame t (python/tests/make_videos.py).
fn level(t: usize) -> f64 {
    ((16 + 20 * t) % 240) as f64
}

/// Index of the frame whose level is nearest the mean of the rows below the white bar (the top
/// 2 of 48 source rows: at most the top 4 of 84 after scaling).
fn index_of(frame: &[u8], h: usize, w: usize) -> usize {
    let rows = &frame[6 * w * 3..h * w * 3];
    let mean = rows.iter().map(|&v| v as f64).sum::<f64>() / rows.len() as f64;
    (0..12)
        .min_by(|&a, &b| {
            (level(a) - mean)
                .abs()
                .partial_cmp(&(level(b) - mean).abs())
                .unwrap()
        })
        .unwrap()
}

fn import(args: &[&str]) -> Output {
    let mut a = vec!["import", "video"];
    a.extend_from_slice(args);
    heetr(&a)
}

/// videos/door-open/{a.mp4 (H.264, 20 frames at 10 fps), b.webm (VP9, 16 at 8 fps)},
/// videos/drawer-close/{c.mkv (AV1, 12 at 10 fps), bad.mp4 (not a video)}.
fn clips(py: &Path, root: &Path) -> PathBuf {
    let v = root.join("videos");
    make(py, &v.join("door-open/a.mp4"), "libx264", 20, 10);
    make(py, &v.join("door-open/b.webm"), "libvpx-vp9", 16, 8);
    make(py, &v.join("drawer-close/c.mkv"), "libsvtav1", 12, 10);
    std::fs::write(
        v.join("drawer-close/bad.mp4"),
        b"\x00\x00\x00\x18ftypmp42 this is not a video",
    )
    .unwrap();
    v
}

#[test]
fn imports_each_file_as_an_md_episode_reports_the_bad_one_and_resumes() {
    let Some(py) = venv_python() else { return };
    let tmp = tempfile::tempdir().unwrap();
    let v = clips(&py, tmp.path());
    let out = tmp.path().join("mw");
    let (v_s, out_s) = (v.to_str().unwrap(), out.to_str().unwrap());

    let o = import(&[v_s, "--out", out_s]);
    let (so, se) = (stdout(&o), stderr(&o));
    assert_eq!(
        o.status.code(),
        Some(2),
        "a bad file fails the command: {so}{se}"
    );
    // one clear line naming the bad file; the rest imported
    let bad: Vec<&str> = se.lines().filter(|l| l.contains("bad.mp4")).collect();
    assert_eq!(bad.len(), 1, "{se}");
    assert!(bad[0].contains("not a readable video"), "{se}");
    assert!(
        se.contains("error: 1 of 4 videos could not be read"),
        "{se}"
    );
    assert!(
        so.contains("3 episodes (0 of 4 videos already there, 3 imported now, 1 failed)"),
        "{so}"
    );
    assert!(
        so.contains("tasks: door-open (2), drawer-close (1)"),
        "{so}"
    );
    assert!(
        so.contains("mapped: video frames -> /camera/corner/image (84x84"),
        "{so}"
    );
    ok(&heetr(&["data", "validate", out_s]));

    let ds = Dataset::open(&out).unwrap();
    let names: Vec<String> = episodes(&out)
        .iter()
        .map(|p| p.file_name().unwrap().to_string_lossy().to_string())
        .collect();
    assert_eq!(
        names,
        [
            "door-open_a.mcap",
            "door-open_b.mcap",
            "drawer-close_c.mcap"
        ]
    );
    assert_eq!(ds.len(), 3);
    let want = [
        ("door-open", 20, 10.0, "h264", "a.mp4"),
        ("door-open", 16, 8.0, "vp9", "b.webm"),
        ("drawer-close", 12, 10.0, "libdav1d", "c.mkv"),
    ];
    for (path, (task, steps, hz, codec, file)) in episodes(&out).iter().zip(want) {
        let r = EpisodeReader::open(path).unwrap();
        let m = r.meta();
        assert!(
            m.has.video && !m.has.proprio && !m.has.action,
            "{:?}",
            m.has
        );
        let info = &m.info;
        assert_eq!((info.source.as_str(), info.task.as_str()), ("video", task));
        assert_eq!((m.num_steps as usize, info.control_hz), (steps, hz));
        assert_eq!(info.cameras.len(), 1);
        let c = &info.cameras[0];
        assert_eq!(
            (c.name.as_str(), c.role, c.height, c.width),
            ("corner", CameraRole::Primary, 84, 84)
        );
        assert!(
            info.extra["source_file"].ends_with(file),
            "{:?}",
            info.extra
        );
        assert_eq!(info.extra["source_codec"], codec);
        assert_eq!(info.extra["source_size"], "48x64");
        assert_eq!(info.extra["fps"], "source");
        assert!(info.versions.contains_key("av"), "{:?}", info.versions);
        // every frame, in order
        let d = r.decode().unwrap();
        let idx: Vec<usize> = (0..steps)
            .map(|t| index_of(d.frame(0, t), 84, 84))
            .collect();
        assert_eq!(
            idx,
            (0..steps).map(|t| t % 12).collect::<Vec<_>>(),
            "{file}"
        );
    }
    // no temp files left behind by the failed one
    let left: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().to_string())
        .filter(|n| n.ends_with(".tmp"))
        .collect();
    assert!(left.is_empty(), "{left:?}");

    // rerun: the three are skipped (bytes unchanged), the bad file is reported again
    let before: Vec<Vec<u8>> = episodes(&out)
        .iter()
        .map(|p| std::fs::read(p).unwrap())
        .collect();
    std::fs::remove_file(v.join("drawer-close/bad.mp4")).unwrap();
    let so = ok(&import(&[v_s, "--out", out_s]));
    assert!(
        so.contains("3 episodes (3 of 3 videos already there, 0 imported now)"),
        "{so}"
    );
    let after: Vec<Vec<u8>> = episodes(&out)
        .iter()
        .map(|p| std::fs::read(p).unwrap())
        .collect();
    assert_eq!(before, after);
    // other settings on the same directory: refused, unless --overwrite
    let o = import(&[v_s, "--out", out_s, "--size", "32x32"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("with other settings (cameras, extra.resize differ); pass --overwrite"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn fps_size_camera_and_tasks_csv() {
    let Some(py) = venv_python() else { return };
    let tmp = tempfile::tempdir().unwrap();
    let v = tmp.path().join("v");
    make(&py, &v.join("x/a.mp4"), "libx264", 20, 10);
    make(&py, &v.join("x/b.mp4"), "libx265", 10, 10);
    let csv = tmp.path().join("tasks.csv");
    std::fs::write(&csv, "file,task\nx/a.mp4,reach-v3\nb.mp4,push-v3\n").unwrap();
    let out = tmp.path().join("o");
    let so = ok(&import(&[
        v.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--fps",
        "5",
        "--size",
        "32x48",
        "--camera",
        "front",
        "--tasks-csv",
        csv.to_str().unwrap(),
    ]));
    assert!(
        so.contains("resampled to 5 fps by the nearest frame"),
        "{so}"
    );
    let eps = episodes(&out);
    let mut got = Vec::new();
    for p in &eps {
        let r = EpisodeReader::open(p).unwrap();
        let d = r.decode().unwrap();
        let info = &d.meta.info;
        assert_eq!(info.control_hz, 5.0);
        assert_eq!(info.extra["source_fps"], "10");
        assert_eq!(info.extra["fps"], "5 (nearest frame)");
        let c = &info.cameras[0];
        assert_eq!((c.name.as_str(), c.height, c.width), ("front", 32, 48));
        let idx: Vec<usize> = (0..d.num_steps())
            .map(|t| index_of(d.frame(0, t), 32, 48))
            .collect();
        got.push((info.task.clone(), idx));
    }
    // 10 fps -> 5 fps: every other frame (t_k = k / 5 s; the source has frames at 0.1 s steps)
    assert_eq!(
        got,
        [
            ("reach-v3".to_string(), vec![0, 2, 4, 6, 8, 10, 0, 2, 4, 6]),
            ("push-v3".to_string(), vec![0, 2, 4, 6, 8]),
        ]
    );
    // a file the CSV does not list: an error before anything is written
    make(&py, &v.join("x/c.mp4"), "libx264", 5, 10);
    let out2 = tmp.path().join("o2");
    let o = import(&[
        v.to_str().unwrap(),
        "--out",
        out2.to_str().unwrap(),
        "--tasks-csv",
        csv.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("c.mp4: no row for it in --tasks-csv (add `x/c.mp4,TASK`)"),
        "{}",
        stderr(&o)
    );
    assert!(episodes(&out2).is_empty());
}

/// The first step of docs/IMPORT.md, "Pretrain on your own videos" (scripts/byod_example.sh),
/// at tiny sizes: Meta-World expert rollouts rendered and encoded by
/// `python -m heetr_env.render_videos` (a folder per task), imported, validated, and trained on
/// for a few steps with the walkthrough's config, beside a stand-in MS dataset.
#[test]
fn rendered_metaworld_videos_import_validate_and_train_with_the_byod_config() {
    let Some(py) = venv_python_with("metaworld") else {
        return;
    };
    if venv_python().is_none() {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let videos = tmp.path().join("videos");
    let o = Command::new(&py)
        .args(["-m", "heetr_env.render_videos"])
        .arg(&videos)
        .args(["--tasks", "reach,drawer-close", "--episodes", "1"])
        .args(["--max-steps", "11", "--size", "96x128"])
        .env("PYTHONPATH", repo_root().join("python"))
        .output()
        .expect("run heetr_env.render_videos");
    assert!(o.status.success(), "render_videos: {}", stderr(&o));
    // the config's MD path, relative to the working directory
    let md = tmp.path().join("data/byod/md-videos");
    let so = ok(&import(&[
        videos.to_str().unwrap(),
        "--out",
        md.to_str().unwrap(),
    ]));
    assert!(
        so.contains("2 episodes (0 of 2 videos already there, 2 imported now)"),
        "{so}"
    );
    assert!(
        so.contains("tasks: drawer-close-v3 (1), reach-v3 (1)"),
        "{so}"
    );
    ok(&heetr(&["data", "validate", md.to_str().unwrap()]));
    for p in episodes(&md) {
        let m = EpisodeReader::open(&p).unwrap().meta().clone();
        assert!(m.has.video && !m.has.proprio && !m.has.action);
        // the reset frame and one per action; one video frame per control step at 80 Hz
        assert_eq!((m.num_steps, m.info.control_hz), (12, 80.0));
        assert_eq!(m.info.extra["source_codec"], "h264");
        assert_eq!(m.info.extra["source_size"], "96x128");
        let c = &m.info.cameras[0];
        assert_eq!((c.name.as_str(), c.height, c.width), ("corner", 84, 84));
    }
    heetr_train::synthetic::write_dataset(
        &tmp.path().join("data/byod/ms-pretrain"),
        &heetr_train::synthetic::SyntheticSpec {
            episodes: 4,
            image: 84,
            proprio_dim: 8,
            action_dim: 4,
            ..Default::default()
        },
    )
    .unwrap();
    let cfg = repo_root().join("configs/metaworld/pretrain-byod-cpu.toml");
    let o = heetr_in(
        tmp.path(),
        &[
            "pretrain",
            "--config",
            cfg.to_str().unwrap(),
            "--out",
            "runs/byod",
            "--set",
            "train.steps=3",
            "--set",
            "train.batch_size=4",
            "--set",
            "train.checkpoint_every=3",
            "--set",
            "train.validate_every=3",
            "--set",
            "train.health_every=3",
        ],
    );
    assert!(o.status.success(), "{}{}", stdout(&o), stderr(&o));
    // both datasets were drawn from, the MD one with the video loss alone
    let err = stderr(&o);
    assert!(err.contains("md-videos") && err.contains("ms"), "{err}");
    assert!(tmp
        .path()
        .join("runs/byod/checkpoints/step-000003")
        .is_dir());
}

/// Ctrl-C part way through a streamed import (the path `heetr import lerobot` and `heetr import
/// rosbag` share): SIGINT to the whole process group, the Python reader included, stops it with
/// exit 130 and "stopped by SIGINT: N of M ..."; the N episodes on disk validate, no temp file is
/// left, and the rerun keeps them and imports the rest.
#[test]
fn sigint_stops_a_video_import_part_way_and_the_rerun_resumes() {
    use std::os::unix::process::CommandExt;
    let Some(py) = venv_python() else { return };
    let tmp = tempfile::tempdir().unwrap();
    // 40 copies of one 300-frame 240x320 H.264 clip: seconds to import
    let one = tmp.path().join("one.mp4");
    let o = Command::new(&py)
        .arg(repo_root().join("python/tests/make_videos.py"))
        .arg(&one)
        .args(["--codec", "libx264", "--frames", "300", "--fps", "30"])
        .args(["--size", "240x320"])
        .output()
        .expect("run make_videos.py");
    assert!(o.status.success(), "make_videos.py: {}", stderr(&o));
    let v = tmp.path().join("videos/reach-v3");
    std::fs::create_dir_all(&v).unwrap();
    for i in 0..40 {
        std::fs::copy(&one, v.join(format!("clip{i:02}.mp4"))).unwrap();
    }
    let out = tmp.path().join("md");
    let videos = tmp.path().join("videos");
    let args = [
        "import",
        "video",
        videos.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    let mut child = common::heetr_cmd()
        .args(args)
        .process_group(0)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("spawn heetr import video");
    let what = format!("an episode was in {}", out.display());
    common::wait_until(&mut child, 120, &what, || !episodes(&out).is_empty());
    common::kill("-INT", &format!("-{}", child.id()));
    let o = child.wait_with_output().unwrap();
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(130), "{err}");
    let n = episodes(&out).len();
    assert!((1..40).contains(&n), "{n} episodes: {err}");
    assert!(
        err.contains(&format!(
            "stopped by SIGINT: {n} of 40 episodes written ({n} by this run)"
        )),
        "{err}"
    );
    let temps: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
        .filter(|n| n.ends_with(".tmp"))
        .collect();
    assert!(temps.is_empty(), "{temps:?}");
    ok(&heetr(&["data", "validate", out.to_str().unwrap()]));
    for p in episodes(&out) {
        assert_eq!(EpisodeReader::open(&p).unwrap().meta().num_steps, 300);
    }
    let so = ok(&heetr(&args));
    assert!(
        so.contains(&format!(
            "40 episodes ({n} of 40 videos already there, {} imported now)",
            40 - n
        )),
        "{so}"
    );
}
