mod common;

use common::*;
use heetr_data::*;

#[test]
fn ms_episode_round_trips_bit_for_bit() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("ep.mcap");
    let mut inf = ms_info("ep0");
    inf.cameras.push(CameraSpec {
        role: CameraRole::Wrist,
        ..camera("wrist", 8, 8)
    });
    let written = write_episode(&path, inf.clone(), 40, 5, Some(30));
    let r = EpisodeReader::open(&path).unwrap();
    assert_eq!(r.meta(), &written);
    assert_eq!(r.meta().info, inf);
    assert_eq!(
        r.meta().has,
        Presence {
            video: true,
            proprio: true,
            action: true
        }
    );
    let d = r.decode().unwrap();
    for (c, cam) in inf.cameras.iter().enumerate() {
        for t in [0, 17, 39] {
            let expect: Vec<u8> = (0..cam.frame_bytes()).map(|i| pixel(5, c, t, i)).collect();
            assert_eq!(d.frame(c, t), expect.as_slice(), "camera {c} step {t}");
        }
    }
    let p = d.proprio.as_ref().unwrap();
    let a = d.action.as_ref().unwrap();
    assert_eq!(p.len(), 40 * 8);
    assert_eq!(p[13 * 8 + 2], value(5, 13, 2));
    assert_eq!(a[39 * 4 + 3], -value(5, 39, 3));
    let low = r.read_lowdim().unwrap();
    assert_eq!(low.proprio.as_ref(), Some(p));
    assert_eq!(low.action.as_ref(), Some(a));
}

#[test]
fn md_episode_has_no_proprio_or_action_channels_at_all() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("md.mcap");
    write_episode(&path, md_info("md0"), 10, 1, None);
    let bytes = std::fs::read(&path).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let topics: Vec<&str> = summary
        .channels
        .values()
        .map(|c| c.topic.as_str())
        .collect();
    assert!(
        !topics.contains(&PROPRIO_TOPIC) && !topics.contains(&ACTION_TOPIC),
        "{topics:?}"
    );
    let r = EpisodeReader::open(&path).unwrap();
    assert_eq!(
        r.meta().has,
        Presence {
            video: true,
            proprio: false,
            action: false
        }
    );
    assert!(!r.meta().has.is_ms());
    let d = r.decode().unwrap();
    assert!(d.proprio.is_none() && d.action.is_none());
}

#[test]
fn low_dim_topics_live_in_chunks_without_images() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("ep.mcap");
    // Big enough frames for several image chunks.
    let inf = info("ep", "t", vec![camera("corner", 84, 84)], 8, 4);
    write_episode(&path, inf, 120, 2, Some(100));
    let bytes = std::fs::read(&path).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let topic = |id: &u16| summary.channels[id].topic.clone();
    let mut lowdim_chunks = 0;
    for chunk in &summary.chunk_indexes {
        let topics: Vec<String> = chunk.message_index_offsets.keys().map(topic).collect();
        let has_low = topics
            .iter()
            .any(|t| t == PROPRIO_TOPIC || t == ACTION_TOPIC);
        let has_img = topics
            .iter()
            .any(|t| t.starts_with("/camera/") || t.starts_with("/goal/"));
        assert!(
            !(has_low && has_img),
            "a chunk mixes low-dim and image topics: {topics:?}"
        );
        lowdim_chunks += has_low as usize;
        assert_eq!(chunk.compression, "zstd");
        assert!(
            chunk.uncompressed_size <= CHUNK_SIZE + 64 * 1024,
            "chunk too big: {}",
            chunk.uncompressed_size
        );
    }
    assert!(summary.chunk_indexes.len() > 3);
    assert_eq!(lowdim_chunks, 1);

    // Corrupt every image chunk: low-dim reads must not notice, full decode must.
    let mut broken = bytes.clone();
    for chunk in &summary.chunk_indexes {
        let topics: Vec<String> = chunk.message_index_offsets.keys().map(topic).collect();
        if topics.iter().any(|t| t.starts_with("/camera/")) {
            let mid = (chunk.chunk_start_offset + chunk.chunk_length / 2) as usize;
            for b in &mut broken[mid..mid + 64] {
                *b ^= 0x5a;
            }
        }
    }
    let bad = dir.path().join("bad.mcap");
    std::fs::write(&bad, &broken).unwrap();
    let r = EpisodeReader::open(&bad).unwrap();
    assert!(r.read_lowdim().is_ok());
    assert!(r.decode().is_err());
}

#[test]
fn goal_image_is_stored_and_used() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("g.mcap");
    let inf = ms_info("g");
    let mut w = EpisodeWriter::create(&path, inf.clone()).unwrap();
    let n = inf.cameras[0].frame_bytes();
    for t in 0..5u8 {
        let f = vec![t; n];
        w.push(Step {
            images: &[&f],
            proprio: Some(&[0.0; 8]),
            action: Some(&[0.0; 4]),
        })
        .unwrap();
    }
    w.set_goal(0, &vec![200u8; n]).unwrap();
    assert!(w.set_goal(1, &vec![0u8; n]).is_err());
    assert!(w.set_goal(0, &[1, 2, 3]).is_err());
    w.finish(true, Some(3)).unwrap();
    let d = EpisodeReader::open(&path).unwrap().decode().unwrap();
    assert_eq!(d.goals[0].as_deref(), Some(vec![200u8; n].as_slice()));
    assert_eq!(sampler::goal_frame(&d, 0)[0], 200);
}

#[test]
fn writer_is_atomic_and_rejects_bad_steps() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("ep.mcap");
    let inf = ms_info("x");
    let n = inf.cameras[0].frame_bytes();
    let f = vec![0u8; n];
    {
        let mut w = EpisodeWriter::create(&path, inf.clone()).unwrap();
        w.push(Step {
            images: &[&f],
            proprio: Some(&[0.0; 8]),
            action: Some(&[0.0; 4]),
        })
        .unwrap();
        // Mid-episode nothing under the final name.
        assert!(!path.exists());
        let e = w
            .push(Step {
                images: &[&f],
                proprio: Some(&[0.0; 7]),
                action: Some(&[0.0; 4]),
            })
            .unwrap_err();
        assert!(
            e.to_string().contains("proprio has 7 values, expected 8"),
            "{e}"
        );
        let e = w
            .push(Step {
                images: &[&f],
                proprio: Some(&[f32::NAN; 8]),
                action: Some(&[0.0; 4]),
            })
            .unwrap_err();
        assert!(e.to_string().contains("not finite"), "{e}");
        let e = w
            .push(Step {
                images: &[&f[..10]],
                proprio: Some(&[0.0; 8]),
                action: Some(&[0.0; 4]),
            })
            .unwrap_err();
        assert!(e.to_string().contains("expected 12x16x3"), "{e}");
        let e = w
            .push(Step {
                images: &[&f],
                proprio: Some(&[0.0; 8]),
                action: None,
            })
            .unwrap_err();
        assert!(e.to_string().contains("action is declared"), "{e}");
        // Dropped without finish: a crash mid-episode.
    }
    let left: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
    assert!(
        left.is_empty(),
        "a dropped writer left files behind: {left:?}"
    );

    let mut bad = ms_info("y");
    bad.cameras.push(camera("corner", 4, 4));
    assert!(EpisodeWriter::create(&path, bad)
        .unwrap_err()
        .to_string()
        .contains("listed twice"));
    let mut bad = ms_info("y");
    bad.cameras[0].name = "a/b".into();
    assert!(EpisodeWriter::create(&path, bad).is_err());
    let w = EpisodeWriter::create(&path, ms_info("z")).unwrap();
    assert!(w
        .finish(false, None)
        .unwrap_err()
        .to_string()
        .contains("at least one step"));
    assert!(!path.exists());
}
