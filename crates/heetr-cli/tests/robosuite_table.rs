//! `scripts/robosuite_table.sh`: the sweep spec it writes for the paper budget and the empty
//! table (`--table-only`: no simulator, no training) and its usage errors. One task of the tiny
//! budget end to end is the end-to-end tier's `tests/robosuite_table_e2e.rs`.

mod common;

use std::process::Output;

use common::text;
use heetr_sweep::{JobKind, Spec};

fn script(args: &[&str]) -> Output {
    common::script("robosuite_table.sh", args)
}

#[test]
fn paper_budget_spec_and_an_empty_table() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().to_str().unwrap();
    let o = script(&["--budget", "paper", "--table-only", "--out", out]);
    assert!(o.status.success(), "{}", text(&o));

    let spec = Spec::load(&d.path().join("robosuite_table.toml")).unwrap();
    assert_eq!(spec.name(), "robosuite_table");
    let jobs = spec.expand().unwrap();
    assert_eq!(jobs.len(), 9 * 5, "9 tasks x 5 seeds, no pretraining");
    assert!(jobs.iter().all(|j| !j.is_pretrain()));
    let cell = jobs
        .iter()
        .find(|j| j.id == "bc.NutAssemblyRound.d75.s3")
        .unwrap();
    assert!(matches!(&cell.kind, JobKind::Cell { init: None, .. }));
    let train = cell.steps[0].join(" ");
    assert!(
        train.starts_with("pretrain --config configs/robosuite/bc.toml --out "),
        "{train}"
    );
    for part in [
        format!("--set datasets.0.path={out}/data"),
        r#"--set datasets.0.filter.tasks=["NutAssemblyRound"]"#.to_string(),
        "--set datasets.0.filter.max_episodes=75 --set train.seed=3".to_string(),
    ] {
        assert!(train.contains(&part), "{part} not in {train}");
    }
    let eval = cell.steps[1].join(" ");
    assert!(
        eval.contains("--task NutAssemblyRound --episodes 50 --max-steps 700"),
        "{eval}"
    );
    assert!(
        eval.contains("--suite robosuite --seed 3 --workers 4"),
        "{eval}"
    );

    let md = std::fs::read_to_string(d.path().join("robosuite_table.md")).unwrap();
    assert!(
        md.starts_with("| task | demos | ours: HEETR BC, no pretraining | paper (5 seeds) |\n"),
        "{md}"
    );
    assert_eq!(md.lines().filter(|l| l.starts_with('|')).count(), 2 + 9);
    assert!(
        md.contains("| Lift | 75 | - (0 of 5 seeds) | 97.6 |"),
        "{md}"
    );
    assert!(md.contains("| NutAssemblyRound | 75 | - (0 of 5 seeds) | 46.4 |"));
    assert!(d.path().join("robosuite_table.csv").is_file());
    assert!(d.path().join("robosuite_table.json").is_file());
    assert!(train.contains("--set train.device=cpu") && eval.contains("--device cpu"));

    // --device reaches both the training and the eval of every cell; a bad one is a usage error.
    let g = tempfile::tempdir().unwrap();
    let args = [
        "--budget",
        "paper",
        "--table-only",
        "--device",
        "cuda:0",
        "--out",
    ];
    let o = script(&[&args[..], &[g.path().to_str().unwrap()]].concat());
    assert!(o.status.success(), "{}", text(&o));
    let jobs = Spec::load(&g.path().join("robosuite_table.toml"))
        .unwrap()
        .expand()
        .unwrap();
    assert!(jobs[0].steps[0]
        .join(" ")
        .contains("--set train.device=cuda:0"));
    assert!(jobs[0].steps[1].join(" ").contains("--device cuda:0"));
    let o = script(&["--device", "tpu", "--table-only"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        text(&o).contains("--device must be cpu, cuda[:N], wgpu[:N] or vulkan[:N]"),
        "{}",
        text(&o)
    );
}

#[test]
fn usage_errors() {
    for (args, msg) in [
        (
            &["--budget", "huge"][..],
            "--budget must be tiny, cpu or paper",
        ),
        (&["--tasks", "Lift,lift"][..], "unknown task 'lift'"),
        (&["--seeds", "0"][..], "--seeds must be a positive integer"),
        (&["--frobnicate"][..], "unknown argument --frobnicate"),
    ] {
        let o = script(args);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", text(&o));
        assert!(text(&o).contains(msg), "{args:?}: {}", text(&o));
    }
}
