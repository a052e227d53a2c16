//! End-to-end training on tiny synthetic data: loss goes down, resume replays exactly, the
//! mixture follows p_D, fine-tuning leaves frozen groups alone, divergence stops cleanly.

mod common;

use common::*;
use heetr_core::burn::module::{Module, ModuleVisitor, Param};
use heetr_core::burn::tensor::Tensor;
use heetr_core::{Device, Group, Heetr};
use heetr_train::rng::Mixture;
use heetr_train::{Mode, Observer, Progress, Quiet, Run, TrainError};

#[test]
fn loss_decreases_and_the_run_dir_is_complete() {
    let _g = serial();
    let f = Fixture::new();
    let cfg = f.config("c.toml", &f.tiny());
    let out = f.path("run");
    let s = train(&request(
        Mode::Pretrain,
        Some(cfg),
        out.clone(),
        &[
            "train.steps=60",
            "train.checkpoint_every=20",
            "train.keep_last=2",
        ],
    ));
    let recs = train_records(&out);
    assert_eq!(recs.len(), 60);
    let act: Vec<f64> = recs
        .iter()
        .filter_map(|r| r["losses"]["ms/action"].as_f64())
        .collect();
    let k = act.len() / 4;
    let head: f64 = act[..k].iter().sum::<f64>() / k as f64;
    let tail: f64 = act[act.len() - k..].iter().sum::<f64>() / k as f64;
    assert!(tail < 0.7 * head, "ms/action {head} -> {tail}");
    // Per-dataset, per-loss keys: MD batches carry only the video loss.
    for r in &recs {
        let l = r["losses"].as_object().unwrap();
        match r["dataset"].as_str().unwrap() {
            "md" => assert!(l.contains_key("md/video") && l.len() == 1, "{r}"),
            "ms" => assert!(l.contains_key("ms/action") && l.contains_key("ms/video")),
            d => panic!("dataset {d}"),
        }
        assert!(r["lr"].as_f64().unwrap() > 0.0 && r["grad_norm"].as_f64().is_some());
    }
    for name in ["config.toml", "run.json", "metrics.jsonl", "loss.png"] {
        assert!(out.join(name).is_file(), "{name} missing");
    }
    let steps: Vec<String> = std::fs::read_dir(out.join("checkpoints"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
        .collect();
    let mut steps = steps;
    steps.sort();
    assert_eq!(steps, ["best", "step-000040", "step-000060"]);
    assert!(s.best.is_some());
    let m = metrics_without_timing(&out);
    assert!(m
        .iter()
        .any(|v| v["kind"] == "health" && v["effective_rank"].as_f64().unwrap() > 0.0));
    assert!(m.iter().any(|v| v["kind"] == "val"));
    // The resolved config parses back and equals what ran.
    let text = std::fs::read_to_string(out.join("config.toml")).unwrap();
    let back = heetr_train::config::parse(&text, "resolved", &[]).unwrap();
    assert_eq!(back.train.steps, 60);
}

#[test]
fn resume_equals_uninterrupted() {
    let _g = serial();
    let f = Fixture::new();
    let cfg = f.config("c.toml", &f.tiny());
    let (a, b) = (f.path("a"), f.path("b"));
    train(&request(Mode::Pretrain, Some(cfg.clone()), a.clone(), &[]));
    train(&request(Mode::Pretrain, Some(cfg.clone()), b.clone(), &[]));
    let full = metrics_without_timing(&a);
    assert_eq!(full, metrics_without_timing(&b), "same seed, same metrics");
    // Simulate a kill after step 4's checkpoint: later checkpoints never happened, and
    // metrics.jsonl holds lines past the checkpoint that a resume must drop.
    for s in [8, 12] {
        std::fs::remove_dir_all(b.join(format!("checkpoints/step-{s:06}"))).unwrap();
    }
    std::fs::remove_dir_all(b.join("checkpoints/best")).unwrap();
    let mut req = request(Mode::Pretrain, None, b.clone(), &[]);
    req.resume = true;
    let run = Run::prepare(&req).unwrap();
    assert_eq!(run.start_step(), 4);
    let s = run.train(&mut Quiet).unwrap();
    assert_eq!((s.steps, s.steps_run), (12, 8));
    let resumed = metrics_without_timing(&b);
    assert_eq!(resumed.len(), full.len());
    for (x, y) in full.iter().zip(&resumed) {
        assert_eq!(x, y, "resumed metrics differ");
    }
    // Resuming a finished run does nothing more; the same --config with another value is refused.
    let mut again = request(
        Mode::Pretrain,
        Some(cfg.clone()),
        b.clone(),
        &["train.lr=1e-3"],
    );
    again.resume = true;
    let e = Run::prepare(&again).err().unwrap().to_string();
    assert!(e.contains("differs") && e.contains("lr"), "{e}");
    // Without --resume an existing run is never overwritten.
    let e = Run::prepare(&request(Mode::Pretrain, Some(cfg), b, &[]))
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("--resume"), "{e}");
}

/// Asks to stop once `at` steps are done, as the CLI does on SIGTERM.
struct StopAt {
    at: u64,
    done: u64,
}
impl Observer for StopAt {
    fn step(&mut self, p: &Progress) {
        self.done = p.step;
    }
    fn should_stop(&mut self) -> bool {
        self.done >= self.at
    }
}

#[test]
fn a_stop_request_checkpoints_where_it_is_and_resume_equals_uninterrupted() {
    let _g = serial();
    let f = Fixture::new();
    let cfg = f.config("c.toml", &f.tiny());
    let (a, b) = (f.path("a"), f.path("b"));
    train(&request(Mode::Pretrain, Some(cfg.clone()), a.clone(), &[]));
    let run = Run::prepare(&request(Mode::Pretrain, Some(cfg), b.clone(), &[])).unwrap();
    let e = run.train(&mut StopAt { at: 6, done: 0 }).err().unwrap();
    // Step 6 is between the every-4 checkpoints: the stop writes its own.
    assert!(matches!(e, TrainError::Interrupted { step: 6, .. }), "{e}");
    assert!(e.to_string().contains("--resume"), "{e}");
    assert!(b.join("checkpoints/step-000006/state.json").is_file());
    let mut req = request(Mode::Pretrain, None, b.clone(), &[]);
    req.resume = true;
    let run = Run::prepare(&req).unwrap();
    assert_eq!(run.start_step(), 6);
    run.train(&mut Quiet).unwrap();
    assert_eq!(metrics_without_timing(&a), metrics_without_timing(&b));
}

#[test]
fn the_mixture_draws_datasets_in_proportion() {
    let _g = serial();
    let f = Fixture::new();
    let cfg = f.config("c.toml", &f.tiny());
    let out = f.path("run");
    let s = train(&request(
        Mode::Pretrain,
        Some(cfg),
        out.clone(),
        &[
            "train.steps=40",
            "train.validate_every=0",
            "train.health_every=0",
            "train.checkpoint_every=40",
            "datasets.0.probability=0.25",
            "datasets.1.probability=0.75",
        ],
    ));
    // The trainer's draws are exactly the mixture's...
    let m = Mixture::new(5, &[0.25, 0.75]);
    let expect = m.counts_before(40);
    let seen: Vec<u64> = s.draws.iter().map(|d| d.1).collect();
    assert_eq!(seen, expect);
    let per_step: Vec<String> = train_records(&out)
        .iter()
        .map(|r| r["dataset"].as_str().unwrap().to_string())
        .collect();
    for (i, d) in per_step.iter().enumerate() {
        assert_eq!(d, ["md", "ms"][m.draw(i as u64)]);
    }
    // ...and the mixture follows p_D over many steps.
    let c = m.counts_before(20_000);
    let p = c[0] as f64 / 20_000.0;
    assert!((p - 0.25).abs() < 0.015, "{p}");
}

struct Values(Vec<(heetr_core::burn::module::ParamId, Vec<f32>)>);
impl ModuleVisitor for Values {
    fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
        self.0
            .push((p.id, p.val().into_data().try_to_vec::<f32>().unwrap()));
    }
}

fn group_values(m: &Heetr, g: &Group) -> Vec<Vec<f32>> {
    let ids = m.group_param_ids(g).unwrap();
    let mut v = Values(Vec::new());
    m.visit(&mut v);
    v.0.into_iter()
        .filter(|(id, _)| ids.contains(id))
        .map(|(_, x)| x)
        .collect()
}

#[test]
fn finetune_keeps_frozen_groups_and_loads_strictly() {
    let _g = serial();
    let f = Fixture::new();
    let cfg = f.config("c.toml", &f.tiny());
    let pre = f.path("pre");
    train(&request(
        Mode::Pretrain,
        Some(cfg),
        pre.clone(),
        &["train.steps=4"],
    ));
    let ft = f.config(
        "ft.toml",
        &format!(
            r#"
[[datasets]]
name = "target"
path = "{}"
losses = {{ action = 1.0 }}
filter = {{ shortest = 3 }}

[train]
steps = 6
batch_size = 4
lr = 3e-3
warmup_steps = 1
checkpoint_every = 6
validate_every = 0
health_every = 0
loader_threads = 1

[freeze]
encoder = true
transformer = "all-but-last-1"
"#,
            f.path("ms").display()
        ),
    );
    let out = f.path("ft");
    let mut req = request(Mode::Finetune, Some(ft.clone()), out.clone(), &[]);
    req.init = Some(pre.clone()); // a run directory: its best checkpoint
    let s = train(&req);
    let dev = Device::flex();
    let before = Heetr::load(pre.join("checkpoints/best"), &dev).unwrap();
    let after = Heetr::load(&s.last_checkpoint, &dev).unwrap();
    let frozen_blocks = Group::TransformerLast(2); // 2 layers: block 0 frozen, block 1 trains
    for (g, same) in [
        (Group::Encoder("corner".into()), true),
        (Group::Heads, false),
        (Group::TransformerLast(1), false),
    ] {
        let (x, y) = (group_values(&before, &g), group_values(&after, &g));
        assert_eq!(
            x == y,
            same,
            "{g}: frozen={same} but values changed={}",
            x != y
        );
    }
    // Block 0 = last2 minus last1.
    let b0 = |m: &Heetr| {
        let all = group_values(m, &frozen_blocks);
        let last = group_values(m, &Group::TransformerLast(1));
        all.into_iter()
            .filter(|v| !last.contains(v))
            .collect::<Vec<_>>()
    };
    assert_eq!(b0(&before), b0(&after), "frozen block 0 changed");
    // Strict load, checked before training: weights that do not match their config.json are
    // refused, naming the tensors.
    let bad_ck = f.path("bad-ck");
    std::fs::create_dir_all(&bad_ck).unwrap();
    let best = pre.join("checkpoints/best");
    std::fs::copy(
        best.join("model.safetensors"),
        bad_ck.join("model.safetensors"),
    )
    .unwrap();
    let mut m: heetr_core::ModelConfig =
        serde_json::from_slice(&std::fs::read(best.join("config.json")).unwrap()).unwrap();
    m.proprio_dim = 0;
    std::fs::write(bad_ck.join("config.json"), serde_json::to_vec(&m).unwrap()).unwrap();
    let mut bad = request(Mode::Finetune, Some(ft), f.path("ft2"), &[]);
    bad.init = Some(bad_ck);
    let e = Run::prepare(&bad).err().unwrap().to_string();
    assert!(
        e.contains("unexpected") && e.contains("proprio_encoder.weight"),
        "{e}"
    );
}

#[test]
fn finetune_without_init_is_a_config_error() {
    let _g = serial();
    let f = Fixture::new();
    let cfg = f.config("c.toml", &f.tiny());
    let e = Run::prepare(&request(Mode::Finetune, Some(cfg), f.path("x"), &[]))
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("--init"), "{e}");
}

#[test]
fn divergence_stops_with_a_clear_message_and_keeps_the_checkpoint() {
    let _g = serial();
    let f = Fixture::new();
    let cfg = f.config("c.toml", &f.tiny());
    let out = f.path("run");
    let run = Run::prepare(&request(
        Mode::Pretrain,
        Some(cfg),
        out.clone(),
        &[
            "train.lr=1e30",
            "train.warmup_steps=1",
            "train.steps=40",
            "train.checkpoint_every=1",
        ],
    ))
    .unwrap();
    let e = run.train(&mut Quiet).expect_err("must diverge").to_string();
    assert!(
        e.contains("diverged") && e.contains("last good checkpoint"),
        "{e}"
    );
    let ck = heetr_train::run_dir::RunDir::new(&out)
        .last_checkpoint()
        .unwrap();
    assert!(e.contains(&ck.1.display().to_string()), "{e}");
    Heetr::load(&ck.1, &Device::flex()).unwrap();
}
