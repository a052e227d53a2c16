//! `heetr import lerobot` end to end on datasets LeRobot itself wrote (data/fixtures/lerobot/:
//! v3.0 by lerobot 0.4.4 in AV1, H.264 and HEVC; v2.1 by lerobot 0.3.3, no actions; v30-image and
//! v21-image with a `dtype: image` camera, PNG bytes in the parquet rows): mapping,
//! presence flags, values bit for bit, frames, `heetr data validate`, bad input (a missing video
//! or parquet file, a mapping naming an absent field, a truncated video part way), resume, and
//! a tiny pretraining run on the imports. Needs `<repo>/.venv` with pyarrow and PyAV
//! (scripts/setup_python.sh); without it the tests print SKIPPED and pass, except under CI.

mod common;

use std::path::{Path, PathBuf};
use std::process::Output;

use common::{episodes, heetr, heetr_in, ok, repo_root, stderr, stdout, venv_python_with};
use heetr_data::{CameraRole, EpisodeReader};

fn venv_python() -> Option<PathBuf> {
    venv_python_with("pyarrow")
}

fn fixture(name: &str) -> PathBuf {
    let p = repo_root().join("data/fixtures/lerobot").join(name);
    assert!(
        p.is_dir(),
        "{} is missing (data/fixtures/lerobot/README.md)",
        p.display()
    );
    p
}

fn import(dir: &Path, out: &Path, extra: &[&str]) -> Output {
    let mut a = vec![
        "import",
        "lerobot",
        dir.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    a.extend_from_slice(extra);
    heetr(&a)
}

/// data/fixtures/lerobot/make.py's formulas.
fn state(e: usize, t: usize, j: usize) -> f32 {
    (e as f64 * 100.0 + t as f64 + j as f64 / 8.0) as f32
}
fn action(e: usize, t: usize, j: usize) -> f32 {
    (((e * 8 + t * 2 + j) % 256) as f64 / 256.0 - 0.5) as f32
}
/// (left, right) levels of frame t of episode e.
fn levels(e: usize, t: usize) -> (f64, f64) {
    (((16 + 20 * t) % 240) as f64, ((40 + 80 * e) % 240) as f64)
}

/// Mean of columns [x0, x1) of an HxW rgb frame.
fn mean(frame: &[u8], w: usize, x0: usize, x1: usize) -> f64 {
    let (mut s, mut n) = (0.0, 0usize);
    for (i, px) in frame.chunks_exact(3).enumerate() {
        let x = i % w;
        if x >= x0 && x < x1 {
            s += px.iter().map(|&v| v as f64).sum::<f64>();
            n += 3;
        }
    }
    s / n as f64
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap().flatten() {
        let p = e.path();
        if p.is_dir() {
            copy_dir(&p, &to.join(e.file_name()));
        } else {
            std::fs::copy(&p, to.join(e.file_name())).unwrap();
        }
    }
}

#[test]
fn v30_in_each_codec_maps_cameras_state_action_and_tasks() {
    let Some(_py) = venv_python() else { return };
    let tmp = tempfile::tempdir().unwrap();
    for name in ["v30", "v30-h264", "v30-hevc"] {
        let out = tmp.path().join(name);
        let so = ok(&import(&fixture(name), &out, &[]));
        assert!(
            so.contains("3 episodes (0 of 3 episodes already there, 3 imported now)"),
            "{so}"
        );
        assert!(
            so.contains(
                "mapped: observation.state (6) -> /proprio, names x y z roll pitch gripper"
            ),
            "{so}"
        );
        assert!(so.contains("mapped: action (4) -> /action"), "{so}");
        assert!(
            so.contains("next.reward (rewards and done flags: HEETR episodes keep none)"),
            "{so}"
        );
        ok(&heetr(&["data", "validate", out.to_str().unwrap()]));
        let eps = episodes(&out);
        let steps = [10usize, 8, 12];
        let tasks = [
            "open the drawer",
            "push the block; then stop",
            "open the drawer",
        ];
        assert_eq!(eps.len(), 3);
        for (e, path) in eps.iter().enumerate() {
            let r = EpisodeReader::open(path).unwrap();
            let d = r.decode().unwrap();
            let m = &d.meta;
            assert!(m.has.video && m.has.proprio && m.has.action, "{:?}", m.has);
            assert_eq!(m.num_steps as usize, steps[e]);
            let i = &m.info;
            assert_eq!(
                (i.source.as_str(), i.task.as_str(), i.control_hz),
                ("lerobot", tasks[e], 10.0)
            );
            assert_eq!(i.extra["source_episode"], e.to_string());
            assert_eq!(i.extra["lerobot_version"], "v3.0");
            assert_eq!(
                i.extra["source_dataset"],
                fixture(name).canonicalize().unwrap().display().to_string()
            );
            let cams: Vec<(&str, CameraRole, u32)> = i
                .cameras
                .iter()
                .map(|c| (c.name.as_str(), c.role, c.height))
                .collect();
            assert_eq!(
                cams,
                [
                    ("front", CameraRole::Primary, 84),
                    ("wrist", CameraRole::Wrist, 84)
                ]
            );
            assert_eq!(
                i.action.as_ref().unwrap().names,
                ["dx", "dy", "dz", "gripper"]
            );
            let (p, a) = (d.proprio.as_ref().unwrap(), d.action.as_ref().unwrap());
            for t in 0..steps[e] {
                for j in 0..6 {
                    assert_eq!(
                        p[t * 6 + j].to_bits(),
                        state(e, t, j).to_bits(),
                        "{name} e{e} t{t}"
                    );
                }
                for j in 0..4 {
                    assert_eq!(
                        a[t * 4 + j].to_bits(),
                        action(e, t, j).to_bits(),
                        "{name} e{e} t{t}"
                    );
                }
                for cam in 0..2 {
                    let f = d.frame(cam, t);
                    let (l, rr) = (mean(f, 84, 5, 37), mean(f, 84, 47, 79));
                    let (wl, wr) = levels(e, t);
                    assert!(
                        (l - wl).abs() < 5.0 && (rr - wr).abs() < 5.0,
                        "{name} e{e} t{t} cam{cam}: {l} {rr}"
                    );
                }
            }
        }
    }
}

#[test]
fn v21_without_actions_is_modally_deficient() {
    let Some(_py) = venv_python() else { return };
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("v21");
    let so = ok(&import(&fixture("v21"), &out, &["--size", "32x32"]));
    assert!(
        so.contains("no action feature: the episodes have no actions (modally deficient"),
        "{so}"
    );
    ok(&heetr(&["data", "validate", out.to_str().unwrap()]));
    for (e, path) in episodes(&out).iter().enumerate() {
        let r = EpisodeReader::open(path).unwrap();
        let m = r.meta();
        assert!(m.has.video && m.has.proprio && !m.has.action, "{:?}", m.has);
        assert_eq!(m.info.extra["lerobot_version"], "v2.1");
        assert_eq!(m.info.task, "wave");
        assert_eq!(m.num_steps as usize, [10, 9, 11][e]);
        assert_eq!(
            m.info.proprio.as_ref().unwrap().names,
            ["j0", "j1", "j2", "j3", "j4", "j5"]
        );
        let d = r.decode().unwrap();
        let f = d.frame(0, 3);
        assert!((mean(f, 32, 2, 14) - levels(e, 3).0).abs() < 5.0);
        assert!((mean(f, 32, 18, 30) - levels(e, 3).1).abs() < 5.0);
    }
}

#[test]
fn image_features_are_cameras_in_v30_and_v21() {
    let Some(_py) = venv_python() else { return };
    let tmp = tempfile::tempdir().unwrap();
    for (name, version) in [("v30-image", "v3.0"), ("v21-image", "v2.1")] {
        let out = tmp.path().join(name);
        let so = ok(&import(&fixture(name), &out, &[]));
        assert!(
            so.contains("2 episodes (0 of 2 episodes already there, 2 imported now)"),
            "{so}"
        );
        assert!(
            so.contains("mapped: observation.images.front (image: encoded frames in the parquet rows, 32x32) -> /camera/front/image (84x84"),
            "{so}"
        );
        assert!(
            so.contains("mapped: observation.images.wrist (video, 32x32) -> /camera/wrist/image"),
            "{so}"
        );
        assert!(!so.contains("not read"), "{so}");
        ok(&heetr(&["data", "validate", out.to_str().unwrap()]));
        for (e, path) in episodes(&out).iter().enumerate() {
            let r = EpisodeReader::open(path).unwrap();
            let d = r.decode().unwrap();
            let i = &d.meta.info;
            assert!(d.meta.has.video && d.meta.has.action, "{:?}", d.meta.has);
            assert_eq!(i.extra["lerobot_version"], version);
            assert_eq!(
                i.extra["cameras"],
                "front=observation.images.front wrist=observation.images.wrist"
            );
            assert!(i.versions.contains_key("pillow"), "{:?}", i.versions);
            let cams: Vec<(&str, CameraRole)> = i
                .cameras
                .iter()
                .map(|c| (c.name.as_str(), c.role))
                .collect();
            assert_eq!(
                cams,
                [("front", CameraRole::Primary), ("wrist", CameraRole::Wrist)]
            );
            assert_eq!(d.num_steps(), [6, 5][e]);
            for t in 0..d.num_steps() {
                let (wl, wr) = levels(e, t);
                // the PNG frames are lossless: flat halves stay flat through the resize
                let f = d.frame(0, t);
                let (l, rr) = (mean(f, 84, 5, 37), mean(f, 84, 47, 79));
                assert!(
                    (l - wl).abs() < 0.5 && (rr - wr).abs() < 0.5,
                    "{name} e{e} t{t}: {l} {rr}"
                );
                let f = d.frame(1, t);
                let (l, rr) = (mean(f, 84, 5, 37), mean(f, 84, 47, 79));
                assert!((l - wl).abs() < 5.0 && (rr - wr).abs() < 5.0);
                for j in 0..4 {
                    let a = d.action.as_ref().unwrap()[t * 4 + j];
                    assert_eq!(a.to_bits(), action(e, t, j).to_bits());
                }
            }
        }
    }
    // --cameras takes an image feature alone
    let out = tmp.path().join("front-only");
    ok(&import(
        &fixture("v30-image"),
        &out,
        &["--cameras", "front"],
    ));
    let r = EpisodeReader::open(&episodes(&out)[0]).unwrap();
    assert_eq!(r.meta().info.cameras.len(), 1);
}

#[test]
fn missing_files_and_absent_fields_stop_before_writing() {
    let Some(_py) = venv_python() else { return };
    let tmp = tempfile::tempdir().unwrap();
    let ds = tmp.path().join("ds");
    copy_dir(&fixture("v30"), &ds);
    let out = tmp.path().join("out");
    std::fs::remove_file(ds.join("videos/observation.images.wrist/chunk-000/file-000.mp4"))
        .unwrap();
    let o = import(&ds, &out, &[]);
    assert_eq!(o.status.code(), Some(2));
    let e = stderr(&o);
    assert_eq!(e.trim_end().lines().count(), 1, "one line: {e}");
    assert!(
        e.contains("observation.images.wrist/chunk-000/file-000.mp4: missing (episode 0's observation.images.wrist video); the dataset is incomplete: restore the file or download the dataset again"),
        "{e}"
    );
    assert!(episodes(&out).is_empty(), "nothing written");
    // without that camera it imports
    ok(&import(&ds, &out, &["--cameras", "front"]));
    assert_eq!(episodes(&out).len(), 3);
    std::fs::remove_file(ds.join("data/chunk-000/file-000.parquet")).unwrap();
    let o = import(&ds, &tmp.path().join("out2"), &["--cameras", "front"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("data/chunk-000/file-000.parquet: missing (episode 0's frames)"),
        "{}",
        stderr(&o)
    );

    let o = import(
        &fixture("v30"),
        &tmp.path().join("out3"),
        &["--state", "observation.joints"],
    );
    assert_eq!(o.status.code(), Some(2));
    let e = stderr(&o);
    assert!(
        e.contains("meta/info.json: no feature 'observation.joints' for --state"),
        "{e}"
    );
    assert!(e.contains("pass --state with one of them"), "{e}");
    assert!(episodes(&tmp.path().join("out3")).is_empty());
}

#[test]
fn a_truncated_video_stops_part_way_and_a_rerun_resumes() {
    let Some(_py) = venv_python() else { return };
    let tmp = tempfile::tempdir().unwrap();
    let ds = tmp.path().join("ds");
    copy_dir(&fixture("v21"), &ds);
    let video = ds.join("videos/chunk-000/observation.images.front/episode_000002.mp4");
    let whole = std::fs::read(&video).unwrap();
    std::fs::write(&video, &whole[..whole.len() / 2]).unwrap();
    let out = tmp.path().join("out");
    let o = import(&ds, &out, &[]);
    assert_eq!(o.status.code(), Some(2), "{}", stdout(&o));
    let e = stderr(&o);
    assert!(e.contains("episode_000002.mp4"), "{e}");
    assert!(
        e.contains("episodes already written stay valid, rerun to resume"),
        "{e}"
    );
    // the two episodes before it are whole, nothing half-written
    let names: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().to_string())
        .filter(|n| n.ends_with(".mcap") || n.ends_with(".tmp"))
        .collect::<std::collections::BTreeSet<_>>()
        .into_iter()
        .collect();
    assert_eq!(names, ["episode_000000.mcap", "episode_000001.mcap"]);
    for p in episodes(&out) {
        EpisodeReader::open(&p).unwrap().decode().unwrap();
    }
    std::fs::write(&video, &whole).unwrap();
    let so = ok(&import(&ds, &out, &[]));
    assert!(
        so.contains("3 episodes (2 of 3 episodes already there, 1 imported now)"),
        "{so}"
    );
    ok(&heetr(&["data", "validate", out.to_str().unwrap()]));
}

#[test]
fn imported_lerobot_data_validates_and_trains() {
    let Some(_py) = venv_python() else { return };
    let tmp = tempfile::tempdir().unwrap();
    // the tiny pretraining config: MD = v2.1 (video + state), MS = v3.0 (video, state, action)
    let md = tmp.path().join("data/metaworld/md-pretrain");
    let ms = tmp.path().join("data/metaworld/ms-pretrain");
    ok(&import(&fixture("v21"), &md, &[]));
    ok(&import(&fixture("v30"), &ms, &["--cameras", "front"]));
    for d in [&md, &ms] {
        ok(&heetr(&["data", "validate", d.to_str().unwrap()]));
    }
    let cfg = repo_root().join("configs/metaworld/pretrain-heetr-tiny.toml");
    let o = heetr_in(
        tmp.path(),
        &[
            "pretrain",
            "--config",
            cfg.to_str().unwrap(),
            "--out",
            "runs/lerobot",
            "--set",
            "model.cameras=[\"front\"]",
            "--set",
            "model.proprio_dim=6",
            "--set",
            "model.action_dim=4",
            "--set",
            "model.window=6",
            "--set",
            "train.steps=3",
            "--set",
            "train.checkpoint_every=3",
            "--set",
            "train.validate_every=3",
            "--set",
            "train.health_every=3",
        ],
    );
    assert!(o.status.success(), "{}{}", stdout(&o), stderr(&o));
    assert!(tmp
        .path()
        .join("runs/lerobot/checkpoints/step-000003")
        .is_dir());
}
