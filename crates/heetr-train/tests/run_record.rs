//! What a run trains on and starts from is visible: `<run>/data.json` lists every episode per
//! dataset and task, a cap that would drop a task stops the run before anything is written, and
//! `checkpoints/best` is chosen by `train.best_metric`, which fine-tuning's `run.json` records.

mod common;

use common::*;
use heetr_train::data::{DataReport, DATA_FILE};
use heetr_train::run_dir::{BestMetric, RunDir};
use heetr_train::synthetic::{write_dataset, SyntheticSpec};
use heetr_train::{Mode, Run};

/// `ms3/`: 9 MS episodes of three tasks, files ep0000.. with tasks a a a a b c a a a: the first
/// five by file name hold no `t-c` (what the old cap kept).
fn three_task_ms(f: &Fixture) -> std::path::PathBuf {
    let p = f.path("ms3");
    write_dataset(
        &p,
        &SyntheticSpec {
            episodes: 9,
            tasks: ["t-a", "t-a", "t-a", "t-a", "t-b", "t-c"]
                .map(String::from)
                .to_vec(),
            seed: 3,
            ..Default::default()
        },
    )
    .unwrap();
    p
}

fn config(f: &Fixture, ms: &std::path::Path, max: usize) -> std::path::PathBuf {
    let text = f.tiny().replace(
        &format!("path = \"{}\"", f.path("ms").display()),
        &format!(
            "path = \"{}\"\nfilter = {{ max_episodes = {max} }}\nvalidation = {{ path = \"{}\", filter = {{ shortest = 1 }} }}",
            ms.display(),
            f.path("ms").display()
        ),
    );
    assert!(text.contains("max_episodes"), "the fixture config changed");
    f.config("c.toml", &text)
}

#[test]
fn the_run_dir_lists_the_episodes_per_dataset_and_task() {
    let _g = serial();
    let f = Fixture::new();
    let ms = three_task_ms(&f);
    let out = f.path("run");
    let run = Run::prepare(&request(
        Mode::Pretrain,
        Some(config(&f, &ms, 5)),
        out.clone(),
        &[],
    ))
    .unwrap();
    let shown = run.data_report();
    let written: DataReport =
        serde_json::from_slice(&std::fs::read(out.join(DATA_FILE)).unwrap()).unwrap();
    assert_eq!(written, shown);
    assert_eq!(written.datasets.len(), 2);
    let d = written.datasets.iter().find(|d| d.name == "ms").unwrap();
    assert_eq!(d.train.filter.max_episodes, Some(5));
    assert_eq!(d.train.path, ms.display().to_string());
    // 5 of 9, round-robin over three tasks (a b c a a): every task kept.
    assert_eq!(d.train.episodes, 5);
    let counts: Vec<(&str, usize)> = d
        .train
        .tasks
        .iter()
        .map(|(t, e)| (t.as_str(), e.episodes))
        .collect();
    assert_eq!(counts, [("t-a", 3), ("t-b", 1), ("t-c", 1)]);
    assert_eq!(
        d.train.tasks["t-a"].files,
        ["ep0000.mcap", "ep0001.mcap", "ep0002.mcap"]
    );
    // The file names are the dataset's, and the steps add up from the manifest.
    let ds = heetr_data::Dataset::open(&ms).unwrap();
    let mut steps = 0;
    for (task, t) in &d.train.tasks {
        assert_eq!(t.files.len(), t.episodes);
        for file in &t.files {
            let e = ds.episodes().iter().find(|e| &e.file == file).unwrap();
            assert_eq!(&e.meta.info.task, task);
            steps += e.meta.num_steps as u64;
        }
    }
    assert_eq!(d.train.steps, steps);
    assert!(steps > 0);
    // Validation: the shortest episode of the other directory's single task.
    let v = d.validation.as_ref().unwrap();
    assert_eq!((v.episodes, v.tasks.len()), (1, 1));
    assert_eq!(v.filter.shortest, Some(1));
    let md = written.datasets.iter().find(|d| d.name == "md").unwrap();
    assert!(md.validation.is_none());
    assert_eq!(md.train.episodes, 6);
    // What the CLI prints names the dataset, the filter and each task.
    let lines = shown.lines().join("\n");
    for part in [
        "data: ms (p_D 0.7)",
        "filter: max_episodes = 5",
        "5 episodes",
        "t-c: 1 episodes",
        "validation:",
        "filter: shortest = 1",
        "fixed batches of the training episodes",
    ] {
        assert!(lines.contains(part), "{part:?} not in\n{lines}");
    }
}

#[test]
fn a_cap_that_would_drop_a_task_stops_the_run() {
    let _g = serial();
    let f = Fixture::new();
    let ms = three_task_ms(&f);
    let out = f.path("run");
    let e = Run::prepare(&request(
        Mode::Pretrain,
        Some(config(&f, &ms, 2)),
        out.clone(),
        &[],
    ))
    .err()
    .expect("a cap below the number of tasks is refused")
    .to_string();
    assert!(
        e.contains("datasets[1] \"ms\".filter")
            && e.contains("max_episodes = 2")
            && e.contains("t-a, t-b, t-c")
            && e.contains("at least 3"),
        "{e}"
    );
    assert!(!out.join("config.toml").exists());
}

/// (step, score) of every validation in a run's metrics: the p_D-weighted action loss of `ms`
/// (the only dataset with one), or the total.
fn val_scores(run: &std::path::Path, metric: BestMetric) -> Vec<(u64, f64)> {
    metrics_without_timing(run)
        .into_iter()
        .filter(|v| v["kind"] == "val")
        .map(|v| {
            let s = match metric {
                BestMetric::Action => v["losses"]["ms/action"].as_f64().unwrap(),
                BestMetric::Total => v["total"].as_f64().unwrap(),
            };
            (v["step"].as_u64().unwrap(), s)
        })
        .collect()
}

fn argmin(v: &[(u64, f64)]) -> (u64, f64) {
    *v.iter()
        .min_by(|a, b| a.1.partial_cmp(&b.1).unwrap())
        .unwrap()
}

#[test]
fn best_is_chosen_by_the_action_loss_or_the_total_and_finetune_records_it() {
    let _g = serial();
    let f = Fixture::new();
    let cfg = f.config("c.toml", &f.tiny());
    let sets = ["train.steps=16", "train.validate_every=2"];
    let mut done = Vec::new();
    for (name, metric) in [("action", None), ("total", Some("total"))] {
        let out = f.path(name);
        let mut s: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
        if let Some(m) = metric {
            s.push(format!("train.best_metric={m}"));
        }
        let refs: Vec<&str> = s.iter().map(String::as_str).collect();
        train(&request(
            Mode::Pretrain,
            Some(cfg.clone()),
            out.clone(),
            &refs,
        ));
        done.push(out);
    }
    for (out, metric) in done.iter().zip([BestMetric::Action, BestMetric::Total]) {
        let st = RunDir::read_state(&RunDir::new(out).best_dir()).unwrap();
        assert_eq!(st.best_metric, Some(metric));
        let (step, v) = argmin(&val_scores(out, metric));
        let (best, at) = st.best.unwrap();
        assert_eq!(
            at, step,
            "{metric:?}: best at {at}, lowest validation at {step}"
        );
        assert!((best - v).abs() < 1e-9, "{best} vs {v}");
    }
    // Fine-tuning from the run directory takes its best and says by what.
    let ft = f.config(
        "ft.toml",
        &format!(
            "[[datasets]]\npath = \"{}\"\nlosses = {{ action = 1.0 }}\n[train]\nsteps = 2\nbatch_size = 4\nvalidate_every = 0\nhealth_every = 0\nloader_threads = 1\n",
            f.path("ms").display()
        ),
    );
    let out = f.path("ft");
    let mut req = request(Mode::Finetune, Some(ft), out.clone(), &[]);
    req.init = Some(done[0].clone());
    let run = Run::prepare(&req).unwrap();
    assert_eq!(
        run.config().init.as_deref(),
        Some(RunDir::new(&done[0]).best_dir().as_path())
    );
    let rec: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("run.json")).unwrap()).unwrap();
    assert_eq!(rec["kind"], "finetune");
    assert_eq!(rec["init"]["chosen_as"], "best");
    assert_eq!(rec["init"]["best_metric"], "action");
    let step = argmin(&val_scores(&done[0], BestMetric::Action)).0;
    assert_eq!(rec["init"]["step"].as_u64(), Some(step));
}

/// The end-to-end tier's configs (configs/test/) are checked in the default tier too, so a model
/// or config change that breaks them shows up before the minutes-long tests run.
#[test]
fn test_configs_parse_and_pass_the_static_checks() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/test");
    let mut n = 0;
    for e in std::fs::read_dir(&dir).unwrap() {
        let p = e.unwrap().path();
        let c =
            heetr_train::config::load(&p, &[]).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        let model = c
            .model
            .clone()
            .expect("configs/test train from scratch: [model] given");
        model
            .validate()
            .unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        heetr_train::check::check_static(&c, &model)
            .unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        n += 1;
    }
    assert!(n >= 1, "no config in {}", dir.display());
}
