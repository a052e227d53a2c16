//! `heetr import rosbag` end to end: python/tests/make_rosbag.py writes ROS 2 bags with the MCAP
//! ROS 2 writer (real sensor_msgs / geometry_msgs definitions as ros2msg schemas; values that are
//! formulas of frame, message and index), the binary imports them, heetr-data reads the result
//! back, `heetr data validate` passes and a tiny config trains on it. Needs `<repo>/.venv` with
//! mcap-ros2-support (scripts/setup_python.sh); without it the tests print SKIPPED and pass,
//! except under CI, where a missing venv is a failure.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use common::{episodes, fails, heetr, heetr_in, ok, repo_root, stderr, venv_python_with};
use heetr_data::{CameraRole, EpisodeReader};

fn venv_python() -> Option<PathBuf> {
    venv_python_with("mcap_ros2")
}

/// Write a bag with make_rosbag.py (`variant` as its --variant) at `out`.
fn make(py: &Path, out: &Path, variant: &str) -> PathBuf {
    let o = Command::new(py)
        .arg(repo_root().join("python/tests/make_rosbag.py"))
        .arg(out)
        .args(["--variant", variant])
        .output()
        .expect("run make_rosbag.py");
    assert!(
        o.status.success(),
        "make_rosbag.py: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    out.to_path_buf()
}

const FULL: &str = r#"
task = "pick-cube"
policy = "human"

[[cameras]]
name = "front"
topic = "/cam/front/image_raw"

[[cameras]]
name = "wrist"
topic = "/cam/wrist/image_raw/compressed"
role = "wrist"

[proprio]
topic = "/joint_states"
joints = ["j0", "j1", "j2"]

[action]
topic = "/cmd_vel"
fields = ["linear", "angular.z"]
"#;

const CAMERA_ONLY: &str = r#"
task = "watch"
[[cameras]]
name = "front"
topic = "/cam/front/image_raw"
"#;

fn mapping(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

fn import(bags: &[&Path], map: &Path, out: &Path, extra: &[&str]) -> Output {
    let mut args: Vec<String> = vec!["import".into(), "rosbag".into()];
    args.extend(bags.iter().map(|b| b.display().to_string()));
    args.extend([
        "--mapping".into(),
        map.display().to_string(),
        "--out".into(),
        out.display().to_string(),
    ]);
    args.extend(extra.iter().map(|s| s.to_string()));
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    heetr(&args)
}

/// The generator's formulas (python/tests/make_rosbag.py).
const T0: u64 = 1_700_000_000_000_000_000;
const MS: u64 = 1_000_000;
fn frame(cam: usize, k: usize) -> Vec<u8> {
    let mut v = Vec::with_capacity(8 * 8 * 3);
    for y in 0..8 {
        for x in 0..8 {
            for c in 0..3 {
                v.push(((cam * 50 + k * 3 + y * 5 + x * 11 + c * 17) % 256) as u8);
            }
        }
    }
    v
}
/// Joint states start at 150 ms, every 20 ms: the latest at or before t.
fn proprio(t: u64) -> Vec<f32> {
    let m = ((t - T0 - 150 * MS) / (20 * MS)) as f64;
    (0..3)
        .map(|j| (10.0 * j as f64 + m / 64.0) as f32)
        .collect()
}
/// Twists every 50 ms from 0: a message at exactly the frame's time counts.
fn action(t: u64) -> Vec<f32> {
    let m = ((t - T0) / (50 * MS)) as f64;
    [m / 8.0, -m / 8.0, 0.5, m / 16.0]
        .iter()
        .map(|&x| x as f32)
        .collect()
}

#[test]
fn imports_a_bag_in_sync_bit_for_bit_and_resumes() {
    let Some(py) = venv_python() else { return };
    let tmp = tempfile::tempdir().unwrap();
    let bag = make(&py, &tmp.path().join("run1.mcap"), "good");
    let map = mapping(tmp.path(), "map.toml", FULL);
    let out = tmp.path().join("ds");
    let stdout = ok(&import(&[&bag], &map, &out, &["--size", "8x8"]));
    assert!(
        stdout.contains("1 episodes (0 of 1 episodes already there, 1 imported now"),
        "{stdout}"
    );
    assert!(stdout.contains("2 leading frame(s) dropped"), "{stdout}");
    assert!(
        stdout.contains("dropped: /chatter (std_msgs/msg/String)"),
        "{stdout}"
    );
    ok(&heetr(&["data", "validate", out.to_str().unwrap()]));

    let files = episodes(&out);
    assert_eq!(files.len(), 1);
    assert!(files[0].ends_with("run1_000.mcap"), "{files:?}");
    let r = EpisodeReader::open(&files[0]).unwrap();
    let m = r.meta();
    assert!(m.has.video && m.has.proprio && m.has.action, "{:?}", m.has);
    assert_eq!(m.num_steps, 18);
    let info = &m.info;
    assert_eq!(
        (info.source.as_str(), info.task.as_str(), info.control_hz),
        ("rosbag", "pick-cube", 10.0)
    );
    assert_eq!(info.policy.kind, "human");
    assert_eq!(
        info.extra["source_bag"],
        bag.canonicalize().unwrap().display().to_string()
    );
    assert_eq!(info.extra["dropped_leading_frames"], "2");
    assert_eq!(info.extra["start_ns"], (T0 + 200 * MS).to_string());
    assert_eq!(
        info.extra["topics"],
        "front=/cam/front/image_raw;wrist=/cam/wrist/image_raw/compressed;proprio=/joint_states;action=/cmd_vel[linear,angular.z]"
    );
    let cams: Vec<(&str, CameraRole, u32)> = info
        .cameras
        .iter()
        .map(|c| (c.name.as_str(), c.role, c.height))
        .collect();
    assert_eq!(
        cams,
        [
            ("front", CameraRole::Primary, 8),
            ("wrist", CameraRole::Wrist, 8)
        ]
    );
    assert_eq!(info.proprio.as_ref().unwrap().names, ["j0", "j1", "j2"]);
    assert_eq!(
        info.action.as_ref().unwrap().names,
        ["linear.x", "linear.y", "linear.z", "angular.z"]
    );

    let data = r.decode().unwrap();
    for s in 0..18 {
        let k = s + 2; // frames 0 and 1 came before the first joint state
        let t = T0 + k as u64 * 100 * MS;
        assert!(data.frame(0, s) == frame(0, k).as_slice(), "front step {s}");
        // the wrist frame k is 30 ms after front frame k: the latest at or before is k - 1
        assert!(
            data.frame(1, s) == frame(1, k - 1).as_slice(),
            "wrist step {s}"
        );
        assert_eq!(
            &data.proprio.as_ref().unwrap()[s * 3..s * 3 + 3],
            proprio(t).as_slice(),
            "step {s}"
        );
        assert_eq!(
            &data.action.as_ref().unwrap()[s * 4..s * 4 + 4],
            action(t).as_slice(),
            "step {s}"
        );
    }

    // a rerun writes nothing and leaves the bytes as they were; a deleted episode comes back
    let before = std::fs::read(&files[0]).unwrap();
    let stdout = ok(&import(&[&bag], &map, &out, &["--size", "8x8"]));
    assert!(
        stdout.contains("(1 of 1 episodes already there, 0 imported now"),
        "{stdout}"
    );
    std::fs::remove_file(&files[0]).unwrap();
    std::fs::write(out.join(".run1_000.mcap.999999.tmp"), b"half").unwrap();
    ok(&import(&[&bag], &map, &out, &["--size", "8x8"]));
    assert_eq!(
        std::fs::read(&files[0]).unwrap(),
        before,
        "the reimport differs"
    );
    assert!(!out.join(".run1_000.mcap.999999.tmp").exists());

    // other settings are refused unless --overwrite
    let o = import(&[&bag], &map, &out, &["--size", "4x4"]);
    fails(&o, &["run1_000.mcap", "--overwrite"]);
    ok(&import(
        &[&bag],
        &map,
        &out,
        &["--size", "4x4", "--overwrite"],
    ));
    assert_eq!(
        EpisodeReader::open(&files[0]).unwrap().meta().info.cameras[0].height,
        4
    );
}

#[test]
fn camera_only_is_video_only_and_a_gap_splits_episodes() {
    let Some(py) = venv_python() else { return };
    let tmp = tempfile::tempdir().unwrap();
    let bag = make(&py, &tmp.path().join("gap.mcap"), "gap");
    let dirbag = make(&py, &tmp.path().join("session"), "dir");
    let map = mapping(tmp.path(), "cam.toml", CAMERA_ONLY);
    let out = tmp.path().join("md");
    let stdout = ok(&import(
        &[&bag, &dirbag],
        &map,
        &out,
        &["--size", "8x8", "--split-gap", "1.5"],
    ));
    assert!(stdout.contains("3 episodes"), "{stdout}");
    ok(&heetr(&["data", "validate", out.to_str().unwrap()]));
    let names: Vec<String> = episodes(&out)
        .iter()
        .map(|p| p.file_name().unwrap().to_string_lossy().to_string())
        .collect();
    assert_eq!(names, ["gap_000.mcap", "gap_001.mcap", "session_000.mcap"]);
    for p in episodes(&out) {
        let r = EpisodeReader::open(&p).unwrap();
        let m = r.meta();
        assert!(
            m.has.video && !m.has.proprio && !m.has.action,
            "{:?}",
            m.has
        );
        assert_eq!(m.num_steps, 20, "{}", p.display());
        assert_eq!(m.info.extra["dropped_leading_frames"], "0");
        assert_eq!(m.info.extra["split_gap"], "1.5");
    }
    let second = EpisodeReader::open(out.join("gap_001.mcap")).unwrap();
    assert!(second.decode().unwrap().frame(0, 0) == frame(0, 20).as_slice());
    let session = EpisodeReader::open(out.join("session_000.mcap")).unwrap();
    assert_eq!(
        session.meta().info.extra["source_files"].split(',').count(),
        2
    );
    // the last frame comes from the directory's second file
    assert!(session.decode().unwrap().frame(0, 19) == frame(0, 19).as_slice());
}

/// Every bad input: exit 2, one line naming the file and the fix, nothing written.
#[test]
fn bad_input_is_one_line_and_writes_nothing() {
    let Some(py) = venv_python() else { return };
    let tmp = tempfile::tempdir().unwrap();
    let good = make(&py, &tmp.path().join("good.mcap"), "good");
    let cut = make(&py, &tmp.path().join("cut.mcap"), "truncated");
    let no_topic = mapping(
        tmp.path(),
        "no_topic.toml",
        &FULL.replace("/cmd_vel", "/cmd_vel_out"),
    );
    let no_field = mapping(
        tmp.path(),
        "no_field.toml",
        &FULL.replace("\"angular.z\"", "\"angular.w\""),
    );
    let full = mapping(tmp.path(), "full.toml", FULL);
    let unknown_key = mapping(
        tmp.path(),
        "typo.toml",
        &FULL.replace("joints =", "joint ="),
    );
    let good_s = good.canonicalize().unwrap().display().to_string();
    let cut_s = cut.canonicalize().unwrap().display().to_string();
    let cases: Vec<(&Path, &Path, Vec<String>)> = vec![
        (
            &good,
            &no_topic,
            vec![
                good_s.clone(),
                "no topic /cmd_vel_out".into(),
                "/cmd_vel (geometry_msgs/msg/Twist)".into(),
                "fix the topic in the mapping".into(),
            ],
        ),
        (
            &good,
            &no_field,
            vec![
                good_s.clone(),
                "has no field 'angular.w'".into(),
                "x, y, z".into(),
            ],
        ),
        (
            &cut,
            &full,
            vec![
                cut_s.clone(),
                "truncated MCAP file".into(),
                "mcap recover".into(),
            ],
        ),
        (
            &good,
            &unknown_key,
            vec!["typo.toml".into(), "joint".into()],
        ),
    ];
    for (bag, map, needles) in cases {
        let out = tmp.path().join("out");
        let o = import(&[bag], map, &out, &[]);
        let needles: Vec<&str> = needles.iter().map(String::as_str).collect();
        fails(&o, &needles);
        let e = stderr(&o);
        assert_eq!(e.trim_end().lines().count(), 1, "not one line: {e}");
        assert!(
            episodes(&out).is_empty(),
            "{} wrote episodes",
            map.display()
        );
        if out.exists() {
            let hidden: Vec<_> = std::fs::read_dir(&out).unwrap().flatten().collect();
            assert!(hidden
                .iter()
                .all(|e| !e.file_name().to_string_lossy().ends_with(".tmp")));
        }
    }

    // episodes already written stay valid when a later bag is bad; the fixed rerun resumes
    let out = tmp.path().join("grow");
    ok(&import(&[&good], &full, &out, &["--size", "8x8"]));
    let before = std::fs::read(out.join("good_000.mcap")).unwrap();
    let o = import(&[&good, &cut], &full, &out, &["--size", "8x8"]);
    fails(&o, &[cut_s.as_str(), "mcap recover"]);
    assert_eq!(episodes(&out).len(), 1);
    ok(&heetr(&["data", "validate", out.to_str().unwrap()]));
    make(&py, &cut, "good"); // the fix: a whole recording
    let stdout = ok(&import(&[&good, &cut], &full, &out, &["--size", "8x8"]));
    assert!(
        stdout.contains("2 episodes (1 of 2 episodes already there, 1 imported now"),
        "{stdout}"
    );
    assert_eq!(std::fs::read(out.join("good_000.mcap")).unwrap(), before);

    // another kind of import in --out is refused
    let o = import(
        &[&good],
        &full,
        &repo_root().join("data/fixtures/metaworld/door-lock"),
        &[],
    );
    fails(&o, &["not from ROS 2 bags", "use a new --out"]);
}

/// import -> validate -> a few training steps with a tiny config on the imported episodes.
#[test]
fn an_imported_bag_trains() {
    let Some(py) = venv_python() else { return };
    let tmp = tempfile::tempdir().unwrap();
    let bag = make(&py, &tmp.path().join("demo.mcap"), "good");
    let map = mapping(tmp.path(), "map.toml", FULL);
    let out = tmp.path().join("data/bags");
    ok(&import(&[&bag], &map, &out, &[]));
    ok(&heetr(&["data", "validate", out.to_str().unwrap()]));
    let cfg = tmp.path().join("tiny.toml");
    std::fs::write(
        &cfg,
        r#"
[model]
cameras = ["front", "wrist"]
image_size = 84
crop_size = 76
encoder = "small"
norm = "group"
keypoints = 8
feature_dim = 16
proprio_dim = 3
action_dim = 4
window = 4
width = 32
heads = 2
layers = 1

[[datasets]]
name = "bags"
path = "data/bags"
losses = { action = 1.0 }

[train]
steps = 3
batch_size = 2
warmup_steps = 1
checkpoint_every = 3
validate_every = 3
validation_batches = 1
health_every = 3
health_windows = 2
loader_threads = 1
"#,
    )
    .unwrap();
    let o = heetr_in(
        tmp.path(),
        &[
            "pretrain",
            "--config",
            cfg.to_str().unwrap(),
            "--out",
            "runs/bag",
        ],
    );
    ok(&o);
    assert!(tmp.path().join("runs/bag").is_dir());
}
