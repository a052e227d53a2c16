//! `heetr export lerobot` end to end: the committed door-lock fixture (2 real Meta-World demos)
//! is exported, and LeRobot's own loader (`LeRobotDataset(repo_id, root=DIR)`, run by
//! python/tests/read_lerobot.py in `<repo>/.venv-lerobot`, scripts/setup_lerobot.sh) reads it
//! back: state and actions bit for bit, frames within video-codec tolerance, tasks and indices
//! exact. Without `.venv-lerobot` (lerobot is a 5 GB install) the loader test prints SKIPPED
//! with the reason; the export itself and its errors are tested with the main venv.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use common::{fails, heetr, ok, repo_root, venv_python_with};
use heetr_data::Dataset;

/// A copy of the door-lock fixture (opening a dataset writes its manifest).
fn fixture(dir: &Path) -> PathBuf {
    let src = repo_root().join("data/fixtures/metaworld/door-lock");
    let dst = dir.join("door-lock");
    std::fs::create_dir_all(&dst).unwrap();
    for e in std::fs::read_dir(&src).unwrap().flatten() {
        if e.path().extension().is_some_and(|x| x == "mcap") {
            std::fs::copy(e.path(), dst.join(e.file_name())).unwrap();
        }
    }
    dst
}

/// `.venv-lerobot/bin/python` if lerobot imports there; else `None` after saying why.
fn lerobot_python() -> Option<PathBuf> {
    let py = repo_root().join(".venv-lerobot/bin/python");
    if !py.exists() {
        eprintln!(
            "SKIPPED: {} missing; scripts/setup_lerobot.sh v30 installs lerobot for the loader test",
            py.display()
        );
        return None;
    }
    let o = Command::new(&py)
        .args(["-c", "import lerobot.datasets.lerobot_dataset"])
        .output()
        .unwrap();
    if !o.status.success() {
        eprintln!(
            "SKIPPED: lerobot is not importable in {}: {}",
            py.display(),
            String::from_utf8_lossy(&o.stderr)
                .lines()
                .last()
                .unwrap_or("")
        );
        return None;
    }
    Some(py)
}

fn read_bin(dir: &Path, key: &str) -> Vec<u8> {
    std::fs::read(dir.join(format!("{key}.bin"))).unwrap()
}
fn f32s(b: &[u8]) -> Vec<f32> {
    b.chunks_exact(4)
        .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
        .collect()
}
fn i64s(b: &[u8]) -> Vec<i64> {
    b.chunks_exact(8)
        .map(|c| i64::from_le_bytes(c.try_into().unwrap()))
        .collect()
}

#[test]
fn lerobots_loader_reads_the_export_back() {
    if venv_python_with("av").is_none() {
        return;
    }
    let Some(lerobot) = lerobot_python() else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let ds_dir = fixture(tmp.path());
    let out = tmp.path().join("lerobot/door-lock");
    let stdout = ok(&export(&ds_dir, &out, &["--codec", "h264", "--crf", "18"]));
    assert!(
        stdout.contains("LeRobot v3.0 dataset, 2 episodes"),
        "{stdout}"
    );
    assert!(stdout.contains("observation.images.corner"), "{stdout}");
    assert!(!tmp.path().join("lerobot/.door-lock.partial").exists());

    let back = tmp.path().join("back");
    let o = Command::new(&lerobot)
        .arg(repo_root().join("python/tests/read_lerobot.py"))
        .arg(&out)
        .arg(&back)
        .arg("--raw")
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "read_lerobot.py: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let meta: serde_json::Value =
        serde_json::from_slice(&std::fs::read(back.join("meta.json")).unwrap()).unwrap();
    assert_eq!(meta["codebase_version"], "v3.0");
    let ds = Dataset::open(&ds_dir).unwrap();
    let total: usize = ds
        .episodes()
        .iter()
        .map(|e| e.meta.num_steps as usize)
        .sum();
    assert_eq!(meta["total_frames"], total);
    let state = f32s(&read_bin(&back, "observation.state"));
    let action = f32s(&read_bin(&back, "action"));
    let episode = i64s(&read_bin(&back, "episode_index"));
    let frame_index = i64s(&read_bin(&back, "frame_index"));
    let frames = read_bin(&back, "observation.images.corner");
    let info0 = &ds.episodes()[0].meta.info;
    let (pd, ad) = (
        info0.proprio.as_ref().unwrap().dim(),
        info0.action.as_ref().unwrap().dim(),
    );
    assert_eq!(
        meta["features"]["observation.state"],
        serde_json::json!(info0.proprio.as_ref().unwrap().names)
    );
    let fb = info0.cameras[0].frame_bytes();
    let mut row = 0usize;
    let (mut abs_sum, mut count, mut own, mut shifted) = (0u64, 0u64, 0u64, 0u64);
    for (e, entry) in ds.episodes().iter().enumerate() {
        let data = heetr_data::EpisodeReader::open(ds_dir.join(&entry.file))
            .unwrap()
            .decode()
            .unwrap();
        for t in 0..data.num_steps() {
            assert_eq!((episode[row], frame_index[row]), (e as i64, t as i64));
            assert_eq!(
                meta["tasks"][row], entry.meta.info.task,
                "task of row {row}"
            );
            let p = &data.proprio.as_ref().unwrap()[t * pd..(t + 1) * pd];
            assert_eq!(
                &state[row * pd..(row + 1) * pd],
                p,
                "state of episode {e} step {t}"
            );
            let a = &data.action.as_ref().unwrap()[t * ad..(t + 1) * ad];
            assert_eq!(
                &action[row * ad..(row + 1) * ad],
                a,
                "action of episode {e} step {t}"
            );
            let got = &frames[row * fb..(row + 1) * fb];
            let d = abs_diff(got, data.frame(0, t));
            assert!(
                d as f64 / (fb as f64) < 10.0,
                "episode {e} step {t}: mean abs pixel error {:.2}",
                d as f64 / fb as f64
            );
            // alignment: each decoded frame is closer to its own step than to the next one
            if t + 1 < data.num_steps() {
                own += d;
                shifted += abs_diff(got, data.frame(0, t + 1));
            }
            abs_sum += d;
            count += fb as u64;
            row += 1;
        }
    }
    let mean = abs_sum as f64 / count as f64;
    eprintln!(
        "frames: mean abs error {mean:.3} (0..255) over {row} frames, h264 crf 18; against the next step's frame {:.3}",
        shifted as f64 / count as f64
    );
    // yuv420p alone costs about 2.6 on these frames (measured with --crf 0)
    assert!(mean < 6.0, "mean abs pixel error {mean}");
    assert!(own < shifted, "frames are shifted: {own} >= {shifted}");
}

fn abs_diff(a: &[u8], b: &[u8]) -> u64 {
    a.iter()
        .zip(b)
        .map(|(&x, &y)| (x as i32 - y as i32).unsigned_abs() as u64)
        .sum()
}

#[test]
fn export_errors_are_one_line_and_leave_nothing() {
    if venv_python_with("av").is_none() {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let ds_dir = fixture(tmp.path());
    let taken = tmp.path().join("taken");
    std::fs::create_dir_all(&taken).unwrap();
    std::fs::write(taken.join("x"), b"").unwrap();
    let o = export(&ds_dir, &taken, &[]);
    fails(&o, &["already exists", "pass a new --out"]);
    let out = tmp.path().join("out");
    let o = export(&ds_dir, &out, &["--codec", "vp9"]);
    fails(&o, &["--codec vp9", "av1"]);
    let o = export(&tmp.path().join("nope"), &out, &[]);
    fails(&o, &["no such dataset directory"]);
    assert!(!out.exists());
}

/// `heetr export lerobot` of `dir` into `out` in a process group of its own, so that a signal
/// can reach it and its Python writer together, as Ctrl-C in a terminal does.
fn spawn_export(dir: &Path, out: &Path) -> std::process::Child {
    use std::os::unix::process::CommandExt;
    common::heetr_cmd()
        .args(["export", "lerobot", dir.to_str().unwrap(), "--out"])
        .arg(out)
        .process_group(0)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("spawn heetr export")
}

/// Waits (up to 120 s) until the export's hidden build directory exists: it is writing.
fn wait_for_writing(child: &mut std::process::Child, partial: &Path) {
    let what = format!("{} was written", partial.display());
    common::wait_until(child, 120, &what, || {
        partial.join("meta/info.json").exists() || partial.join("videos").exists()
    });
}

/// `heetr export lerobot DATASET --out OUT EXTRA...`.
fn export(dataset: &Path, out: &Path, extra: &[&str]) -> std::process::Output {
    let mut a = vec![
        "export",
        "lerobot",
        dataset.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    a.extend_from_slice(extra);
    heetr(&a)
}

#[test]
fn sigint_and_sigterm_stop_an_export_and_leave_nothing_and_a_rerun_starts_fresh() {
    if venv_python_with("av").is_none() {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    // 60 episodes of 96x96 frames, AV1 (the default codec): seconds to export, so it is caught
    // part way
    let ds_dir = tmp.path().join("ds");
    heetr_train::synthetic::write_dataset(
        &ds_dir,
        &heetr_train::synthetic::SyntheticSpec {
            episodes: 60,
            min_steps: 60,
            max_steps: 80,
            image: 96,
            ..Default::default()
        },
    )
    .unwrap();
    let out = tmp.path().join("exports/ds-lerobot");
    let partial = tmp.path().join("exports/.ds-lerobot.partial");

    // Ctrl-C: SIGINT to the whole group, the Python writer included
    let mut run = spawn_export(&ds_dir, &out);
    wait_for_writing(&mut run, &partial);
    common::kill("-INT", &format!("-{}", run.id()));
    let o = run.wait_with_output().unwrap();
    let err = common::stderr(&o);
    assert_eq!(o.status.code(), Some(130), "{err}");
    let line = err
        .lines()
        .find(|l| l.contains("stopped by SIGINT: export abandoned after "))
        .unwrap_or_else(|| panic!("{err}"));
    assert!(
        line.contains(" of 60 episodes; nothing was written to ")
            && line.contains(&format!(
                "(the build directory {} was removed); rerun the same command to export from the start",
                partial.display()
            )),
        "{line}"
    );
    assert!(!line.contains("after 60 of"), "{line}");
    assert!(!out.exists() && !partial.exists(), "{err}");
    // nothing at all: the export's lock directory went with it
    let left = std::fs::read_dir(tmp.path().join("exports"))
        .unwrap()
        .count();
    assert_eq!(left, 0, "{err}");

    // SIGTERM to heetr alone (the writer gets EOF): 143, nothing left either
    let mut run = spawn_export(&ds_dir, &out);
    wait_for_writing(&mut run, &partial);
    common::kill("-TERM", &run.id().to_string());
    let o = run.wait_with_output().unwrap();
    let err = common::stderr(&o);
    assert_eq!(o.status.code(), Some(143), "{err}");
    assert!(
        err.contains("stopped by SIGTERM: export abandoned after "),
        "{err}"
    );
    assert!(!out.exists() && !partial.exists(), "{err}");

    // what a kill -9 leaves (a build directory): the rerun removes it, says so, exports whole
    std::fs::create_dir_all(partial.join("data")).unwrap();
    std::fs::write(
        partial.join("data/stale.parquet"),
        b"left by a killed export",
    )
    .unwrap();
    let o = export(&ds_dir, &out, &["--codec", "h264"]);
    let stdout = ok(&o);
    assert!(
        common::stderr(&o).contains(&format!(
            "removing {} left by an interrupted export; exporting from the start",
            partial.display()
        )),
        "{}",
        common::stderr(&o)
    );
    assert!(
        stdout.contains("LeRobot v3.0 dataset, 60 episodes"),
        "{stdout}"
    );
    assert!(!out.join("data/stale.parquet").exists() && !partial.exists());
}

/// One export per `--out`: while another process holds it (here this test, through the lock
/// an export takes on the hidden `.OUT.lock` beside `--out`), an export to it stops at once,
/// names the holder and leaves the other's build directory alone; once free, it exports, and
/// the lock directory goes with it.
#[test]
fn a_second_export_to_the_same_out_is_refused_and_names_the_holder() {
    if venv_python_with("av").is_none() {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let ds_dir = fixture(tmp.path());
    let out = tmp.path().join("lerobot/door-lock");
    let lock_dir = tmp.path().join("lerobot/.door-lock.lock");
    let partial = tmp.path().join("lerobot/.door-lock.partial");
    let lock = heetr_data::DatasetLock::acquire(&lock_dir).unwrap();
    // the holder's build directory, part way
    std::fs::create_dir_all(partial.join("meta")).unwrap();
    std::fs::write(partial.join("meta/info.json"), b"{}").unwrap();
    let o = export(&ds_dir, &out, &["--codec", "h264"]);
    fails(
        &o,
        &[
            &format!("{} is being exported by another process", out.display()),
            &format!("pid {} on ", std::process::id()),
            "pass another --out",
        ],
    );
    assert!(!out.exists());
    assert_eq!(
        std::fs::read(partial.join("meta/info.json")).unwrap(),
        b"{}"
    );
    drop(lock);
    // free: the leftover is the interrupted export's, removed; the export runs whole
    let o = export(&ds_dir, &out, &["--codec", "h264"]);
    let stdout = ok(&o);
    assert!(
        stdout.contains("LeRobot v3.0 dataset, 2 episodes"),
        "{stdout}"
    );
    assert!(out.join("meta/info.json").is_file());
    assert!(!partial.exists() && !lock_dir.exists());
    let names: Vec<String> = std::fs::read_dir(tmp.path().join("lerobot"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
        .collect();
    assert_eq!(names, ["door-lock"]);
}
