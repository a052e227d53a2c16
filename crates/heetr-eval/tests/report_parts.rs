//! heetr-eval's parts that need no env server: the success statistics, the checkpoint groups
//! that `--checkpoint` resolves to (names, final vs best-of-N, the config hash recorded with the
//! numbers), and the episode GIFs (goal on the left, the view on the right, 2x).

use std::path::{Path, PathBuf};

use heetr_core::checkpoint::{CONFIG_FILE, WEIGHTS_FILE};
use heetr_core::ModelConfig;
use heetr_eval::video::VideoRecorder;
use heetr_eval::{
    checkpoint_groups, mean_std, resolve_checkpoint, wilson95, CheckpointChoice, EvalError,
    PolicySpec,
};
use sha2::Digest;

#[test]
fn wilson_interval_known_values_and_shape() {
    // Reference values from the closed form (z = 1.959964).
    for (k, n, lo, hi) in [
        (1, 2, 0.094_531, 0.905_469),
        (3, 10, 0.107_791, 0.603_222),
        (30, 100, 0.218_949, 0.395_849),
    ] {
        let (l, h) = wilson95(k, n);
        assert!(
            (l - lo).abs() < 1e-5 && (h - hi).abs() < 1e-5,
            "{k}/{n}: {l} {h}"
        );
    }
    for n in [1usize, 7, 50] {
        let mut last_lo = -1.0;
        for k in 0..=n {
            let (lo, hi) = wilson95(k, n);
            let p = k as f64 / n as f64;
            // contains the observed rate, inside [0, 1], moves up with k
            assert!(
                (0.0..=p).contains(&lo) && (p..=1.0).contains(&hi),
                "{k}/{n}"
            );
            assert!(lo > last_lo, "{k}/{n}: lower bound not increasing");
            last_lo = lo;
            // k successes mirror n - k failures
            let (mlo, mhi) = wilson95(n - k, n);
            assert!((lo - (1.0 - mhi)).abs() < 1e-12 && (hi - (1.0 - mlo)).abs() < 1e-12);
        }
    }
    // more episodes at the same rate: a narrower interval
    let width = |k, n| {
        let (lo, hi) = wilson95(k, n);
        hi - lo
    };
    assert!(width(5, 10) > width(25, 50) && width(25, 50) > width(250, 500));
}

#[test]
fn mean_std_over_seeds() {
    let m = mean_std(&[0.2, 0.4, 0.9]);
    assert!((m.mean - 0.5).abs() < 1e-12, "{m:?}");
    // sample std: sqrt(((0.3)^2 + (0.1)^2 + (0.4)^2) / 2)
    assert!((m.std - (0.13f64).sqrt()).abs() < 1e-12, "{m:?}");
    assert_eq!(m.n, 3);
    let none = mean_std(&[]);
    assert!(none.mean.is_nan() && none.std.is_nan() && none.n == 0);
}

/// A checkpoint directory as the trainer leaves one: `config.json` (a real model config) and
/// a weights file (not read here).
fn fake_checkpoint(dir: &Path, cfg: &ModelConfig) -> Vec<u8> {
    std::fs::create_dir_all(dir).unwrap();
    let bytes = serde_json::to_vec_pretty(cfg).unwrap();
    std::fs::write(dir.join(CONFIG_FILE), &bytes).unwrap();
    std::fs::write(dir.join(WEIGHTS_FILE), b"weights").unwrap();
    bytes
}

/// A run directory with step checkpoints 10 and 20 and a `best`.
fn fake_run(run: &Path, cfg: &ModelConfig) -> (PathBuf, PathBuf) {
    fake_checkpoint(&run.join("checkpoints/step-000010"), cfg);
    let last = run.join("checkpoints/step-000020");
    fake_checkpoint(&last, cfg);
    let best = run.join("checkpoints/best");
    fake_checkpoint(&best, cfg);
    (last, best)
}

fn checkpoint(spec: &PolicySpec) -> &heetr_eval::CheckpointRef {
    match spec {
        PolicySpec::Checkpoint(c) => c,
        PolicySpec::Expert => panic!("expected a checkpoint group"),
    }
}

#[test]
fn checkpoint_groups_name_runs_and_label_the_choice() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = ModelConfig::small();
    let (s0, s1) = (tmp.path().join("runs/s0"), tmp.path().join("runs/s1"));
    let (last0, best0) = fake_run(&s0, &cfg);
    fake_run(&s1, &cfg);

    let groups = checkpoint_groups(&[s0.clone(), s1.clone()], CheckpointChoice::Final).unwrap();
    let names: Vec<&str> = groups.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(names, ["s0", "s1"]);
    let c = checkpoint(&groups[0].1);
    assert_eq!(
        (c.dir.as_path(), c.label.as_str()),
        (last0.as_path(), "final")
    );
    assert_eq!(c.config, cfg);
    let bytes = std::fs::read(last0.join(CONFIG_FILE)).unwrap();
    assert_eq!(c.config_hash, format!("{:x}", sha2::Sha256::digest(&bytes)));

    // --best: the run's best by validation, labelled best-val
    let groups = checkpoint_groups(std::slice::from_ref(&s0), CheckpointChoice::BestVal).unwrap();
    let c = checkpoint(&groups[0].1);
    assert_eq!(
        (c.dir.as_path(), c.label.as_str()),
        (best0.as_path(), "best-val")
    );

    // --every-checkpoint: a group per kept step, oldest first, named run@step, with its step
    let groups = checkpoint_groups(&[s0.clone(), s1.clone()], CheckpointChoice::Every).unwrap();
    let names: Vec<&str> = groups.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(
        names,
        [
            "s0@step-000010",
            "s0@step-000020",
            "s1@step-000010",
            "s1@step-000020"
        ]
    );
    let c = checkpoint(&groups[1].1);
    assert_eq!((c.dir.as_path(), c.step), (last0.as_path(), Some(20)));
    let lone = tmp.path().join("lone");
    fake_checkpoint(&lone, &cfg);
    let e = checkpoint_groups(&[lone], CheckpointChoice::Every).unwrap_err();
    assert!(e.to_string().contains("not a run directory"), "{e}");

    // the same directory name twice: the groups are named by their whole paths
    let (a, b) = (tmp.path().join("a/ckpt"), tmp.path().join("b/ckpt"));
    fake_checkpoint(&a, &cfg);
    fake_checkpoint(&b, &cfg);
    let groups = checkpoint_groups(&[a.clone(), b.clone()], CheckpointChoice::Final).unwrap();
    let names: Vec<String> = groups.into_iter().map(|(n, _)| n).collect();
    assert_eq!(names, [a.display().to_string(), b.display().to_string()]);
}

#[test]
fn unusable_checkpoints_are_input_errors() {
    let tmp = tempfile::tempdir().unwrap();
    let input = |p: &Path, best: bool| match resolve_checkpoint(p, best) {
        Err(EvalError::Input(msg)) => msg,
        Err(e) => panic!("expected an input error, got {e}"),
        Ok(c) => panic!("{} resolved to {}", p.display(), c.dir.display()),
    };
    let empty_run = tmp.path().join("run");
    std::fs::create_dir_all(empty_run.join("checkpoints")).unwrap();
    assert!(input(&empty_run, false).contains("no checkpoints"));
    assert!(input(&empty_run, true).contains("did validation ever run?"));
    assert!(input(&tmp.path().join("missing"), false).contains("does not exist"));
    let bad = tmp.path().join("bad");
    std::fs::create_dir_all(&bad).unwrap();
    std::fs::write(bad.join(CONFIG_FILE), b"{\"width\": \"wide\"}").unwrap();
    std::fs::write(bad.join(WEIGHTS_FILE), b"").unwrap();
    assert!(input(&bad, false).contains("not a model config"));
}

#[test]
fn gif_shows_the_goal_beside_each_frame_and_caps_the_frame_count() {
    let (w, h) = (4usize, 3usize);
    let goal = [200u8, 0, 0].repeat(w * h);
    let mut rec = VideoRecorder::new(w, h, Some(&goal));
    for i in 0..450usize {
        let v = if i % 2 == 0 { 0u8 } else { 255 };
        rec.push(&[0, v, 0].repeat(w * h));
    }
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("ep.gif");
    rec.write_gif(&path, 80.0).unwrap();

    let mut opts = gif::DecodeOptions::new();
    opts.set_color_output(gif::ColorOutput::RGBA);
    let mut dec = opts.read_info(std::fs::File::open(&path).unwrap()).unwrap();
    // goal and view side by side, each 2x, 4 white pixels between
    let (ow, oh) = (2 * w * 2 + 4, h * 2);
    assert_eq!((dec.width() as usize, dec.height() as usize), (ow, oh));
    let mut frames = 0;
    while let Some(f) = dec.read_next_frame().unwrap() {
        let px = |x: usize, y: usize| {
            let i = (y * ow + x) * 4;
            [f.buffer[i], f.buffer[i + 1], f.buffer[i + 2]]
        };
        // 450 frames are subsampled every 3rd (at most 200): frames 0, 3, 6, ... alternate
        let green = if frames % 2 == 0 { 0 } else { 255 };
        assert_eq!(px(0, 0), [200, 0, 0], "goal, frame {frames}");
        assert_eq!(
            px(2 * w + 1, oh - 1),
            [255, 255, 255],
            "gap, frame {frames}"
        );
        assert_eq!(px(ow - 1, oh - 1), [0, green, 0], "view, frame {frames}");
        frames += 1;
    }
    assert_eq!(frames, 150);
}
