//! `heetr eval` against the real Meta-World env server (needs the repo's .venv, which
//! scripts/setup_python.sh creates; CI always has it). Without it the tests print SKIPPED and
//! pass, except under CI, where a missing venv is a failure.

mod common;

use std::path::{Path, PathBuf};
use std::process::Output;

use common::{heetr_cmd, heetr_env, run, text, venv_python, venv_python_with};
use heetr_core::{Device, Heetr, ModelConfig};

/// `heetr ARGS` with the env server's interpreter given by `HEETR_PYTHON`.
fn heetr(args: &[&str], python: &Path) -> Output {
    heetr_env(args, &[("HEETR_PYTHON", python.to_str().unwrap())])
}

fn results(dir: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(dir.join("results.json")).unwrap()).unwrap()
}

/// A tiny untrained checkpoint: the mechanics of loading, fitting and acting, not its skill.
fn tiny_checkpoint(dir: &Path, cameras: &[&str], action_dim: usize) -> PathBuf {
    let cfg = ModelConfig {
        cameras: cameras.iter().map(|s| s.to_string()).collect(),
        image_size: 84,
        crop_size: 76,
        proprio_dim: 8,
        action_dim,
        window: 8,
        width: 32,
        heads: 2,
        layers: 1,
        ..ModelConfig::small()
    };
    let m = Heetr::new(&cfg, &Device::flex()).unwrap();
    let out = dir.join("ckpt");
    m.save(&out).unwrap();
    out
}

#[test]
fn expert_reaches_its_known_success_on_door_unlock() {
    let Some(py) = venv_python() else { return };
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("expert");
    let o = heetr(
        &[
            "eval",
            "--policy",
            "expert",
            "--task",
            "door-unlock",
            "--episodes",
            "3",
            "--max-steps",
            "200",
            "--workers",
            "2",
            "--video",
            "1",
            "--out",
            out.to_str().unwrap(),
        ],
        &py,
    );
    assert!(o.status.success(), "{}", text(&o));
    let r = results(&out);
    let g = &r["groups"][0];
    // sim-facts: the door-unlock expert succeeds on every variation in ~47 steps.
    assert_eq!(g["successes"], 3, "{}", text(&o));
    assert_eq!(g["episodes"].as_array().unwrap().len(), 3);
    assert_eq!(r["task"], "door-unlock-v3");
    assert_eq!(r["success_hold"], 5);
    assert!(r["versions"]["mujoco"].as_str().unwrap().starts_with("3.3"));
    let lo = g["wilson95"][0].as_f64().unwrap();
    assert!(lo > 0.3 && lo < 0.5, "Wilson lower bound for 3/3: {lo}");
    assert!(out
        .join(g["episodes"][0]["video"].as_str().unwrap())
        .exists());
    assert!(text(&o).contains("3/3"), "{}", text(&o));
}

#[test]
fn tiny_checkpoint_runs_two_short_episodes_and_reports() {
    let Some(py) = venv_python() else { return };
    let d = tempfile::tempdir().unwrap();
    for seed in 0..2 {
        tiny_checkpoint(&d.path().join(format!("run-s{seed}")), &["corner"], 4);
    }
    let pattern = d.path().join("run-s{seed}").join("ckpt");
    let out = d.path().join("eval");
    let o = heetr(
        &[
            "eval",
            "--checkpoint",
            pattern.to_str().unwrap(),
            "--seeds",
            "0,1",
            "--task",
            "door-lock",
            "--episodes",
            "2",
            "--max-steps",
            "15",
            "--out",
            out.to_str().unwrap(),
        ],
        &py,
    );
    assert!(o.status.success(), "{}", text(&o));
    let r = results(&out);
    assert_eq!(r["goal"], "expert");
    assert_eq!(
        r["groups"].as_array().unwrap().len(),
        2,
        "one group per training seed"
    );
    assert_eq!(r["over_groups"]["n"], 2);
    let g = &r["groups"][0];
    assert_eq!(g["checkpoint_label"], "final");
    assert_eq!(g["config_hash"].as_str().unwrap().len(), 64);
    let eps = g["episodes"].as_array().unwrap();
    assert_eq!(eps.len(), 2);
    for (i, e) in eps.iter().enumerate() {
        assert_eq!(e["index"], i);
        assert!(e["length"].as_u64().unwrap() <= 15);
    }
    assert_ne!(eps[0]["variation"], eps[1]["variation"]);
    // Expert goals also give the imitation error along the expert's path, with its yardstick.
    let mse = |v: &serde_json::Value, k: &str| v[k].as_f64().unwrap_or(f64::NAN);
    for e in eps {
        assert!(mse(e, "expert_state_action_mse") >= 0.0, "{e}");
        assert!(mse(e, "zero_action_mse") > 0.0, "{e}");
    }
    assert!(mse(g, "expert_state_action_mse") >= 0.0);
    assert_eq!(r["over_groups_action_mse"]["n"], 2);
}

#[test]
fn misfit_checkpoint_and_unknown_task_fail_clearly() {
    let Some(py) = venv_python() else { return };
    let d = tempfile::tempdir().unwrap();
    let ckpt = tiny_checkpoint(d.path(), &["corner"], 7);
    let out = d.path().join("eval");
    let o = heetr(
        &[
            "eval",
            "--checkpoint",
            ckpt.to_str().unwrap(),
            "--task",
            "door-lock",
            "--episodes",
            "1",
            "--out",
            out.to_str().unwrap(),
        ],
        &py,
    );
    let t = text(&o);
    assert_eq!(o.status.code(), Some(2), "{t}");
    assert!(
        t.contains("does not fit") && t.contains("action_dim 7") && !t.contains("panicked"),
        "{t}"
    );
    let wrong_cam = tiny_checkpoint(&d.path().join("b"), &["agentview"], 4);
    let o = heetr(
        &[
            "eval",
            "--checkpoint",
            wrong_cam.to_str().unwrap(),
            "--task",
            "door-lock",
            "--episodes",
            "1",
            "--out",
            out.to_str().unwrap(),
        ],
        &py,
    );
    let t = text(&o);
    assert_eq!(o.status.code(), Some(2), "{t}");
    assert!(
        t.contains("the checkpoint needs cameras [\"agentview\"]")
            && t.contains("no camera 'agentview'"),
        "{t}"
    );
    let o = heetr(
        &[
            "eval",
            "--policy",
            "expert",
            "--task",
            "door-lok",
            "--episodes",
            "1",
            "--out",
            out.to_str().unwrap(),
        ],
        &py,
    );
    let t = text(&o);
    assert_eq!(o.status.code(), Some(2), "{t}");
    assert!(t.contains("door-lok") && !t.contains("panicked"), "{t}");
    let o = heetr(
        &[
            "eval",
            "--checkpoint",
            "/nonexistent/run",
            "--task",
            "door-lock",
            "--out",
            out.to_str().unwrap(),
        ],
        &py,
    );
    assert!(
        text(&o).contains("/nonexistent/run: does not exist"),
        "{}",
        text(&o)
    );
}

#[test]
fn a_server_that_dies_mid_episode_fails_that_episode_only() {
    let Some(py) = venv_python() else { return };
    let d = tempfile::tempdir().unwrap();
    // The first server started through this wrapper dies on its 60th step; later ones are healthy.
    let mark = d.path().join("died-once");
    let wrapper = d.path().join("python");
    let patch = "import os, sys, runpy; import heetr_env.suites.metaworld as m; \
        orig = m.MetaWorldEnv.step; n = [0]\n\
def step(self, *a, **k):\n    n[0] += 1\n    if n[0] == 60: os._exit(9)\n    return orig(self, *a, **k)\n\
m.MetaWorldEnv.step = step; sys.argv = ['heetr_env.server']; runpy.run_module('heetr_env.server', run_name='__main__')";
    std::fs::write(
        &wrapper,
        format!(
            "#!/bin/sh\nif [ -e '{m}' ]; then exec '{py}' \"$@\"; fi\ntouch '{m}'\nexec '{py}' -u -c \"$PATCH\"\n",
            m = mark.display(),
            py = py.display()
        ),
    )
    .unwrap();
    std::fs::set_permissions(
        &wrapper,
        std::os::unix::fs::PermissionsExt::from_mode(0o755),
    )
    .unwrap();
    let out = d.path().join("eval");
    let o = run(heetr_cmd()
        .args([
            "eval",
            "--policy",
            "expert",
            "--task",
            "door-unlock",
            "--episodes",
            "3",
            "--max-steps",
            "100",
            "--out",
            out.to_str().unwrap(),
        ])
        .env("HEETR_PYTHON", &wrapper)
        .env("PATCH", patch));
    let t = text(&o);
    assert_eq!(o.status.code(), Some(2), "{t}");
    assert!(
        t.contains("could not be run") && t.contains("episode 1"),
        "{t}"
    );
    let r = results(&out);
    let g = &r["groups"][0];
    // Episode 0 (~50 steps) finished on the first server, episode 1 died with it, episode 2 ran on a fresh one.
    assert_eq!(g["episodes_run"], 2, "{t}");
    assert_eq!(g["errors"].as_array().unwrap().len(), 1);
}

#[test]
fn robosuite_lift_expert_scores_through_the_same_path() {
    let Some(py) = venv_python_with("robosuite") else {
        return;
    };
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("lift");
    let o = heetr(
        &[
            "eval",
            "--policy",
            "expert",
            "--suite",
            "robosuite",
            "--task",
            "Lift",
            "--camera",
            "agentview",
            "--episodes",
            "2",
            "--max-steps",
            "700",
            "--out",
            out.to_str().unwrap(),
        ],
        &py,
    );
    assert!(o.status.success(), "{}", text(&o));
    let r = results(&out);
    assert_eq!(r["suite"], "robosuite");
    assert_eq!(r["groups"][0]["successes"], 2, "{}", text(&o));
    assert!(
        r["versions"].as_object().unwrap().contains_key("robosuite"),
        "{}",
        r["versions"]
    );
    // A robosuite task without --suite (default metaworld), and the other way round: the error
    // names the suite to pass instead of listing the wrong suite's tasks.
    for (args, want) in [
        (
            vec!["--task", "Stack"],
            "`Stack` is a robosuite task, not a metaworld one: pass --suite robosuite",
        ),
        (
            vec!["--task", "door-lock", "--suite", "robosuite"],
            "`door-lock` is a metaworld task, not a robosuite one: pass --suite metaworld",
        ),
    ] {
        let wrong = d.path().join("wrong");
        let mut all = vec!["eval", "--policy", "expert", "--episodes", "1"];
        all.extend(args);
        all.extend(["--out", wrong.to_str().unwrap()]);
        let o = heetr(&all, &py);
        assert_eq!(o.status.code(), Some(2), "{}", text(&o));
        assert!(text(&o).contains(want), "{}", text(&o));
        assert!(!text(&o).contains("known v3 tasks"), "{}", text(&o));
    }
}

#[test]
fn split_train_starts_from_the_variations_demos_were_collected_from() {
    let Some(py) = venv_python() else { return };
    let d = tempfile::tempdir().unwrap();
    let demos = d.path().join("demos");
    let o = heetr(
        &[
            "collect",
            "metaworld",
            "--tasks",
            "door-unlock",
            "--episodes",
            "2",
            "--out",
            demos.to_str().unwrap(),
        ],
        &py,
    );
    assert!(o.status.success(), "{}", text(&o));
    let starts = |split: &str| {
        let out = d.path().join(split);
        let o = heetr(
            &[
                "eval",
                "--policy",
                "expert",
                "--task",
                "door-unlock",
                "--split",
                split,
                "--episodes",
                "2",
                "--max-steps",
                "5",
                "--out",
                out.to_str().unwrap(),
            ],
            &py,
        );
        assert!(o.status.success(), "{}", text(&o));
        let r = results(&out);
        assert_eq!(r["split"], split);
        assert!(r["variations"].as_str().unwrap().starts_with(split));
        r["groups"][0]["episodes"]
            .as_array()
            .unwrap()
            .iter()
            .map(|e| {
                let v = e["variation"].as_u64().unwrap();
                (v, e["start"]["rand_vec"].as_str().unwrap().to_string())
            })
            .collect::<Vec<_>>()
    };
    let ds = heetr_data::Dataset::open(&demos).unwrap();
    let collected: Vec<(u64, String)> = ds
        .episodes()
        .iter()
        .map(|e| {
            (
                e.meta.info.variation.unwrap(),
                e.meta.info.extra["rand_vec"].clone(),
            )
        })
        .collect();
    assert_eq!(starts("train"), collected);
    let test = starts("test");
    assert!(
        test.iter().all(|t| !collected.iter().any(|c| c.1 == t.1)),
        "test starts {test:?} overlap the demos' {collected:?}"
    );
}

/// The expert cache changes nothing but the time: a fresh eval, one that fills the cache and one
/// that reads it give the same episodes (success, length, action MSE); the cache is a dataset of
/// one episode per start. `--every-checkpoint` scores every step checkpoint of a run as a group.
#[test]
fn expert_cache_gives_the_same_report_and_every_checkpoint_a_group_each() {
    let Some(py) = venv_python() else { return };
    let d = tempfile::tempdir().unwrap();
    let run_dir = d.path().join("run");
    let ckpt = tiny_checkpoint(d.path(), &["corner"], 4);
    for step in ["step-000010", "step-000020"] {
        let to = run_dir.join("checkpoints").join(step);
        std::fs::create_dir_all(&to).unwrap();
        for f in std::fs::read_dir(&ckpt).unwrap() {
            let f = f.unwrap().path();
            std::fs::copy(&f, to.join(f.file_name().unwrap())).unwrap();
        }
    }
    let cache = d.path().join("cache");
    let eval = |name: &str, extra: &[&str]| {
        let out = d.path().join(name);
        let mut args = vec![
            "eval",
            "--checkpoint",
            run_dir.to_str().unwrap(),
            "--task",
            "door-lock",
            "--episodes",
            "2",
            "--max-steps",
            "40",
            "--every-checkpoint",
            "--out",
            out.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        let o = heetr(&args, &py);
        assert!(o.status.success(), "{}", text(&o));
        results(&out)
    };
    let episodes = |r: &serde_json::Value| -> Vec<String> {
        let mut v = Vec::new();
        for g in r["groups"].as_array().unwrap() {
            for e in g["episodes"].as_array().unwrap() {
                v.push(format!(
                    "{} {} {} {}",
                    e["variation"], e["success"], e["length"], e["expert_state_action_mse"]
                ));
            }
        }
        v
    };
    let fresh = eval("fresh", &[]);
    let groups: Vec<(&str, u64)> = fresh["groups"]
        .as_array()
        .unwrap()
        .iter()
        .map(|g| (g["name"].as_str().unwrap(), g["step"].as_u64().unwrap()))
        .collect();
    assert_eq!(groups, [("run@step-000010", 10), ("run@step-000020", 20)]);
    let cache_arg = ["--expert-cache", cache.to_str().unwrap()];
    let filled = eval("filled", &cache_arg);
    let read = eval("read", &cache_arg);
    assert_eq!(episodes(&fresh), episodes(&filled));
    assert_eq!(episodes(&fresh), episodes(&read));
    let dirs: Vec<PathBuf> = std::fs::read_dir(&cache)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert_eq!(dirs.len(), 1, "one key folder: {dirs:?}");
    for v in ["v000000.mcap", "v000001.mcap", "key.json"] {
        assert!(dirs[0].join(v).is_file(), "{v} in {}", dirs[0].display());
    }
    let key = std::fs::read_to_string(dirs[0].join("key.json")).unwrap();
    assert!(
        key.contains("door-lock-v3") && key.contains("\"max_steps\": 40"),
        "{key}"
    );
    // a cached file that cannot be read is rolled out again, and the numbers stay the same
    std::fs::write(dirs[0].join("v000001.mcap"), b"not mcap").unwrap();
    let again = eval("again", &cache_arg);
    assert_eq!(episodes(&fresh), episodes(&again));
    let o = run(heetr_cmd().args(["data", "validate", dirs[0].to_str().unwrap()]));
    assert!(o.status.success(), "{}", text(&o));
}
