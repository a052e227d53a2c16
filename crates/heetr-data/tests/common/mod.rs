//! Synthetic episodes for the tests, plus a rewriter that makes broken files on purpose.
#![allow(dead_code, unused_imports)]

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

use heetr_data::*;

pub use heetr_data::fixtures::{camera, info, pixel, value};

pub fn write_episode(
    path: &Path,
    info: EpisodeInfo,
    steps: usize,
    salt: u32,
    success_at: Option<u32>,
) -> EpisodeMeta {
    heetr_data::fixtures::write_episode(path, info, steps, salt, success_at).unwrap()
}

pub fn ms_info(id: &str) -> EpisodeInfo {
    info(id, "door-lock-v3", vec![camera("corner", 12, 16)], 8, 4)
}

pub fn md_info(id: &str) -> EpisodeInfo {
    info(id, "reach-v3", vec![camera("corner", 12, 16)], 0, 0)
}

/// Copies an MCAP file through the official writer, letting the test change the metadata record,
/// drop topics or change payloads. `edit_msg` returns None to drop a message.
pub fn rewrite(
    src: &Path,
    dst: &Path,
    edit_meta: impl Fn(&mut BTreeMap<String, String>),
    edit_msg: impl Fn(&str, u32, &[u8]) -> Option<Vec<u8>>,
) {
    let bytes = std::fs::read(src).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let mut w = mcap::WriteOptions::new()
        .create(BufWriter::new(File::create(dst).unwrap()))
        .unwrap();
    for msg in mcap::MessageStream::new(&bytes).unwrap() {
        let msg = msg.unwrap();
        if let Some(data) = edit_msg(&msg.channel.topic, msg.sequence, &msg.data) {
            w.write(&mcap::Message {
                data: Cow::Owned(data),
                ..msg
            })
            .unwrap();
        }
    }
    for idx in &summary.metadata_indexes {
        let mut m = mcap::read::metadata(&bytes, idx).unwrap();
        edit_meta(&mut m.metadata);
        w.write_metadata(&m).unwrap();
    }
    w.finish().unwrap();
}
