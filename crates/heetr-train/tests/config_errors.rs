//! Every config error the issue lists fails up front, naming the dataset and the field.

mod common;

use common::*;
use heetr_train::synthetic::{write_dataset, SyntheticSpec};
use heetr_train::{Mode, Run};

fn err(f: &Fixture, text: &str, sets: &[&str]) -> String {
    let cfg = f.config("c.toml", text);
    match Run::prepare(&request(Mode::Pretrain, Some(cfg), f.path("run"), sets)) {
        Ok(_) => panic!("config was accepted"),
        Err(e) => e.to_string(),
    }
}

fn has(e: &str, parts: &[&str]) {
    for p in parts {
        assert!(e.contains(p), "`{p}` not in: {e}");
    }
    assert!(!e.contains('\n'), "one line: {e}");
}

#[test]
fn probabilities_must_sum_to_one() {
    let f = Fixture::new();
    let e = err(&f, &f.tiny(), &["datasets.0.probability=0.5"]);
    has(
        &e,
        &[
            "sum to 1",
            "datasets[0] \"md\" = 0.5",
            "datasets[1] \"ms\" = 0.7",
        ],
    );
}

#[test]
fn action_loss_on_a_video_only_dataset() {
    let f = Fixture::new();
    let e = err(&f, &f.tiny(), &["datasets.0.losses.action=1.0"]);
    has(&e, &["datasets[0] \"md\".losses.action", "video-only"]);
}

#[test]
fn a_dataset_sharing_no_modality() {
    let f = Fixture::new();
    // Proprio + action, no camera: shares nothing with the video-only MD dataset.
    write_dataset(
        &f.path("blind"),
        &SyntheticSpec {
            episodes: 3,
            cameras: vec![],
            seed: 9,
            ..Default::default()
        },
    )
    .unwrap();
    let e = err(
        &f,
        &f.tiny(),
        &[
            &format!("datasets.1.path={}", toml_str(&f.path("blind"))),
            "datasets.1.losses={ action = 1.0 }",
        ],
    );
    has(&e, &["datasets[", "shares no modality", "assumption 2"]);
}

#[test]
fn a_camera_the_model_needs_is_missing() {
    let f = Fixture::new();
    let md2 = f.path("md2");
    write_dataset(
        &md2,
        &SyntheticSpec {
            episodes: 3,
            proprio_dim: 0,
            action_dim: 0,
            cameras: vec!["other".into()],
            seed: 3,
            ..Default::default()
        },
    )
    .unwrap();
    let e = err(
        &f,
        &f.tiny(),
        &[&format!("datasets.0.path={}", toml_str(&md2))],
    );
    has(&e, &["datasets[0] \"md\".path", "camera `corner`"]);
}

fn toml_str(p: &std::path::Path) -> String {
    format!("\"{}\"", p.display())
}

#[test]
fn no_ms_dataset_with_an_action_loss() {
    let f = Fixture::new();
    let e = err(
        &f,
        &f.tiny(),
        &["datasets.1.losses={ video = { weight = 1.0 } }"],
    );
    has(&e, &["assumption 3", "action loss"]);
}

#[test]
fn paths_that_do_not_exist() {
    let f = Fixture::new();
    let e = err(&f, &f.tiny(), &["datasets.1.path=\"nowhere/ms\""]);
    has(
        &e,
        &["datasets[1] \"ms\".path", "nowhere/ms does not exist"],
    );
}

#[test]
fn window_longer_than_every_episode() {
    let f = Fixture::new();
    let e = err(&f, &f.tiny(), &["model.window=50"]);
    has(
        &e,
        &[
            "datasets[0] \"md\"",
            "model.window",
            "longer than every episode",
            "steps); lower model.window",
        ],
    );
}

#[test]
fn unknown_keys_and_bad_values() {
    let f = Fixture::new();
    let e = err(&f, &f.tiny(), &["train.stepz=3"]);
    has(&e, &["stepz"]);
    let e = err(&f, &f.tiny(), &["train.steps=-3"]);
    has(&e, &["steps"]);
    let e = err(&f, &f.tiny(), &["datasets.1.losses.video.k=6"]);
    has(
        &e,
        &["datasets[1] \"ms\".losses.video.k", "model.window = 6"],
    );
    let e = err(&f, &f.tiny(), &["freeze.transformer=\"half\""]);
    has(&e, &["all-but-last-N"]);
}

#[test]
fn shipped_configs_parse_and_pass_the_static_checks() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs");
    let mut n = 0;
    for sub in ["metaworld", "robosuite", "figure2", "test"] {
        for e in std::fs::read_dir(root.join(sub)).unwrap() {
            let p = e.unwrap().path();
            let c = heetr_train::config::load(&p, &[])
                .unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            let model = c.model.clone().unwrap_or_default();
            heetr_train::check::check_static(&c, &model)
                .unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            for d in &c.datasets {
                assert!(
                    d.path.is_relative(),
                    "{}: paths are relative to the current directory",
                    p.display()
                );
            }
            n += 1;
        }
    }
    assert_eq!(
        n, 18,
        "every shipped config is checked (11 metaworld, 3 robosuite, 3 figure2, 1 test)"
    );
}

#[test]
fn devices_that_are_unknown_or_not_built() {
    let f = Fixture::new();
    let e = err(&f, &f.tiny(), &["train.device=\"tpu\""]);
    has(&e, &["train.device", "unknown device `tpu`", "cuda:N"]);
    if !cfg!(feature = "cuda") {
        let e = err(&f, &f.tiny(), &["train.device=\"cuda:0\""]);
        has(&e, &["train.device", "--features cuda"]);
    }
}
