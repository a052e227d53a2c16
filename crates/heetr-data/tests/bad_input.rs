//! Every kind of broken input gives one clear error naming the file and the problem.
mod common;

use common::*;
use heetr_data::*;
use std::path::{Path, PathBuf};

fn good(dir: &Path, name: &str) -> PathBuf {
    let p = dir.join(name);
    write_episode(&p, ms_info(name), 20, 1, Some(15));
    p
}

fn open_err(p: &Path) -> String {
    let e = EpisodeReader::open(p)
        .err()
        .expect("open should fail")
        .to_string();
    assert!(
        e.contains(&p.display().to_string()),
        "message does not name the file: {e}"
    );
    e
}

#[test]
fn truncated_file() {
    let d = tempfile::tempdir().unwrap();
    let p = good(d.path(), "a.mcap");
    let bytes = std::fs::read(&p).unwrap();
    std::fs::write(&p, &bytes[..bytes.len() / 2]).unwrap();
    assert!(open_err(&p).contains("truncated"));
}

#[test]
fn wrong_magic_and_empty_file() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("x.mcap");
    std::fs::write(&p, b"PK\x03\x04 this is a zip file, not mcap").unwrap();
    assert!(open_err(&p).contains("wrong magic"));
    std::fs::write(&p, b"").unwrap();
    assert!(open_err(&p).contains("empty"));
}

#[test]
fn missing_metadata_record() {
    let d = tempfile::tempdir().unwrap();
    let src = good(d.path(), "a.mcap");
    let dst = d.path().join("b.mcap");
    // An MCAP file from another tool: same messages, no heetr.episode record.
    let bytes = std::fs::read(&src).unwrap();
    let mut w = mcap::WriteOptions::new()
        .create(std::io::BufWriter::new(
            std::fs::File::create(&dst).unwrap(),
        ))
        .unwrap();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        w.write(&m.unwrap()).unwrap();
    }
    w.finish().unwrap();
    drop(w);
    assert!(open_err(&dst).contains("no `heetr.episode` metadata"));
}

#[test]
fn lying_presence_flags() {
    let d = tempfile::tempdir().unwrap();
    let src = good(d.path(), "a.mcap");
    // Claims actions but the action messages were stripped.
    let dst = d.path().join("b.mcap");
    rewrite(
        &src,
        &dst,
        |_| {},
        |topic, _, data| (topic != ACTION_TOPIC).then(|| data.to_vec()),
    );
    let e = open_err(&dst);
    assert!(
        e.contains("has.action") && e.contains("says true") && e.contains("0 message"),
        "{e}"
    );
    // Claims no proprio while the record still declares its shape.
    let dst2 = d.path().join("c.mcap");
    rewrite(
        &src,
        &dst2,
        |m| {
            m.insert("has.proprio".into(), "false".into());
        },
        |_, _, data| Some(data.to_vec()),
    );
    assert!(open_err(&dst2).contains("has.proprio"));
    // Claims no proprio, no proprio shape, but proprio messages are in the file.
    let dst3 = d.path().join("d.mcap");
    rewrite(
        &src,
        &dst3,
        |m| {
            m.insert("has.proprio".into(), "false".into());
            m.remove("proprio.dim");
            m.remove("proprio.names");
        },
        |_, _, data| Some(data.to_vec()),
    );
    let e = open_err(&dst3);
    assert!(
        e.contains("has.proprio") && e.contains("says false") && e.contains("20 message"),
        "{e}"
    );
}

#[test]
fn missing_step_and_wrong_counts() {
    let d = tempfile::tempdir().unwrap();
    let src = good(d.path(), "a.mcap");
    let dst = d.path().join("b.mcap");
    rewrite(
        &src,
        &dst,
        |_| {},
        |topic, seq, data| (!(topic == PROPRIO_TOPIC && seq == 7)).then(|| data.to_vec()),
    );
    let e = open_err(&dst);
    assert!(
        e.contains("/proprio has 19 messages but the episode has 20 steps"),
        "{e}"
    );
}

#[test]
fn nan_values_are_caught_on_decode() {
    let d = tempfile::tempdir().unwrap();
    let src = good(d.path(), "a.mcap");
    let dst = d.path().join("b.mcap");
    rewrite(
        &src,
        &dst,
        |_| {},
        |topic, seq, data| {
            if topic == ACTION_TOPIC && seq == 4 {
                let mut v: FloatVector = prost::Message::decode(data).unwrap();
                v.data[1] = f32::NAN;
                Some(prost::Message::encode_to_vec(&v))
            } else {
                Some(data.to_vec())
            }
        },
    );
    let e = EpisodeReader::open(&dst)
        .unwrap()
        .decode()
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("/action at step 4") && e.contains("not finite"),
        "{e}"
    );
    let report = validate::validate_path(&dst).unwrap();
    assert_eq!(report.problems.len(), 1);
    assert!(report.problems[0].reason.contains("not finite"));
}

#[test]
fn mismatched_dims_in_payload_and_metadata() {
    let d = tempfile::tempdir().unwrap();
    let src = good(d.path(), "a.mcap");
    let dst = d.path().join("b.mcap");
    rewrite(
        &src,
        &dst,
        |m| {
            m.insert("action.dim".into(), "5".into());
        },
        |_, _, data| Some(data.to_vec()),
    );
    assert!(open_err(&dst).contains("action.names"));
    let dst2 = d.path().join("c.mcap");
    rewrite(
        &src,
        &dst2,
        |m| {
            m.insert("camera.corner.shape".into(), "12x17x3".into());
        },
        |_, _, data| Some(data.to_vec()),
    );
    let e = EpisodeReader::open(&dst2)
        .unwrap()
        .decode()
        .unwrap_err()
        .to_string();
    assert!(e.contains("the metadata says 12x17 rgb8"), "{e}");
    let dst3 = d.path().join("e.mcap");
    rewrite(
        &src,
        &dst3,
        |m| {
            m.insert("schema_version".into(), "99".into());
        },
        |_, _, data| Some(data.to_vec()),
    );
    assert!(open_err(&dst3).contains("schema version 99"));
    let dst4 = d.path().join("f.mcap");
    rewrite(
        &src,
        &dst4,
        |m| {
            m.insert("num_steps".into(), "twenty".into());
        },
        |_, _, data| Some(data.to_vec()),
    );
    assert!(open_err(&dst4).contains("`num_steps`: `twenty` is not a valid number"));
}

#[test]
fn corrupted_chunk_fails_crc_validation() {
    let d = tempfile::tempdir().unwrap();
    let p = good(d.path(), "a.mcap");
    let mut bytes = std::fs::read(&p).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let c = &summary.chunk_indexes[0];
    let at = (c.chunk_start_offset + c.chunk_length - 20) as usize;
    bytes[at] ^= 0xff;
    std::fs::write(&p, &bytes).unwrap();
    let report = validate::validate_path(&p).unwrap();
    assert_eq!(report.problems.len(), 1, "{:?}", report.problems);
}

#[test]
fn dataset_errors_name_the_directory() {
    let d = tempfile::tempdir().unwrap();
    let e = Dataset::open(d.path()).unwrap_err().to_string();
    assert!(e.contains("holds no episode files"), "{e}");
    let missing = d.path().join("nope");
    let e = Dataset::open(&missing).unwrap_err().to_string();
    assert!(e.contains("nope") && e.contains("does not exist"), "{e}");
    let f = good(d.path(), "a.mcap");
    assert!(Dataset::open(&f)
        .unwrap_err()
        .to_string()
        .contains("is a file"));
    // One broken file in a dataset: opening names it.
    std::fs::write(d.path().join("b.mcap"), b"junk").unwrap();
    let e = Dataset::open(d.path()).unwrap_err().to_string();
    assert!(e.contains("b.mcap"), "{e}");
}

#[test]
fn dims_must_agree_across_a_dataset() {
    let d = tempfile::tempdir().unwrap();
    good(d.path(), "a.mcap");
    write_episode(
        &d.path().join("b.mcap"),
        info("b", "door-lock-v3", vec![camera("corner", 12, 16)], 9, 4),
        10,
        2,
        None,
    );
    let ds = Dataset::open(d.path()).unwrap();
    let e = sampler::dataset_shapes(&ds).unwrap_err().to_string();
    assert!(
        e.contains("proprio dims differ") && e.contains("a.mcap") && e.contains("b.mcap"),
        "{e}"
    );
    let report = validate::validate_path(d.path()).unwrap();
    assert_eq!(report.files_checked, 2);
    assert!(report
        .problems
        .iter()
        .any(|p| p.reason.contains("proprio dims differ")));
}
