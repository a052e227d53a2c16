//! `scripts/robosuite_table.sh` end to end: one task of the tiny budget through collection,
//! training, a 1-episode eval and the table (~1 min on 2 cores), then a rerun that collects
//! nothing new and recomputes no cell.
//!
//! End-to-end tier (tests/README.md): runs when the single-node Slurm is up (as in CI) or
//! HEETR_SWEEP_E2E=1, and the venv exists; else says SKIPPED and why. A test target of heetr-cli
//! (its `[[test]] robosuite_table_e2e`):
//!
//!     HEETR_SWEEP_E2E=1 cargo test -p heetr-cli --test robosuite_table_e2e -- --nocapture

#[path = "../crates/heetr-cli/tests/common/mod.rs"]
mod common;

use common::{e2e_tier, repo_root, script, text};

#[test]
fn tiny_budget_one_task_end_to_end() {
    let ready = e2e_tier().and_then(|()| {
        let py = repo_root().join(".venv/bin/python");
        if py.is_file() {
            Ok(())
        } else {
            Err(format!(
                "{} missing (scripts/setup_python.sh)",
                py.display()
            ))
        }
    });
    if let Err(why) = ready {
        eprintln!("SKIPPED tiny_budget_one_task_end_to_end: {why}");
        return;
    }
    let d = tempfile::tempdir().unwrap();
    let out = d.path().to_str().unwrap();
    let args = ["--budget", "tiny", "--tasks", "Lift", "--episodes", "1"];
    let run = || script("robosuite_table.sh", &[&args[..], &["--out", out]].concat());
    let o = run();
    assert!(o.status.success(), "{}", text(&o));
    let csv = std::fs::read_to_string(d.path().join("robosuite_table.csv")).unwrap();
    assert!(csv.contains("\nLift,3,bc,"), "{csv}");
    let md = std::fs::read_to_string(d.path().join("robosuite_table.md")).unwrap();
    assert!(md.contains("| Lift | 3 | "), "{md}");
    assert!(md.contains("(1 seed) | 97.6 |"), "{md}");
    assert!(md.contains("1 eval episodes per seed, at most 60 steps each, on the held-out test starts; checkpoint: final"));
    // A rerun collects nothing new and recomputes no cell.
    let o = run();
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("0 ran, 1 skipped"), "{}", text(&o));
}
