//! Which datasets a command makes: tasks resolved against the server's lists, benchmarks, the
//! paper's preset.

use std::path::{Path, PathBuf};

use heetr_data::Modality;
use heetr_env::{EnvClient, MakeSpec};

use crate::error::{CollectError, Result};
use crate::output::dataset_name;
use crate::settings::{CollectSpec, Preset, Settings};
use crate::suite::Suite;

/// One dataset to make.
#[derive(Debug, Clone)]
pub(crate) struct Plan {
    pub(crate) dir: PathBuf,
    pub(crate) name: String,
    pub(crate) tasks: Vec<String>,
    pub(crate) episodes: u32,
    pub(crate) modalities: Vec<Modality>,
}

/// The checks on what to collect that need no server.
pub(crate) fn check_tasks(spec: &CollectSpec) -> Result<()> {
    let bad = |msg: &str| Err(CollectError::Input(msg.into()));
    match spec.suite {
        Suite::Metaworld => {
            if spec.preset.is_none() && spec.tasks.is_empty() && spec.benchmark.is_none() {
                return bad("name the tasks: --tasks door-lock,door-unlock, --benchmark ml45-train|ml45-test, or --preset figure2");
            }
            if spec.preset.is_none() && spec.episodes == 0 {
                return bad("--episodes must be at least 1");
            }
        }
        Suite::Robosuite => {
            if spec.tasks.is_empty() && spec.benchmark.is_none() {
                return bad("name the tasks: --tasks Lift,Stack,... or --benchmark paper");
            }
            if spec.episodes == 0 {
                return bad("--episodes must be at least 1");
            }
        }
    }
    Ok(())
}

fn unknown_benchmark(
    b: &str,
    benchmarks: &std::collections::BTreeMap<String, Vec<String>>,
) -> CollectError {
    CollectError::UnknownBenchmark {
        name: b.to_string(),
        known: benchmarks.keys().cloned().collect::<Vec<_>>().join(", "),
    }
}

pub(crate) fn metaworld(
    first: &mut EnvClient,
    args: &CollectSpec,
    modalities: Vec<Modality>,
) -> Result<Vec<Plan>> {
    let benchmarks = first.tasks("metaworld")?.benchmarks;
    let all = benchmarks.get("all").cloned().unwrap_or_default();
    let resolve = |t: &str| -> Result<String> {
        let name = if t.ends_with("-v3") {
            t.to_string()
        } else {
            format!("{t}-v3")
        };
        if all.contains(&name) {
            Ok(name)
        } else {
            Err(CollectError::UnknownTask {
                suite: Suite::Metaworld.label(),
                task: t.to_string(),
                known: all
                    .iter()
                    .map(|s| s.trim_end_matches("-v3"))
                    .collect::<Vec<_>>()
                    .join(", "),
            })
        }
    };
    let bench = |b: &str| -> Result<Vec<String>> {
        benchmarks
            .get(b)
            .cloned()
            .ok_or_else(|| unknown_benchmark(b, &benchmarks))
    };

    let plans = match args.preset {
        Some(Preset::Figure2) => {
            let ms_tasks: Vec<String> = ["pick-out-of-hole", "door-open", "pick-place-wall"]
                .iter()
                .map(|t| resolve(t))
                .collect::<Result<_>>()?;
            let md_tasks: Vec<String> = bench("ml45-train")?
                .into_iter()
                .filter(|t| !ms_tasks.contains(t))
                .collect();
            let ms = vec![Modality::Video, Modality::Proprio, Modality::Action];
            vec![
                plan(&args.out, "target", bench("ml45-test")?, 75, ms.clone()),
                plan(&args.out, "ms-pretrain", ms_tasks, 15, ms),
                plan(
                    &args.out,
                    "md-pretrain",
                    md_tasks,
                    100,
                    vec![Modality::Video],
                ),
            ]
        }
        None => {
            let mut tasks = Vec::new();
            if let Some(b) = &args.benchmark {
                tasks = bench(b)?;
                for t in &args.exclude {
                    let t = resolve(t.trim())?;
                    if !tasks.contains(&t) {
                        return Err(CollectError::Input(format!(
                            "--exclude {t}: not a task of --benchmark {b}"
                        )));
                    }
                    tasks.retain(|x| x != &t);
                }
            }
            for t in &args.tasks {
                let t = resolve(t.trim())?;
                if !tasks.contains(&t) {
                    tasks.push(t);
                }
            }
            let name = dataset_name(&args.out);
            vec![Plan {
                dir: args.out.clone(),
                name,
                tasks,
                episodes: args.episodes,
                modalities,
            }]
        }
    };
    Ok(plans)
}

pub(crate) fn robosuite(
    first: &mut EnvClient,
    args: &CollectSpec,
    modalities: Vec<Modality>,
    settings: &Settings,
) -> Result<Vec<Plan>> {
    let benchmarks = first.tasks("robosuite")?.benchmarks;
    let all = benchmarks.get("all").cloned().unwrap_or_default();
    let mut tasks: Vec<String> = Vec::new();
    if let Some(b) = &args.benchmark {
        tasks = benchmarks
            .get(b)
            .cloned()
            .ok_or_else(|| unknown_benchmark(b, &benchmarks))?;
    }
    for t in &args.tasks {
        let t = t.trim();
        let Some(name) = all.iter().find(|k| k.eq_ignore_ascii_case(t)) else {
            return Err(CollectError::UnknownTask {
                suite: Suite::Robosuite.label(),
                task: t.to_string(),
                known: all.join(", "),
            });
        };
        if !tasks.contains(name) {
            tasks.push(name.clone());
        }
    }
    // A camera the suite lacks is a user error: ask the server once, before any rollout.
    if let Some(task) = tasks.first() {
        let probe = MakeSpec {
            suite: "robosuite".into(),
            task: task.clone(),
            cameras: if modalities.contains(&Modality::Video) {
                settings.cameras.clone()
            } else {
                Vec::new()
            },
            height: settings.resolution,
            width: settings.resolution,
            max_steps: settings.max_steps,
            options: settings.make_options(),
        };
        if let Err(e) = first.make(&probe) {
            return Err(CollectError::CameraCheck {
                cameras: probe.cameras.join(","),
                task: task.clone(),
                source: Box::new(e),
            });
        }
    }
    Ok(vec![Plan {
        dir: args.out.clone(),
        name: dataset_name(&args.out),
        tasks,
        episodes: args.episodes,
        modalities,
    }])
}

fn plan(
    out: &Path,
    name: &str,
    tasks: Vec<String>,
    episodes: u32,
    modalities: Vec<Modality>,
) -> Plan {
    Plan {
        dir: out.join(name),
        name: name.to_string(),
        tasks,
        episodes,
        modalities,
    }
}
