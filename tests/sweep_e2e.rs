//! The sweep end to end: `scripts/test_sweep.sh` runs the tiny Figure 2 budget (collection,
//! pretraining, fine-tuning, MuJoCo evals) through the local launcher and then through the
//! single-node Slurm that `scripts/setup_slurm.sh` started (CI: `.ci/run` calls it first),
//! checks an idempotent rerun recomputes nothing, and stops the daemons by their PIDs. The script
//! says SKIP, and why, for each part it cannot run.
//!
//! End-to-end tier (tests/README.md): runs when that cluster is up or HEETR_SWEEP_E2E=1
//! (HEETR_SWEEP_E2E=0 skips), else says SKIPPED and why. A test target of heetr-cli (its
//! `[[test]] sweep_e2e`), so it runs the real `heetr` binary:
//!
//!     HEETR_SWEEP_E2E=1 cargo test -p heetr-cli --test sweep_e2e -- --nocapture

#[path = "../crates/heetr-cli/tests/common/mod.rs"]
mod common;

use std::process::Command;

use common::{e2e_tier, repo_root, BIN};

#[test]
fn end_to_end_scripts() {
    if let Err(why) = e2e_tier() {
        eprintln!("SKIPPED end_to_end_scripts: {why}");
        return;
    }
    let st = Command::new("bash")
        .arg(repo_root().join("scripts/test_sweep.sh"))
        .env("HEETR", BIN)
        .status()
        .unwrap();
    assert!(st.success(), "scripts/test_sweep.sh failed");
}
