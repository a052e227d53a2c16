//! `heetr_train::score`: the losses of a checkpoint on datasets, and the copy yardstick that makes
//! its video loss compare across models.

mod common;

use common::*;
use heetr_core::{Device, Heetr};
use heetr_data::sampler::GoalSource;
use heetr_data::{fixtures, EpisodeWriter, Step};
use heetr_train::score::{score, ScoreSpec};
use heetr_train::Mode;

fn spec() -> ScoreSpec {
    ScoreSpec {
        windows: 20,
        batch_size: 8,
        k: 1,
        seed: 3,
        goal: GoalSource::SameEpisode,
    }
}

fn trained(f: &Fixture) -> Heetr {
    let out = f.path("run");
    train(&request(
        Mode::Pretrain,
        Some(f.config("c.toml", &f.tiny())),
        out.clone(),
        &["train.steps=8"],
    ));
    let ckpt = heetr_train::run_dir::resolve_init(&out).unwrap();
    Heetr::load(ckpt, &Device::default()).unwrap()
}

#[test]
fn scores_each_modality_the_data_has_and_repeats_exactly() {
    let _g = serial();
    let f = Fixture::new();
    let m = trained(&f);
    let ms = score(&m, "ms", f.path("ms"), &spec()).unwrap();
    let md = score(&m, "md", f.path("md"), &spec()).unwrap();
    assert_eq!((ms.windows, ms.episodes), (24, 6), "3 batches of 8");
    assert!(ms.action.unwrap() > 0.0 && ms.action_steps > 0);
    assert!(
        md.action.is_none() && md.action_steps == 0,
        "video-only: no L_A"
    );
    for s in [&ms, &md] {
        let (v, c) = (s.video.unwrap(), s.video_copy.unwrap());
        assert!(v > 0.0 && c > 0.0 && s.video_steps > 0, "{s:?}");
        assert!((s.video_ratio.unwrap() - v / c).abs() < 1e-12);
    }
    let again = score(&m, "ms", f.path("ms"), &spec()).unwrap();
    assert_eq!(
        (again.action, again.video, again.video_copy),
        (ms.action, ms.video, ms.video_copy)
    );
    let other = score(&m, "ms", f.path("ms"), &ScoreSpec { seed: 4, ..spec() }).unwrap();
    assert_ne!(
        other.video_copy, ms.video_copy,
        "another seed, other windows"
    );
}

/// A camera that never moves: copying the current embedding is exact, so the yardstick is 0 and
/// the ratio is undefined rather than infinite.
#[test]
fn the_copy_yardstick_is_zero_on_a_still_video() {
    let _g = serial();
    let f = Fixture::new();
    let m = trained(&f);
    let dir = f.path("still");
    std::fs::create_dir_all(&dir).unwrap();
    for e in 0..2 {
        let info = fixtures::info(
            &format!("ep{e}"),
            "still",
            vec![fixtures::camera("corner", 16, 16)],
            0,
            0,
        );
        let mut w = EpisodeWriter::create(dir.join(format!("ep{e}.mcap")), info).unwrap();
        let frame = vec![90u8 + 40 * e as u8; 16 * 16 * 3];
        for _ in 0..12 {
            let images: Vec<&[u8]> = vec![frame.as_slice()];
            w.push(Step {
                images: &images,
                proprio: None,
                action: None,
            })
            .unwrap();
        }
        w.finish(true, None).unwrap();
    }
    let s = score(&m, "still", dir, &spec()).unwrap();
    assert_eq!(s.video_copy, Some(0.0));
    assert!(s.video.unwrap() > 0.0, "the model does not predict exactly");
    assert_eq!(s.video_ratio, None);
}

#[test]
fn bad_data_says_which_and_why() {
    let _g = serial();
    let f = Fixture::new();
    let m = trained(&f);
    let e = score(&m, "gone", f.path("nope"), &spec())
        .unwrap_err()
        .to_string();
    assert!(e.contains("nope"), "{e}");
    let wide = f.path("wide");
    heetr_train::synthetic::write_dataset(
        &wide,
        &heetr_train::synthetic::SyntheticSpec {
            cameras: vec!["wrist".into()],
            ..Default::default()
        },
    )
    .unwrap();
    let e = score(&m, "wide", wide, &spec()).unwrap_err().to_string();
    assert!(e.contains("corner") && e.contains("wrist"), "{e}");
}
