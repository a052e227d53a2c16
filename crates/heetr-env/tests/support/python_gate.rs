//! The one gate of every test that needs the repository's Python venv (`<repo>/.venv`, made by
//! scripts/setup_python.sh): heetr-env's `tests/server.rs` and heetr-cli's tests (through
//! `crates/heetr-cli/tests/common`) include this file, so a missing venv is handled one way.
//!
//! Under `CI` (the variable set at all) a test that cannot run fails: CI sets the venv up first,
//! so its absence there is a broken setup, not a reason to pass. Elsewhere the test prints
//! `SKIPPED: <why> (<test>)` straight to the terminal (past the test harness's capture, so a
//! plain `cargo test` shows it) and returns.
#![allow(dead_code)]

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::Command;

/// The calling test cannot run for `why`: under `CI` this panics; elsewhere it prints
/// `SKIPPED: <why> (<test>)` and the caller returns (or skips that part).
pub fn skip(why: &str) {
    let current = std::thread::current();
    let test = current.name().unwrap_or("this test");
    if std::env::var_os("CI").is_some() {
        panic!("{test} cannot run under CI: {why}");
    }
    let _ = writeln!(std::io::stderr(), "SKIPPED: {why} ({test})");
}

/// `<root>/.venv/bin/python` when it exists; otherwise [`skip`] and `None`.
pub fn venv_python(root: &Path) -> Option<PathBuf> {
    let py = root.join(".venv/bin/python");
    if py.exists() {
        Some(py)
    } else {
        skip(&format!(
            "{} missing (run scripts/setup_python.sh)",
            py.display()
        ));
        None
    }
}

/// The venv's python when `import MODULE` works in it; otherwise [`skip`] and `None`.
pub fn venv_python_with(root: &Path, module: &str) -> Option<PathBuf> {
    let py = venv_python(root)?;
    let imports = Command::new(&py)
        .args(["-c", &format!("import {module}")])
        .output()
        .is_ok_and(|o| o.status.success());
    if imports {
        Some(py)
    } else {
        skip(&format!(
            "{module} does not import in {} (run scripts/setup_python.sh)",
            py.display()
        ));
        None
    }
}
