//! The learning sanity test: does the loop close? Collect six demos of one Meta-World task (train
//! variations 0 to 5), behaviour-clone them from scratch with `configs/test/learning-sanity.toml`,
//! then `heetr eval --split train` from exactly those starts with the checkpoints at 100, 200, 300
//! and 400 steps. Together they must succeed at least once in those 24 rollouts (the loop closes in
//! the real simulator; measured: 5, 3 and 2, which start succeeds changes from checkpoint to
//! checkpoint), the checkpoints from 200 steps on must imitate the expert at under a third of the
//! action MSE of the same model untrained, and the last must imitate it better than the first: a
//! pipeline that does not learn (a blind encoder, a broken loss, mismatched starts or goals) fails
//! the MSE checks. The untrained copy's successes are printed, not asserted: seeded like the
//! trainer it succeeds from 1 of the 6 starts, so a success count at this budget is no proof of
//! learning.
//!
//! End-to-end tier (minutes, not seconds; see tests/README.md): runs with HEETR_SWEEP_E2E=1 and
//! a Meta-World venv (scripts/setup_python.sh), else says SKIPPED and why. Built as a test target
//! of heetr-cli (its `[[test]] learning`), so it runs the real `heetr` binary:
//!
//!     HEETR_SWEEP_E2E=1 cargo test --release -p heetr-cli --test learning -- --nocapture

#[path = "../crates/heetr-cli/tests/common/mod.rs"]
mod common;

use std::path::Path;
use std::time::Instant;

use common::{heetr_cmd, repo_root, run, text};
use heetr_core::{Device, Heetr, ModelConfig};

const TASK: &str = "door-lock";
const CONFIG: &str = "configs/test/learning-sanity.toml";
/// Demos collected, and eval starts (the same ones).
const EPISODES: &str = "6";
/// Steps of each eval episode; the six demos take 95 steps on average, at most 127.
const MAX_STEPS: &str = "200";

fn heetr(args: &[&str]) -> std::process::Output {
    let t = Instant::now();
    let o = run(heetr_cmd().args(args));
    eprintln!(
        "heetr {} ... ({:.0} s)",
        args[..2.min(args.len())].join(" "),
        t.elapsed().as_secs_f64()
    );
    assert!(o.status.success(), "heetr {args:?} failed:\n{}", text(&o));
    o
}

fn skip_reason() -> Option<String> {
    if std::env::var("HEETR_SWEEP_E2E").ok().as_deref() != Some("1") {
        return Some("HEETR_SWEEP_E2E is not 1 (end-to-end tier)".into());
    }
    let py = repo_root().join(".venv/bin/python");
    let ok = std::process::Command::new(&py)
        .args(["-c", "import metaworld"])
        .output()
        .is_ok_and(|o| o.status.success());
    (!ok).then(|| {
        format!(
            "no Meta-World in {} (scripts/setup_python.sh)",
            py.display()
        )
    })
}

/// The same model, untrained: what a pipeline that learns nothing would evaluate. Seeded as the
/// trainer seeds its initialisation (`train.seed`, 0 in the test's config), so that this
/// yardstick is the same from run to run (unseeded, its action MSE was 0.56 in one run, 0.77 in
/// the next).
fn untrained_like(ckpt: &Path, out: &Path) {
    let cfg: ModelConfig = serde_json::from_slice(
        &std::fs::read(ckpt.join(heetr_core::checkpoint::CONFIG_FILE)).unwrap(),
    )
    .unwrap();
    let dev = Device::flex();
    dev.seed(0);
    Heetr::new(&cfg, &dev).unwrap().save(out).unwrap();
}

#[test]
fn behaviour_cloning_six_demos_succeeds_from_their_starts() {
    if let Some(why) = skip_reason() {
        eprintln!("SKIPPED behaviour_cloning_six_demos_succeeds_from_their_starts: {why}");
        return;
    }
    let w = tempfile::tempdir().unwrap();
    let p = |s: &str| w.path().join(s).display().to_string();
    heetr(&[
        "collect",
        "metaworld",
        "--tasks",
        TASK,
        "--episodes",
        EPISODES,
        "--out",
        &p("demos"),
    ]);
    let o = heetr(&[
        "pretrain",
        "--config",
        CONFIG,
        "--set",
        &format!("datasets.0.path={}", p("demos")),
        "--out",
        &p("run"),
    ]);
    assert!(
        text(&o).contains(&format!("{EPISODES} episodes")),
        "{}",
        text(&o)
    );
    let steps = heetr_core::checkpoint::step_checkpoints(&w.path().join("run"));
    let kept: Vec<u64> = steps.iter().map(|s| s.0).collect();
    assert_eq!(
        kept,
        [100, 200, 300, 400],
        "the config keeps every checkpoint"
    );
    untrained_like(&steps[0].1, &w.path().join("untrained"));
    let mut args: Vec<String> = vec!["eval".into()];
    for (_, dir) in &steps {
        args.extend(["--checkpoint".into(), dir.display().to_string()]);
    }
    args.extend(["--checkpoint".into(), p("untrained")]);
    for a in [
        "--task",
        TASK,
        "--split",
        "train",
        "--episodes",
        EPISODES,
        "--max-steps",
        MAX_STEPS,
        "--workers",
        "2",
    ] {
        args.push(a.into());
    }
    args.extend(["--out".into(), p("eval")]);
    heetr(&args.iter().map(String::as_str).collect::<Vec<_>>());
    let r: serde_json::Value =
        serde_json::from_slice(&std::fs::read(w.path().join("eval/results.json")).unwrap())
            .unwrap();
    assert_eq!(r["split"], "train");
    // The starts are the demos' own: the env reports the same variation details that
    // collection recorded in each episode.
    let demos = heetr_data::Dataset::open(w.path().join("demos")).unwrap();
    let groups = r["groups"].as_array().unwrap();
    for g in groups {
        for ep in g["episodes"].as_array().unwrap() {
            let v = ep["variation"].as_u64().unwrap();
            let demo = demos
                .episodes()
                .iter()
                .find(|e| e.meta.info.variation == Some(v))
                .unwrap_or_else(|| panic!("no demo of variation {v}"));
            let rand_vec = demo.meta.info.extra.get("rand_vec").expect("rand_vec");
            assert_eq!(ep["start"]["rand_vec"].as_str(), Some(rand_vec.as_str()));
        }
    }
    let mse = |g: &serde_json::Value| g["expert_state_action_mse"].as_f64().unwrap();
    let successes = |g: &serde_json::Value| g["successes"].as_u64().unwrap();
    let (trained, untrained) = groups.split_at(steps.len());
    let untrained = &untrained[0];
    for (g, (step, _)) in trained.iter().zip(&steps) {
        eprintln!(
            "step {step}: {}/{EPISODES} successes, action MSE {:.4}",
            successes(g),
            mse(g)
        );
    }
    eprintln!(
        "untrained: {}/{EPISODES} successes, action MSE {:.4}",
        successes(untrained),
        mse(untrained)
    );
    // Not asserted: the untrained copy's successes. Seeded as above it succeeds from 1 of the 6
    // starts (variation 2, at step 56): at this budget a success count does not tell learning
    // from luck, the action MSE does.
    assert!(
        trained.iter().map(successes).sum::<u64>() >= 1,
        "no checkpoint at 100-400 steps succeeded from its own demos' starts"
    );
    for (g, (step, _)) in trained.iter().zip(&steps).filter(|(_, (s, _))| *s >= 200) {
        assert!(
            3.0 * mse(g) < mse(untrained),
            "step {step}: action MSE on the demos' trajectories {} vs untrained {}",
            mse(g),
            mse(untrained)
        );
    }
    let (first, last) = (&trained[0], &trained[trained.len() - 1]);
    assert!(
        mse(last) < mse(first),
        "action MSE rose from {} (step 100) to {} (step 400)",
        mse(first),
        mse(last)
    );
}
