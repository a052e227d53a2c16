mod common;

use std::sync::Arc;

use common::*;
use heetr_data::sampler::{GoalSource, Loader, SamplerConfig, WindowSampler};
use heetr_data::*;

/// Three episodes of lengths 10, 20, 40 of one task plus one of another.
fn dataset(dir: &std::path::Path) {
    for (i, len) in [10usize, 20, 40].into_iter().enumerate() {
        write_episode(
            &dir.join(format!("ep{i}.mcap")),
            ms_info(&format!("ep{i}")),
            len,
            i as u32,
            Some(len as u32 - 2),
        );
    }
    write_episode(
        &dir.join("ep3.mcap"),
        info("ep3", "box-close-v3", vec![camera("corner", 12, 16)], 8, 4),
        30,
        3,
        None,
    );
}

#[test]
fn manifest_is_built_reused_and_rebuilt_when_stale() {
    let d = tempfile::tempdir().unwrap();
    dataset(d.path());
    let (ds, s) = dataset::Dataset::open_reporting(d.path(), false).unwrap();
    assert_eq!(s, dataset::ManifestState::Rebuilt);
    assert_eq!(ds.len(), 4);
    assert!(d.path().join("manifest.json").exists());
    let (_, s) = Dataset::open_reporting(d.path(), false).unwrap();
    assert_eq!(s, dataset::ManifestState::Fresh);
    // Added file.
    write_episode(&d.path().join("ep4.mcap"), ms_info("ep4"), 5, 4, None);
    let (ds, s) = Dataset::open_reporting(d.path(), false).unwrap();
    assert_eq!((s, ds.len()), (dataset::ManifestState::Rebuilt, 5));
    // Removed file.
    std::fs::remove_file(d.path().join("ep4.mcap")).unwrap();
    let (ds, s) = Dataset::open_reporting(d.path(), false).unwrap();
    assert_eq!((s, ds.len()), (dataset::ManifestState::Rebuilt, 4));
    // Replaced file (size changes).
    write_episode(&d.path().join("ep0.mcap"), ms_info("ep0"), 12, 0, None);
    let (ds, s) = Dataset::open_reporting(d.path(), false).unwrap();
    assert_eq!(s, dataset::ManifestState::Rebuilt);
    assert_eq!(ds.episodes()[0].meta.num_steps, 12);
    // Writers' temp files are never episodes.
    std::fs::write(d.path().join(".ep9.mcap.123.tmp"), b"partial").unwrap();
    let (_, s) = Dataset::open_reporting(d.path(), false).unwrap();
    assert_eq!(s, dataset::ManifestState::Fresh);
}

#[test]
fn filters_select_shortest_random_and_tasks() {
    let d = tempfile::tempdir().unwrap();
    dataset(d.path());
    let ds = Dataset::open(d.path()).unwrap();
    let f = Filter {
        tasks: vec!["door-lock-v3".into()],
        shortest: Some(2),
        ..Default::default()
    };
    let short = ds.filter(&f).unwrap();
    let lens: Vec<u32> = short.episodes().iter().map(|e| e.meta.num_steps).collect();
    assert_eq!(lens, vec![10, 20]);
    let r = |seed| {
        ds.filter(&Filter {
            random: Some(2),
            random_seed: seed,
            ..Default::default()
        })
        .unwrap()
    };
    let names = |d: &Dataset| {
        d.episodes()
            .iter()
            .map(|e| e.file.clone())
            .collect::<Vec<_>>()
    };
    assert_eq!(names(&r(1)), names(&r(1)));
    assert_eq!(r(1).len(), 3, "2 of door-lock + the single box-close");
    let e = ds
        .filter(&Filter {
            tasks: vec!["nope".into()],
            ..Default::default()
        })
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("no episode of task `nope`") && e.contains("box-close-v3"),
        "{e}"
    );
    let ok = ds
        .filter(&Filter {
            only_successful: true,
            ..Default::default()
        })
        .unwrap();
    assert_eq!(ok.len(), 3);
}

fn sampler(dir: &std::path::Path, goal: GoalSource, seed: u64) -> WindowSampler {
    let ds = Dataset::open(dir).unwrap();
    let cfg = SamplerConfig {
        window: 16,
        batch_size: 8,
        goal,
        seed,
    };
    WindowSampler::new(&ds, cfg, Arc::new(EpisodeCache::new(1 << 30))).unwrap()
}

#[test]
fn windows_hold_the_right_steps_left_padded() {
    let d = tempfile::tempdir().unwrap();
    dataset(d.path());
    let s = sampler(d.path(), GoalSource::SameEpisode, 3);
    let ds = Dataset::open(d.path()).unwrap();
    let mut saw_pad = false;
    for b in 0..20 {
        let batch = s.batch(b).unwrap();
        let w = batch.window;
        for i in 0..batch.batch_size {
            let ep = batch.episode[i] as usize;
            let salt = ds.episodes()[ep].meta.info.episode_id[2..]
                .parse::<u32>()
                .unwrap();
            let end = batch.end[i] as usize;
            let start = end.saturating_sub(w);
            let pad = w - (end - start);
            saw_pad |= pad > 0;
            for k in 0..w {
                let valid = batch.valid[i * w + k];
                assert_eq!(valid, k >= pad, "padding must be on the left");
                let frame = &batch.frames[0][(i * w + k) * 576..(i * w + k + 1) * 576];
                let p = &batch.proprio[(i * w + k) * 8..(i * w + k + 1) * 8];
                if valid {
                    let t = start + k - pad;
                    assert_eq!(batch.timestep[i * w + k] as usize, t);
                    assert_eq!(frame[5], pixel(salt, 0, t, 5));
                    assert_eq!(p[3], value(salt, t, 3));
                    assert_eq!(batch.action[(i * w + k) * 4 + 1], -value(salt, t, 1));
                } else {
                    assert!(frame.iter().all(|&x| x == 0) && p.iter().all(|&x| x == 0.0));
                }
            }
            // Goal: first-success frame of the own episode, or the last frame without success.
            let m = &ds.episodes()[ep].meta;
            let gt = m
                .first_success_step
                .map_or(m.num_steps as usize - 1, |s| s as usize);
            assert_eq!(batch.goals[0][i * 576 + 7], pixel(salt, 0, gt, 7));
            assert_eq!(
                batch.present[i],
                Presence {
                    video: true,
                    proprio: true,
                    action: true
                }
            );
        }
    }
    assert!(saw_pad);
}

#[test]
fn sampling_is_deterministic_and_proportional_to_length() {
    let d = tempfile::tempdir().unwrap();
    dataset(d.path());
    let a = sampler(d.path(), GoalSource::SameEpisode, 11);
    let b = sampler(d.path(), GoalSource::SameEpisode, 11);
    let c = sampler(d.path(), GoalSource::SameEpisode, 12);
    assert_eq!(a.draw(5), b.draw(5));
    assert_ne!(a.draw(5), c.draw(5));
    assert!(a.batch(2).unwrap().frames == b.batch(2).unwrap().frames);
    let mut counts = [0usize; 4];
    let mut ends_at_1 = 0;
    for i in 0..2000 {
        for (ep, end, _) in a.draw(i) {
            counts[ep as usize] += 1;
            ends_at_1 += (end == 1) as usize;
        }
    }
    let total: usize = counts.iter().sum();
    for (ep, len) in [10, 20, 40, 30].into_iter().enumerate() {
        let expected = len as f64 / 100.0;
        let got = counts[ep] as f64 / total as f64;
        assert!(
            (got - expected).abs() < 0.02,
            "episode {ep}: {got} vs {expected}"
        );
    }
    assert!(ends_at_1 > 0, "window ends are uniform over [1, T]");
}

#[test]
fn goal_from_another_episode_of_the_same_task() {
    let d = tempfile::tempdir().unwrap();
    dataset(d.path());
    let s = sampler(d.path(), GoalSource::OtherEpisode, 1);
    for i in 0..50 {
        for (ep, _, goal) in s.draw(i) {
            match ep {
                3 => assert_eq!(
                    goal, None,
                    "box-close has one episode: falls back to its own"
                ),
                _ => {
                    let g = goal.unwrap();
                    assert!(g != ep && g < 3, "{ep} -> {g}");
                }
            }
        }
    }
}

#[test]
fn mixed_presence_in_one_dataset_is_masked_per_sample() {
    let d = tempfile::tempdir().unwrap();
    write_episode(&d.path().join("a.mcap"), ms_info("a"), 20, 1, None);
    write_episode(
        &d.path().join("b.mcap"),
        info("b", "door-lock-v3", vec![camera("corner", 12, 16)], 0, 0),
        20,
        2,
        None,
    );
    let s = sampler(d.path(), GoalSource::SameEpisode, 0);
    let batch = s.batch(0).unwrap();
    for i in 0..batch.batch_size {
        let w = batch.window;
        let has = batch.present[i];
        assert_eq!(has.action, batch.episode[i] == 0);
        if !has.action {
            assert!(batch.action[i * w * 4..(i + 1) * w * 4]
                .iter()
                .all(|&x| x == 0.0));
        }
    }
}

#[test]
fn loader_threads_deliver_the_same_batches_in_order() {
    let d = tempfile::tempdir().unwrap();
    dataset(d.path());
    let s = Arc::new(sampler(d.path(), GoalSource::SameEpisode, 9));
    let mut loader = Loader::new(s.clone(), 5, 3, 2);
    for i in 5..17 {
        let got = loader.next_batch().unwrap();
        let want = s.batch(i).unwrap();
        assert_eq!(
            (&got.episode, &got.end),
            (&want.episode, &want.end),
            "batch {i}"
        );
        assert!(
            got.frames == want.frames && got.action == want.action,
            "batch {i}"
        );
    }
    drop(loader);
    let st = s.cache().stats();
    assert_eq!(st.resident, 4);
    assert!(st.misses >= 4 && st.hits > st.misses);
}

#[test]
fn cache_stays_within_its_budget() {
    let d = tempfile::tempdir().unwrap();
    dataset(d.path());
    let ds = Dataset::open(d.path()).unwrap();
    let one = EpisodeReader::open(ds.path_of(2))
        .unwrap()
        .decode()
        .unwrap()
        .bytes();
    let cache = EpisodeCache::new(one + 10);
    for i in [0, 1, 2, 3, 0, 2] {
        cache.get(i, &ds.path_of(i)).unwrap();
        assert!(cache.stats().bytes <= one + 10 || cache.stats().resident == 1);
    }
    let st = cache.stats();
    assert_eq!(
        st.misses, 6,
        "budget of ~one episode: every switch is a miss"
    );
    // The most recent is kept.
    cache.get(2, &ds.path_of(2)).unwrap();
    assert_eq!(cache.stats().hits, 1);
}

/// A dataset of symlinks to episodes kept elsewhere opens with every episode; a link to nothing
/// is an error naming it, never a silently smaller dataset.
#[cfg(unix)]
#[test]
fn symlinked_episodes_are_episodes() {
    let src = tempfile::tempdir().unwrap();
    dataset(src.path());
    let d = tempfile::tempdir().unwrap();
    for i in 0..4 {
        let name = format!("ep{i}.mcap");
        std::os::unix::fs::symlink(src.path().join(&name), d.path().join(&name)).unwrap();
    }
    assert_eq!(Dataset::open(d.path()).unwrap().len(), 4);
    std::os::unix::fs::symlink(src.path().join("gone.mcap"), d.path().join("ep9.mcap")).unwrap();
    let Err(e) = Dataset::open(d.path()) else {
        panic!("a dataset with a dangling link opened");
    };
    let e = e.to_string();
    assert!(e.contains("ep9.mcap") && e.contains("missing"), "{e}");
}
