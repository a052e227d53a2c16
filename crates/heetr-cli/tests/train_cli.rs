//! `heetr pretrain` / `heetr finetune` end to end with the shipped tiny configs, on stand-in
//! data of the shapes `heetr collect` writes.

mod common;

use std::path::Path;
use std::process::Command;

use common::{heetr_cmd, heetr_in, repo_root, stderr};
use heetr_train::synthetic::{write_dataset, SyntheticSpec};

fn metaworld_standin(root: &Path) {
    let names = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
    let base = SyntheticSpec {
        episodes: 8,
        min_steps: 12,
        max_steps: 20,
        image: 84,
        proprio_dim: 8,
        action_dim: 4,
        ..Default::default()
    };
    for (name, spec) in [
        (
            "md-pretrain",
            SyntheticSpec {
                proprio_dim: 0,
                action_dim: 0,
                seed: 1,
                ..base.clone()
            },
        ),
        (
            "ms-pretrain",
            SyntheticSpec {
                seed: 2,
                ..base.clone()
            },
        ),
        (
            "target",
            SyntheticSpec {
                tasks: names(&["door-lock-v3", "box-close-v3"]),
                seed: 3,
                ..base
            },
        ),
    ] {
        write_dataset(&root.join("data/metaworld").join(name), &spec).unwrap();
    }
}

/// Stand-in data with a 2-step tiny pretraining of it in `runs/p`.
fn pretrained_standin() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    metaworld_standin(dir.path());
    let pre = repo_root().join("configs/metaworld/pretrain-heetr-tiny.toml");
    let o = heetr_in(
        dir.path(),
        &[
            "pretrain",
            "--config",
            pre.to_str().unwrap(),
            "--set",
            "train.steps=2",
            "--out",
            "runs/p",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    dir
}

#[test]
fn a_bad_config_value_is_one_line_and_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    metaworld_standin(dir.path());
    let cfg = repo_root().join("configs/metaworld/pretrain-heetr-tiny.toml");
    let cfg = cfg.to_str().unwrap();
    for (set, want) in [
        ("datasets.0.probability=0.9", "sum to 1"),
        ("train.stepz=3", "stepz"),
        ("datasets.0.losses.action=1.0", "video-only"),
    ] {
        let o = heetr_in(dir.path(), &["pretrain", "--config", cfg, "--set", set]);
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{set}: {e}");
        assert_eq!(e.trim_end().lines().count(), 1, "{set}: not one line: {e}");
        assert!(e.starts_with("error: ") && e.contains(want), "{set}: {e}");
        assert!(!e.contains("panicked"), "{e}");
    }
    let o = heetr_in(dir.path(), &["finetune", "--config", cfg]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("--init"), "{}", stderr(&o));
}

#[test]
fn tiny_pretrain_then_finetune_then_resume() {
    let dir = tempfile::tempdir().unwrap();
    metaworld_standin(dir.path());
    let cfgs = repo_root().join("configs/metaworld");
    let pre = cfgs.join("pretrain-heetr-tiny.toml");
    let o = heetr_in(
        dir.path(),
        &[
            "pretrain",
            "--config",
            pre.to_str().unwrap(),
            "--set",
            "train.steps=6",
            "--set",
            "train.checkpoint_every=3",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let run = dir.path().join("runs/pretrain-heetr-tiny");
    assert!(run.join("loss.png").is_file() && run.join("checkpoints/step-000006").is_dir());
    // --resume on a finished run needs no other flag and does no more steps.
    let o = heetr_in(
        dir.path(),
        &["pretrain", "--resume", "--out", "runs/pretrain-heetr-tiny"],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(String::from_utf8_lossy(&o.stdout).contains("(0 in this process)"));
    let ft = cfgs.join("finetune-tiny.toml");
    let o = heetr_in(
        dir.path(),
        &[
            "finetune",
            "--config",
            ft.to_str().unwrap(),
            "--init",
            "runs/pretrain-heetr-tiny",
            "--set",
            "train.steps=4",
            "--out",
            "runs/ft",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let resolved = std::fs::read_to_string(dir.path().join("runs/ft/config.toml")).unwrap();
    assert!(
        resolved.contains("[model]") && resolved.contains("init = "),
        "{resolved}"
    );
}

#[test]
fn sigterm_checkpoints_then_exits_143_and_resume_finishes() {
    let dir = tempfile::tempdir().unwrap();
    metaworld_standin(dir.path());
    let cfg = repo_root().join("configs/figure2/scratch-tiny.toml");
    let sets = [
        "datasets.0.path=data/metaworld/target",
        "train.batch_size=2",
        "train.steps=40",
        "train.checkpoint_every=40",
    ];
    let mut cmd = heetr_cmd();
    cmd.current_dir(dir.path()).args([
        "pretrain",
        "--config",
        cfg.to_str().unwrap(),
        "--out",
        "run",
    ]);
    for s in sets {
        cmd.args(["--set", s]);
    }
    let mut child = cmd.stderr(std::process::Stdio::piped()).spawn().unwrap();
    // As Slurm does at preemption: SIGTERM once training is under way.
    let metrics = dir.path().join("run/metrics.jsonl");
    let t0 = std::time::Instant::now();
    while !std::fs::read_to_string(&metrics).is_ok_and(|m| m.contains("\"kind\":\"train\"")) {
        if child.try_wait().unwrap().is_some() {
            let o = child.wait_with_output().unwrap();
            panic!("ended before the signal: {}", stderr(&o));
        }
        assert!(t0.elapsed().as_secs() < 300, "no step in 300 s");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let kill = format!("kill -TERM {}", child.id());
    assert!(Command::new("sh")
        .args(["-c", &kill])
        .status()
        .unwrap()
        .success());
    let o = child.wait_with_output().unwrap();
    assert_eq!(o.status.code(), Some(143), "{}", stderr(&o));
    assert!(stderr(&o).contains("on request") && stderr(&o).contains("--resume"));
    let kept: Vec<_> = std::fs::read_dir(dir.path().join("run/checkpoints"))
        .unwrap()
        .flatten()
        .filter(|e| e.path().join("state.json").is_file())
        .collect();
    assert_eq!(kept.len(), 1, "one checkpoint, at the step the signal came");
    let o = heetr_in(dir.path(), &["pretrain", "--resume", "--out", "run"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(dir.path().join("run/checkpoints/step-000040").is_dir());
}

#[test]
fn mixture_suggests_p_d_writes_a_config_that_loads_and_refuses_bad_input_in_one_line() {
    let dir = pretrained_standin();
    let pre = repo_root().join("configs/metaworld/pretrain-heetr-tiny.toml");
    let pre = pre.to_str().unwrap();
    let common = [
        "data",
        "mixture",
        "--target",
        "data/metaworld/target",
        "--checkpoint",
        "runs/p",
        "--frames",
        "40",
    ];
    fn args<'a>(common: &[&'a str], extra: &[&'a str]) -> Vec<&'a str> {
        [common, extra].concat()
    }
    let o = heetr_in(
        dir.path(),
        &args(
            &common,
            &["--config", pre, "--out", "mix.toml", "--json", "mix.json"],
        ),
    );
    let out = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(o.status.success(), "{out}{}", stderr(&o));
    assert!(
        out.contains("| md | MD |") && out.contains("| ms | MS |"),
        "{out}"
    );
    let s: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("mix.json")).unwrap()).unwrap();
    let w: Vec<f64> = s["weights"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    assert!(
        (w.iter().sum::<f64>() - 1.0).abs() < 1e-9 && w[1] >= 0.5 - 1e-6,
        "{w:?}"
    );
    assert!(s["distance"].as_f64().unwrap() <= s["uniform_distance"].as_f64().unwrap() + 1e-12);
    assert!(
        out.contains("MMD^2 of the config's own probabilities: ")
            && !out.contains("outside the bounds"),
        "{out}"
    );
    // uniform weights and the config's 0.3/0.7 outside --ms-min 0.8: said, not compared silently
    let o = heetr_in(
        dir.path(),
        &args(&common, &["--config", pre, "--ms-min", "0.8"]),
    );
    let out = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(o.status.success(), "{out}{}", stderr(&o));
    assert!(
        out.contains("(outside the bounds: MS share 0.5000 < --ms-min 0.8)")
            && out.contains("(outside the bounds: MS share 0.7000 < --ms-min 0.8)"),
        "{out}"
    );
    // the written config trains: its probabilities are the suggestion, rounded
    let o = heetr_in(
        dir.path(),
        &[
            "pretrain",
            "--config",
            "mix.toml",
            "--set",
            "train.steps=1",
            "--out",
            "runs/m",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let text = std::fs::read_to_string(dir.path().join("mix.toml")).unwrap();
    assert!(
        text.contains(&format!("probability = {}", (w[1] * 1e4).round() / 1e4)),
        "{text}"
    );

    for (extra, want) in [
        (
            &["--candidate", "md=data/metaworld/md-pretrain"][..],
            "at least two",
        ),
        (
            &[
                "--candidate",
                "md=data/metaworld/md-pretrain",
                "--candidate",
                "t=data/metaworld/target",
                "--floor",
                "nope=0.1",
            ][..],
            "no candidate \"nope\"",
        ),
        (
            &[
                "--candidate",
                "md=data/metaworld/md-pretrain",
                "--candidate",
                "md2=data/metaworld/md-pretrain",
            ][..],
            "no candidate holds actions",
        ),
        (
            &[
                "--candidate",
                "md=data/missing",
                "--candidate",
                "x=data/metaworld/target",
            ][..],
            "data/missing",
        ),
    ] {
        let o = heetr_in(dir.path(), &args(&common, extra));
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{extra:?}: {e}");
        assert!(
            e.contains(want) && !e.contains("panicked"),
            "{extra:?}: {e}"
        );
        assert_eq!(
            e.trim_end().lines().count(),
            1,
            "{extra:?}: not one line: {e}"
        );
    }
}

#[test]
fn score_writes_each_checkpoint_and_dataset_and_refuses_bad_data_in_one_line() {
    let dir = pretrained_standin();
    let common = ["score", "--checkpoint", "runs/p", "--windows", "8"];
    let o = heetr_in(
        dir.path(),
        &[
            &common[..],
            &[
                "--data",
                "md=data/metaworld/md-pretrain",
                "--data",
                "target=data/metaworld/target",
                "--json",
                "s.json",
            ],
        ]
        .concat(),
    );
    let out = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(o.status.success(), "{out}{}", stderr(&o));
    let rows: Vec<serde_json::Value> =
        serde_json::from_slice(&std::fs::read(dir.path().join("s.json")).unwrap()).unwrap();
    assert_eq!(rows.len(), 2);
    assert!(rows[0]["action"].is_null() && rows[1]["action"].as_f64().unwrap() > 0.0);
    for r in &rows {
        let (v, c) = (
            r["video"].as_f64().unwrap(),
            r["video_copy"].as_f64().unwrap(),
        );
        assert!(
            (r["video_ratio"].as_f64().unwrap() - v / c).abs() < 1e-9,
            "{r}"
        );
        assert!(
            r["checkpoint"].as_str().unwrap().contains("checkpoints"),
            "{r}"
        );
    }
    for (bad, says) in [
        ("md", "expected NAME=DIR"),
        ("gone=data/nowhere", "data/nowhere"),
    ] {
        let o = heetr_in(dir.path(), &[&common[..], &["--data", bad]].concat());
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{e}");
        assert!(e.contains(says) && e.lines().count() == 1, "{e}");
    }
}
