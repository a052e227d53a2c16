//! One writer per dataset directory, and a clean stop, for `heetr import` and `heetr data index`
//! (collection's own tests are in collect.rs): a held `DIR/.heetr.lock` refuses them with the
//! holder's pid; SIGINT stops an import between demos with exit 130 and a rerun resumes. The
//! import tests need `<repo>/.venv` with h5py (python/tests/make_robomimic.py writes the files).

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use common::{episodes, heetr, ok, repo_root, stderr, stdout, venv_python_with};
use heetr_data::DatasetLock;

fn make(py: &Path, out: &Path, extra: &[&str]) -> PathBuf {
    let o = Command::new(py)
        .arg(repo_root().join("python/tests/make_robomimic.py"))
        .arg(out)
        .args(extra)
        .output()
        .expect("run make_robomimic.py");
    assert!(o.status.success(), "make_robomimic.py: {}", stderr(&o));
    out.to_path_buf()
}

#[test]
fn a_held_directory_refuses_data_index_and_names_the_holder() {
    use heetr_data::fixtures;
    let tmp = tempfile::tempdir().unwrap();
    let info = fixtures::info(
        "ep",
        "door-lock-v3",
        vec![fixtures::camera("corner", 8, 8)],
        4,
        4,
    );
    fixtures::write_episode(&tmp.path().join("ep.mcap"), info, 3, 1, None).unwrap();
    let lock = DatasetLock::acquire(tmp.path()).unwrap();
    let o = heetr(&["data", "index", tmp.path().to_str().unwrap()]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("is in use by another writer")
            && err.contains(&format!("pid {} on ", std::process::id())),
        "{err}"
    );
    assert!(!tmp.path().join("manifest.json").exists());
    drop(lock);
    let o = heetr(&["data", "index", tmp.path().to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
}

#[test]
fn a_held_directory_refuses_an_import() {
    let Some(py) = venv_python_with("h5py") else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let file = make(&py, &tmp.path().join("good.hdf5"), &[]);
    let out = tmp.path().join("ds");
    let lock = DatasetLock::acquire(&out).unwrap();
    let args = [
        "import",
        "robomimic",
        file.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    let o = heetr(&args);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains(&format!("pid {} on ", std::process::id())),
        "{err}"
    );
    assert!(episodes(&out).is_empty());
    drop(lock);
    let stdout = ok(&heetr(&args));
    assert!(stdout.contains("3 episodes (0 already there)"), "{stdout}");
}

#[test]
fn sigint_stops_an_import_between_demos_and_the_rerun_resumes() {
    use std::os::unix::process::CommandExt;
    let Some(py) = venv_python_with("h5py") else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    // 40 demos of 100 steps, 2 cameras of incompressible 64x64 frames: seconds to import
    let file = make(
        &py,
        &tmp.path().join("big.hdf5"),
        &["--demos", "40", "--steps", "100", "--size", "64", "--noise"],
    );
    let out = tmp.path().join("ds");
    let args = [
        "import",
        "robomimic",
        file.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    let mut child = common::heetr_cmd()
        .args(args)
        .process_group(0)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(120);
    while episodes(&out).is_empty() {
        assert!(
            child.try_wait().unwrap().is_none(),
            "the import ended first"
        );
        assert!(Instant::now() < deadline, "no episode within 120 s");
        std::thread::sleep(Duration::from_millis(10));
    }
    // Ctrl-C: the whole group, the Python reader included
    let st = Command::new("kill")
        .args(["-INT", "--", &format!("-{}", child.id())])
        .status()
        .unwrap();
    assert!(st.success());
    let o = child.wait_with_output().unwrap();
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(130), "{err}");
    let n = episodes(&out).len();
    assert!((1..40).contains(&n), "{n} episodes: {err}");
    assert!(
        err.contains(&format!(
            "stopped by SIGINT: {n} of 40 episodes written ({n} by this run)"
        )),
        "{err}"
    );
    let temps: Vec<_> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
        .filter(|n| n.ends_with(".tmp"))
        .collect();
    assert!(temps.is_empty(), "{temps:?}");
    // the rerun imports the rest
    let o = heetr(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    let s = stdout(&o);
    assert!(
        s.contains(&format!("40 episodes ({n} already there)")),
        "{s}"
    );
}
