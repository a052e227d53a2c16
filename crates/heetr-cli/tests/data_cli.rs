//! `heetr data` end to end on datasets the test writes itself, and on the committed fixture
//! (`data/fixtures/metaworld`).

mod common;

use std::path::Path;

use common::{heetr, text};
use heetr_data::fixtures::{camera, info, write_episode};

fn fixture(dir: &Path) {
    for i in 0..3 {
        let inf = info(
            &format!("ms{i}"),
            "door-lock-v3",
            vec![camera("corner", 16, 16)],
            8,
            4,
        );
        write_episode(
            &dir.join(format!("ms{i}.mcap")),
            inf,
            20 + i,
            i as u32,
            Some(15),
        )
        .unwrap();
    }
    let md = info("md0", "reach-v3", vec![camera("corner", 16, 16)], 0, 0);
    write_episode(&dir.join("md0.mcap"), md, 30, 9, None).unwrap();
}

#[test]
fn info_validate_index_preview_on_a_generated_dataset() {
    let d = tempfile::tempdir().unwrap();
    fixture(d.path());
    let dir = d.path().to_str().unwrap();

    let o = heetr(&["data", "info", dir]);
    assert!(o.status.success(), "{}", text(&o));
    let t = text(&o);
    assert!(t.contains("episodes    4 (3 MS, 1 MD)"), "{t}");
    assert!(
        t.contains("door-lock-v3 (3)") && t.contains("reach-v3 (1)"),
        "{t}"
    );

    let o = heetr(&["data", "info", dir, "--json"]);
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(j["episodes"], 4);
    assert_eq!(j["steps"], 20 + 21 + 22 + 30);
    assert_eq!(j["presence"]["action"], 3);
    assert_eq!(j["presence"]["video"], 4);

    let ep = d.path().join("ms1.mcap");
    let o = heetr(&["data", "info", ep.to_str().unwrap()]);
    assert!(text(&o).contains("first at step 15"), "{}", text(&o));

    let o = heetr(&["data", "validate", dir]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("checked 4 file(s): all valid"));

    let o = heetr(&["data", "index", dir]);
    assert!(
        o.status.success() && d.path().join("manifest.json").exists(),
        "{}",
        text(&o)
    );

    let png = d.path().join("sheet.png");
    let o = heetr(&[
        "data",
        "preview",
        ep.to_str().unwrap(),
        "--out",
        png.to_str().unwrap(),
        "--every",
        "5",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(&bytes[1..4], b"PNG");
}

#[test]
fn validate_reports_each_bad_file_and_exits_1_without_touching_data() {
    let d = tempfile::tempdir().unwrap();
    fixture(d.path());
    let bad = d.path().join("ms2.mcap");
    let bytes = std::fs::read(&bad).unwrap();
    std::fs::write(&bad, &bytes[..bytes.len() - 100]).unwrap();
    std::fs::write(d.path().join("junk.mcap"), b"not mcap at all").unwrap();
    let before: Vec<_> = std::fs::read_dir(d.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    let o = heetr(&["data", "validate", d.path().to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    let t = text(&o);
    assert!(t.contains("ms2.mcap: ") && t.contains("truncated"), "{t}");
    assert!(
        t.contains("junk.mcap: ") && t.contains("wrong magic"),
        "{t}"
    );
    assert!(t.contains("2 problem(s)"), "{t}");
    let after: Vec<_> = std::fs::read_dir(d.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(before, after, "validate must not write anything");
}

#[test]
fn user_errors_are_one_clear_line_and_exit_2() {
    let d = tempfile::tempdir().unwrap();
    let missing = d.path().join("nowhere");
    for args in [
        vec!["data", "info", missing.to_str().unwrap()],
        vec!["data", "validate", missing.to_str().unwrap()],
        vec!["data", "info", d.path().to_str().unwrap()],
        vec![
            "data",
            "preview",
            missing.to_str().unwrap(),
            "--out",
            "x.png",
        ],
    ] {
        let o = heetr(&args);
        let t = text(&o);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {t}");
        assert!(
            t.starts_with("error: ") && !t.contains("panicked") && !t.contains("RUST_BACKTRACE"),
            "{args:?}: {t}"
        );
    }
    let t = text(&heetr(&["data", "info", d.path().to_str().unwrap()]));
    assert!(t.contains("holds no episode files"), "{t}");
}

/// The committed fixture (`data/fixtures/metaworld`, data/README.md): real collected episodes,
/// read here without Python. The files are copied first, so the test writes nothing into the
/// repository (a manifest records mtimes, and a checkout changes them).
#[test]
fn the_committed_fixture_is_real_valid_data() {
    let src = common::repo_root().join("data/fixtures/metaworld");
    let d = tempfile::tempdir().unwrap();
    for name in ["door-lock", "door-unlock-video"] {
        let to = d.path().join(name);
        std::fs::create_dir(&to).unwrap();
        for f in common::episodes(&src.join(name)) {
            std::fs::copy(&f, to.join(f.file_name().unwrap())).unwrap();
        }
    }
    let ms = d.path().join("door-lock");
    let md = d.path().join("door-unlock-video");

    for (dir, n) in [(&ms, 2), (&md, 1)] {
        let o = heetr(&["data", "validate", dir.to_str().unwrap()]);
        assert!(o.status.success(), "{}", text(&o));
        let want = format!("checked {n} file(s): all valid");
        assert!(text(&o).contains(&want), "{}", text(&o));
    }

    let info = |dir: &Path| -> serde_json::Value {
        let o = heetr(&["data", "info", dir.to_str().unwrap(), "--json"]);
        assert!(o.status.success(), "{}", text(&o));
        serde_json::from_slice(&o.stdout).unwrap()
    };
    let j = info(&ms);
    assert_eq!(
        (j["episodes"].as_u64(), j["steps"].as_u64()),
        (Some(2), Some(74 + 127))
    );
    assert_eq!(j["presence"]["action"], 2);
    assert_eq!(j["presence"]["proprio"], 2);
    let j = info(&md);
    assert_eq!(
        (j["episodes"].as_u64(), j["steps"].as_u64()),
        (Some(1), Some(51))
    );
    assert_eq!(
        (
            j["presence"]["video"].as_u64(),
            j["presence"]["action"].as_u64()
        ),
        (Some(1), Some(0))
    );

    let t = text(&heetr(&["data", "info", ms.to_str().unwrap()]));
    for want in [
        "episodes    2 (2 MS, 0 MD)",
        "camera      corner 84x84 primary",
        "door-lock-v3 (2)",
        "metaworld 3.1.1",
    ] {
        assert!(t.contains(want), "{want:?} not in\n{t}");
    }

    let png = d.path().join("sheet.png");
    let ep = ms.join("door-lock-v3_train_00000.mcap");
    let o = heetr(&[
        "data",
        "preview",
        ep.to_str().unwrap(),
        "--out",
        png.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(&std::fs::read(&png).unwrap()[1..4], b"PNG");
}
