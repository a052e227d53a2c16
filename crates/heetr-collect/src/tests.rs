//! Unit tests of the collection logic that needs no env server: the checks on a command, the
//! plan's file names and expected metadata, and what a rerun finds on disk (resume).

use std::path::{Path, PathBuf};

use heetr_data::{EpisodeWriter, Modality, Step};
use heetr_env::Split;

use crate::episode::{episode_file, expected_info, failed_marker};
use crate::error::CollectError;
use crate::output::{dataset_name, remove_stale_temps, trimmed};
use crate::plan::{check_tasks, Plan};
use crate::resume::{differing_settings, existing_result, marker_key, write_marker, Known};
use crate::seed::episode_seed;
use crate::settings::{settings, CollectSpec, Preset, Settings};
use crate::suite::Suite;

fn spec(suite: Suite, out: &Path) -> CollectSpec {
    CollectSpec {
        suite,
        tasks: vec!["door-lock".into()],
        benchmark: None,
        exclude: Vec::new(),
        preset: None,
        episodes: 2,
        modalities: vec![Modality::Video, Modality::Proprio, Modality::Action],
        noise: 0.1,
        cameras: vec![suite.default_camera().into()],
        resolution: 4,
        seed: 7,
        workers: 1,
        out: out.to_path_buf(),
        only_successful: false,
        success_hold: 1,
        max_steps: 10,
        split: Split::Train,
        mesh_detail: 1.0,
        python: None,
    }
}

fn video_plan(dir: &Path) -> Plan {
    Plan {
        dir: dir.to_path_buf(),
        name: "md".into(),
        tasks: vec!["door-lock-v3".into()],
        episodes: 2,
        modalities: vec![Modality::Video],
    }
}

fn input_error(e: CollectError) -> String {
    match e {
        CollectError::Input(msg) => msg,
        other => panic!("expected an input error, got {other}"),
    }
}

#[test]
fn settings_reject_out_of_range_flags_naming_them() {
    let tmp = tempfile::tempdir().unwrap();
    let ok = spec(Suite::Metaworld, tmp.path());
    let s = settings(&ok).unwrap();
    assert_eq!((s.resolution, s.seed, s.max_steps), (4, 7, 10));
    assert!(!s.only_successful);

    type Change = fn(&mut CollectSpec);
    let cases: [(&str, Change); 6] = [
        ("--max-steps 0 is out of range", |c| c.max_steps = 0),
        (
            "--max-steps 501 is out of range: Meta-World episodes have 1..=500 steps",
            |c| c.max_steps = 501,
        ),
        ("--resolution 481 is out of range 1..=480", |c| {
            c.resolution = 481
        }),
        ("--noise -1 must be a non-negative number", |c| {
            c.noise = -1.0
        }),
        ("--workers must be at least 1", |c| c.workers = 0),
        (
            "--camera is empty; name at least one camera, e.g. corner",
            |c| c.cameras = vec![" ".into(), "".into()],
        ),
    ];
    for (want, change) in cases {
        let mut c = ok.clone();
        change(&mut c);
        let msg = input_error(settings(&c).unwrap_err());
        assert!(msg.contains(want), "{msg:?} lacks {want:?}");
    }
    // robosuite allows long episodes; the preset implies successes only
    let mut rs = spec(Suite::Robosuite, tmp.path());
    rs.max_steps = 700;
    assert_eq!(settings(&rs).unwrap().max_steps, 700);
    let mut preset = ok.clone();
    preset.preset = Some(Preset::Figure2);
    assert!(settings(&preset).unwrap().only_successful);
}

#[test]
fn check_tasks_wants_tasks_and_episodes() {
    let tmp = tempfile::tempdir().unwrap();
    let mut c = spec(Suite::Metaworld, tmp.path());
    check_tasks(&c).unwrap();
    c.episodes = 0;
    assert_eq!(
        input_error(check_tasks(&c).unwrap_err()),
        "--episodes must be at least 1"
    );
    c.preset = Some(Preset::Figure2); // the preset sets its own episode counts
    check_tasks(&c).unwrap();
    c.preset = None;
    c.episodes = 1;
    c.tasks.clear();
    assert!(input_error(check_tasks(&c).unwrap_err()).starts_with("name the tasks: --tasks"));
    c.benchmark = Some("ml45-train".into());
    check_tasks(&c).unwrap();
    let mut r = spec(Suite::Robosuite, tmp.path());
    r.tasks.clear();
    assert!(input_error(check_tasks(&r).unwrap_err()).contains("--benchmark paper"));
}

#[test]
fn episode_files_markers_and_expected_metadata() {
    let tmp = tempfile::tempdir().unwrap();
    let plan = video_plan(tmp.path());
    assert_eq!(
        episode_file(&plan, "door-lock-v3", Split::Train, 3),
        tmp.path().join("door-lock-v3_train_00003.mcap")
    );
    assert_eq!(
        failed_marker(&plan, "door-lock-v3", Split::Test, 12),
        tmp.path().join(".collect/door-lock-v3_test_00012.failed")
    );

    let s = settings(&spec(Suite::Metaworld, tmp.path())).unwrap();
    let info = expected_info(&plan, &s, None, "door-lock-v3", 3);
    assert_eq!(info.episode_id, "door-lock-v3_train_00003");
    assert_eq!(
        (info.dataset.as_str(), info.source.as_str()),
        ("md", "metaworld")
    );
    assert_eq!(info.variation, Some(3));
    assert_eq!(info.seed, episode_seed(7, "door-lock-v3", 3));
    // video only: one camera at the resolution, no proprio or action
    assert_eq!(info.cameras.len(), 1);
    assert_eq!(
        (info.cameras[0].name.as_str(), info.cameras[0].height),
        ("corner", 4)
    );
    assert!(info.proprio.is_none() && info.action.is_none());
    for (k, v) in [
        ("split", "train"),
        ("variation_index", "3"),
        ("collect_seed", "7"),
        ("max_steps", "10"),
        ("only_successful", "false"),
    ] {
        assert_eq!(info.extra.get(k).map(String::as_str), Some(v), "extra.{k}");
    }
    // MS: the suite's names stand in until the server reports its own
    let mut ms = plan.clone();
    ms.modalities = vec![Modality::Video, Modality::Proprio, Modality::Action];
    let info = expected_info(&ms, &s, None, "door-lock-v3", 3);
    assert_eq!(
        info.proprio.unwrap().dim(),
        Suite::Metaworld.proprio_names().len()
    );
    assert_eq!(
        info.action.unwrap().dim(),
        Suite::Metaworld.action_names().len()
    );
}

#[test]
fn differing_settings_names_the_fields() {
    let tmp = tempfile::tempdir().unwrap();
    let plan = video_plan(tmp.path());
    let s = settings(&spec(Suite::Metaworld, tmp.path())).unwrap();
    let a = expected_info(&plan, &s, None, "door-lock-v3", 3);
    assert_eq!(differing_settings(&a, &a.clone()), Ok(()));
    let mut b = a.clone();
    b.task = "door-unlock-v3".into();
    b.seed += 1;
    assert_eq!(differing_settings(&a, &b), Err("task, seed".into()));
    let mut c = a.clone();
    c.control_hz = 1.0;
    assert_eq!(
        differing_settings(&a, &c),
        Err("episode_id/variation/control_hz".into())
    );
}

/// Writes the episode `plan` expects for (`task`, `attempt`) under `s`: two 4x4 video frames.
fn write_episode(plan: &Plan, s: &Settings, task: &str, attempt: u64, success: bool) -> PathBuf {
    let path = episode_file(plan, task, s.split, attempt);
    let mut info = expected_info(plan, s, None, task, attempt);
    // outputs a rerun ignores
    info.versions.insert("metaworld".into(), "3.1.1".into());
    info.extra.insert("rand_vec".into(), "[0.1, 0.2]".into());
    let mut w = EpisodeWriter::create(&path, info).unwrap();
    let frame = [7u8; 4 * 4 * 3];
    for _ in 0..2 {
        w.push(Step {
            images: &[&frame],
            proprio: None,
            action: None,
        })
        .unwrap();
    }
    w.finish(success, success.then_some(1)).unwrap();
    path
}

#[test]
fn a_rerun_reuses_matching_episodes_and_refuses_other_settings() {
    let tmp = tempfile::tempdir().unwrap();
    let plan = video_plan(tmp.path());
    let c = spec(Suite::Metaworld, tmp.path());
    let s = settings(&c).unwrap();
    let task = "door-lock-v3";
    // nothing on disk: collect it
    assert!(existing_result(&plan, &s, task, 0).unwrap().is_none());
    // a finished episode with the same settings is reused (versions, rand_vec are outputs)
    let path = write_episode(&plan, &s, task, 0, true);
    let size = std::fs::metadata(&path).unwrap().len();
    assert_eq!(
        existing_result(&plan, &s, task, 0).unwrap(),
        Some((Known::Success, 2, size))
    );
    // another --seed: an error naming what differs, not a silent mix
    let mut other = c.clone();
    other.seed = 8;
    let other = settings(&other).unwrap();
    match existing_result(&plan, &other, task, 0).unwrap_err() {
        CollectError::DifferentSettings { path: p, fields } => {
            assert_eq!(p, path);
            assert_eq!(fields, "seed, extra.collect_seed");
        }
        e => panic!("expected DifferentSettings, got {e}"),
    }
    // simplified meshes render other frames: not mixed with the full-mesh episode either
    let mut low = c.clone();
    low.mesh_detail = 0.1;
    let low = settings(&low).unwrap();
    assert_eq!(low.make_options()["mesh_detail"], 0.1);
    assert!(s.make_options().is_empty(), "full meshes send no option");
    match existing_result(&plan, &low, task, 0).unwrap_err() {
        CollectError::DifferentSettings { fields, .. } => assert_eq!(fields, "extra.mesh_detail"),
        e => panic!("expected DifferentSettings, got {e}"),
    }
    // a file that is not an episode is collected again
    std::fs::write(episode_file(&plan, task, s.split, 1), b"not mcap").unwrap();
    assert!(existing_result(&plan, &s, task, 1).unwrap().is_none());
    // a failed episode is known as one...
    let failed = write_episode(&plan, &s, task, 2, false);
    let size = std::fs::metadata(&failed).unwrap().len();
    assert_eq!(
        existing_result(&plan, &s, task, 2).unwrap(),
        Some((Known::Failure, 2, size))
    );
    // ...and under --only-successful it is an error, not a kept episode
    let mut only = c.clone();
    only.only_successful = true;
    let only = settings(&only).unwrap();
    write_episode(&plan, &only, task, 3, false);
    assert!(matches!(
        existing_result(&plan, &only, task, 3).unwrap_err(),
        CollectError::FailedEpisode { .. }
    ));
}

#[test]
fn failure_markers_count_only_for_the_same_settings() {
    let tmp = tempfile::tempdir().unwrap();
    let plan = video_plan(tmp.path());
    let mut c = spec(Suite::Metaworld, tmp.path());
    c.only_successful = true;
    let s = settings(&c).unwrap();
    let task = "door-lock-v3";
    let marker = failed_marker(&plan, task, s.split, 4);
    write_marker(&marker, &marker_key(&plan, &s, task, 4)).unwrap();
    assert_eq!(
        existing_result(&plan, &s, task, 4).unwrap(),
        Some((Known::Failure, 0, 0))
    );
    // another noise level: that attempt was never tried with these settings
    c.noise = 0.2;
    let noisier = settings(&c).unwrap();
    assert_ne!(
        marker_key(&plan, &noisier, task, 4),
        marker_key(&plan, &s, task, 4)
    );
    assert!(existing_result(&plan, &noisier, task, 4).unwrap().is_none());
    // without --only-successful markers are not consulted
    c.noise = 0.1;
    c.only_successful = false;
    let all = settings(&c).unwrap();
    assert!(existing_result(&plan, &all, task, 4).unwrap().is_none());
}

#[test]
fn output_directory_helpers() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("door lock+v3");
    std::fs::create_dir(&dir).unwrap();
    assert_eq!(dataset_name(&dir), "door_lock_v3");
    assert_eq!(
        trimmed(&[" a".into(), "".into(), "b ".into(), " ".into()]),
        vec!["a".to_string(), "b".to_string()]
    );
    // an interrupted writer's temp file goes, other files stay
    let ep = dir.join("x_train_00000.mcap");
    let stale = dir.join(".x_train_00000.mcap.123.tmp");
    let other = dir.join(".y_train_00000.mcap.123.tmp");
    std::fs::write(&stale, b"").unwrap();
    std::fs::write(&other, b"").unwrap();
    remove_stale_temps(&ep);
    assert!(!stale.exists() && other.exists());
}
