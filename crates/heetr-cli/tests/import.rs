//! `heetr import robomimic` end to end: python/tests/make_robomimic.py writes small robomimic
//! files (demo_0, demo_2, demo_10; 2 cameras 8x8; values that are formulas of demo, step and
//! index), the binary imports them, and heetr-data reads the result back. Needs `<repo>/.venv`
//! with h5py (scripts/setup_python.sh); without it the tests print SKIPPED and pass, except
//! under CI, where a missing venv is a failure.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use common::{episodes, fails, heetr, heetr_env, ok, repo_root, venv_python_with};
use heetr_data::{CameraRole, Dataset, EpisodeReader};

/// The venv's python when it has h5py; under CI its absence is a failure (common's gate).
fn venv_python() -> Option<PathBuf> {
    venv_python_with("h5py")
}

/// Write a test file with make_robomimic.py (`variant` as its --variant).
fn make(py: &Path, dir: &Path, variant: &str) -> PathBuf {
    let out = dir.join(format!("{variant}.hdf5"));
    let o = Command::new(py)
        .arg(repo_root().join("python/tests/make_robomimic.py"))
        .arg(&out)
        .args(["--variant", variant])
        .output()
        .expect("run make_robomimic.py");
    assert!(
        o.status.success(),
        "make_robomimic.py: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    out
}

fn import(file: &Path, out: &Path, extra: &[&str]) -> Output {
    let mut args = vec![
        "import",
        "robomimic",
        file.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    heetr(&args)
}

/// The generator's formulas (python/tests/make_robomimic.py).
fn pixel(cam: usize, d: usize, t: usize, y: usize, x: usize, c: usize) -> u8 {
    ((cam * 50 + d * 7 + t * 3 + y * 5 + x * 11 + c * 17) % 256) as u8
}
fn frame(cam: usize, d: usize, t: usize) -> Vec<u8> {
    let mut v = Vec::with_capacity(8 * 8 * 3);
    for y in 0..8 {
        for x in 0..8 {
            for c in 0..3 {
                v.push(pixel(cam, d, t, y, x, c));
            }
        }
    }
    v
}
fn proprio(d: usize, t: usize, j: usize) -> f32 {
    (1000.0 + d as f64 * 100.0 + t as f64 + j as f64 / 8.0) as f32
}
fn action(d: usize, t: usize, j: usize) -> f32 {
    (((d * 8 + t * 2 + j) % 256) as f64 / 256.0 - 0.5) as f32
}

const ROBOSUITE_PROPRIO: [&str; 9] = [
    "eef_x",
    "eef_y",
    "eef_z",
    "eef_qx",
    "eef_qy",
    "eef_qz",
    "eef_qw",
    "gripper_q0",
    "gripper_q1",
];

#[test]
fn imports_demos_in_integer_order_bit_for_bit_and_resumes() {
    let Some(py) = venv_python() else { return };
    let tmp = tempfile::tempdir().unwrap();
    let file = make(&py, tmp.path(), "good");
    let out = tmp.path().join("lift");
    let stdout = ok(&import(&file, &out, &[]));
    assert!(stdout.contains("3 episodes (0 already there)"), "{stdout}");
    assert!(
        stdout.contains("dropped: states, rewards, dones"),
        "{stdout}"
    );
    assert!(
        out.join("manifest.json").is_file(),
        "import indexes the dataset"
    );
    ok(&heetr_env(
        &["data", "validate", out.to_str().unwrap()],
        &[],
    ));

    // integer order: demo_2 before demo_10, in the dataset's (file name) order
    let ds = Dataset::open(&out).unwrap();
    let order: Vec<&str> = ds
        .episodes()
        .iter()
        .map(|e| e.meta.info.extra["source_demo"].as_str())
        .collect();
    assert_eq!(order, ["demo_0", "demo_2", "demo_10"]);

    let steps = [5usize, 7, 8];
    // (success, first_success_step, goal = the next_obs frame after the first success transition)
    let outcome = [
        (true, None, Some(5)),
        (true, Some(5), Some(5)),
        (false, None, None),
    ];
    for (i, (d, path)) in [0usize, 2, 10].into_iter().zip(episodes(&out)).enumerate() {
        let r = EpisodeReader::open(&path).unwrap();
        let m = r.meta();
        assert!(m.has.video && m.has.proprio && m.has.action, "{:?}", m.has);
        assert_eq!(m.num_steps as usize, steps[i]);
        assert_eq!(
            (m.success, m.first_success_step),
            (outcome[i].0, outcome[i].1)
        );
        let info = &m.info;
        assert_eq!(
            (info.source.as_str(), info.task.as_str(), info.control_hz),
            ("robomimic", "Lift", 20.0)
        );
        assert_eq!(
            info.extra["source_file"],
            file.canonicalize().unwrap().display().to_string()
        );
        assert_eq!(info.extra["source_demo"], format!("demo_{d}"));
        let cams: Vec<(&str, CameraRole, u32)> = info
            .cameras
            .iter()
            .map(|c| (c.name.as_str(), c.role, c.height))
            .collect();
        assert_eq!(
            cams,
            [
                ("agentview", CameraRole::Primary, 8),
                ("robot0_eye_in_hand", CameraRole::Wrist, 8)
            ]
        );
        assert_eq!(info.proprio.as_ref().unwrap().names, ROBOSUITE_PROPRIO);
        assert_eq!(info.action.as_ref().unwrap().dim(), 7);
        assert_eq!(info.versions["robosuite"], "1.4.1");

        let data = r.decode().unwrap();
        for t in 0..steps[i] {
            for cam in 0..2 {
                assert!(
                    data.frame(cam, t) == frame(cam, d, t).as_slice(),
                    "demo_{d} camera {cam} step {t}: pixels differ (flipped?)"
                );
            }
            for j in 0..9 {
                let got = data.proprio.as_ref().unwrap()[t * 9 + j];
                assert_eq!(
                    got.to_bits(),
                    proprio(d, t, j).to_bits(),
                    "demo_{d} t {t} j {j}"
                );
            }
            for j in 0..7 {
                let got = data.action.as_ref().unwrap()[t * 7 + j];
                assert_eq!(
                    got.to_bits(),
                    action(d, t, j).to_bits(),
                    "demo_{d} t {t} j {j}"
                );
            }
        }
        for cam in 0..2 {
            let want = outcome[i].2.map(|t| frame(cam, d, t));
            assert_eq!(data.goals[cam], want, "demo_{d} goal of camera {cam}");
        }
    }

    // a rerun writes nothing; an interrupted run's temp file is cleaned up
    let before: Vec<_> = episodes(&out)
        .iter()
        .map(|p| std::fs::read(p).unwrap())
        .collect();
    std::fs::remove_file(&episodes(&out)[1]).unwrap();
    std::fs::write(out.join(".Lift_demo_00002.mcap.999999.tmp"), b"half").unwrap();
    let stdout = ok(&import(&file, &out, &[]));
    assert!(stdout.contains("3 episodes (2 already there)"), "{stdout}");
    assert!(!out.join(".Lift_demo_00002.mcap.999999.tmp").exists());
    let stdout = ok(&import(&file, &out, &[]));
    assert!(
        stdout.contains("3 episodes (3 already there)") && stdout.contains("wrote 0 steps"),
        "{stdout}"
    );
    let after: Vec<_> = episodes(&out)
        .iter()
        .map(|p| std::fs::read(p).unwrap())
        .collect();
    assert_eq!(before, after, "the import is deterministic");

    // other settings into the same directory: refused, then --overwrite rewrites
    fails(
        &import(&file, &out, &["--cameras", "robot0_eye_in_hand"]),
        &["other settings (cameras differ)", "--overwrite"],
    );
    ok(&import(
        &file,
        &out,
        &["--cameras", "robot0_eye_in_hand", "--overwrite"],
    ));
    for p in episodes(&out) {
        let m = EpisodeReader::open(&p).unwrap().meta().clone();
        assert_eq!(m.info.cameras.len(), 1);
        assert_eq!(m.info.cameras[0].name, "robot0_eye_in_hand");
    }

    // a directory with episodes of another source is refused
    let other = tmp.path().join("mixed");
    std::fs::create_dir_all(&other).unwrap();
    let info = heetr_data::fixtures::info(
        "x",
        "door-lock-v3",
        vec![heetr_data::fixtures::camera("corner", 8, 8)],
        4,
        4,
    );
    heetr_data::fixtures::write_episode(&other.join("x.mcap"), info, 3, 1, None).unwrap();
    fails(
        &import(&file, &other, &[]),
        &[
            "1 episode file(s) that are not from",
            "x.mcap (source synthetic)",
            "new --out",
        ],
    );
    assert_eq!(episodes(&other).len(), 1);
}

#[test]
fn filter_key_max_demos_cameras_and_absent_proprio() {
    let Some(py) = venv_python() else { return };
    let tmp = tempfile::tempdir().unwrap();
    let file = make(&py, tmp.path(), "good");
    let demos = |dir: &Path| -> Vec<String> {
        Dataset::open(dir)
            .unwrap()
            .episodes()
            .iter()
            .map(|e| e.meta.info.extra["source_demo"].clone())
            .collect()
    };
    // /mask/train lists demo_10 before demo_0, as bytes
    let train = tmp.path().join("train");
    ok(&import(&file, &train, &["--filter-key", "train"]));
    assert_eq!(demos(&train), ["demo_0", "demo_10"]);
    let ds = Dataset::open(&train).unwrap();
    assert!(ds
        .episodes()
        .iter()
        .all(|e| e.meta.info.extra["filter_keys"] == "train"));

    let two = tmp.path().join("two");
    ok(&import(
        &file,
        &two,
        &[
            "--max-demos",
            "2",
            "--cameras",
            "agentview",
            "--task",
            "MyLift",
        ],
    ));
    assert_eq!(demos(&two), ["demo_0", "demo_2"]);
    let m = Dataset::open(&two).unwrap().episodes()[0].meta.clone();
    assert_eq!(m.info.task, "MyLift");
    assert_eq!(m.info.cameras.len(), 1);
    assert!(episodes(&two)[0].ends_with("MyLift_demo_00000.mcap"));

    fails(
        &import(
            &file,
            &tmp.path().join("x"),
            &["--cameras", "agentview,frontview"],
        ),
        &[
            "has no camera 'frontview'",
            "cameras in this file: agentview, robot0_eye_in_hand",
        ],
    );
    fails(
        &import(
            &file,
            &tmp.path().join("x"),
            &["--filter-key", "20_percent"],
        ),
        &["/mask/20_percent does not exist", "train, valid"],
    );
    assert!(episodes(&tmp.path().join("x")).is_empty());

    // a missing proprio key makes proprio absent (flag false, no channel), not an error
    let nog = make(&py, tmp.path(), "no_gripper");
    let out = tmp.path().join("nog");
    ok(&import(&nog, &out, &[]));
    for p in episodes(&out) {
        let r = EpisodeReader::open(&p).unwrap();
        let m = r.meta();
        assert!(m.has.video && !m.has.proprio && m.has.action, "{:?}", m.has);
        assert_eq!(m.info.extra["proprio_missing"], "robot0_gripper_qpos");
        assert!(r.decode().unwrap().proprio.is_none());
    }
}

#[test]
fn bad_input_is_a_clear_error() {
    let Some(py) = venv_python() else { return };
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");

    fails(
        &import(&tmp.path().join("nope.hdf5"), &out, &[]),
        &["nope.hdf5: no such file", "robomimic .hdf5"],
    );
    let text = tmp.path().join("notes.hdf5");
    std::fs::write(&text, "not hdf5").unwrap();
    fails(
        &import(&text, &out, &[]),
        &["notes.hdf5", "not an HDF5 file"],
    );

    let cases: [(&str, &[&str]); 7] = [
        ("no_data", &["no /data group", "not robomimic's layout"]),
        ("no_demos", &["/data has no demo_<i> groups", "not robomimic's layout"]),
        (
            "no_obs",
            &[
                "/data/demo_0 has no obs/ group (states and actions only)",
                "convert_robosuite.py",
                "dataset_states_to_obs.py",
                "--camera_names agentview robot0_eye_in_hand",
            ],
        ),
        (
            "image_dtype",
            &[
                "/data/demo_0/obs/agentview_image is float32",
                "uint8 (N, H, W, 3)",
            ],
        ),
        (
            "image_shape",
            &["/data/demo_0/obs/agentview_image is uint8 with shape (5, 8, 8)"],
        ),
        (
            "actions_rank",
            &["/data/demo_0/actions has shape (5,) (rank 1)", "(N, A)"],
        ),
        (
            "nan_actions",
            &["/data/demo_2/actions has 1 non-finite value(s), the first at step 3 dimension 4 (nan)"],
        ),
    ];
    for (variant, needles) in cases {
        let file = make(&py, tmp.path(), variant);
        let o = import(&file, &out, &[]);
        fails(&o, needles);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert!(stderr.contains(&format!("{variant}.hdf5")), "{stderr}");
        assert!(episodes(&out).is_empty(), "{variant}: nothing is written");
    }

    // h5py missing from the interpreter: a module that fails to import shadows the real one
    let fake = tmp.path().join("fake");
    std::fs::create_dir_all(&fake).unwrap();
    std::fs::write(
        fake.join("h5py.py"),
        "raise ImportError(\"No module named 'h5py'\")\n",
    )
    .unwrap();
    let good = make(&py, tmp.path(), "good");
    let o = heetr_env(
        &[
            "import",
            "robomimic",
            good.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
        &[("PYTHONPATH", fake.to_str().unwrap())],
    );
    fails(
        &o,
        &["h5py is not installed in", "-m pip install h5py==3.16.0"],
    );
    assert!(episodes(&out).is_empty());
}
