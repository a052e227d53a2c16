//! Writes stand-in datasets with the shapes of `heetr collect` output, for the demo and the
//! benchmark on machines without the simulator (the pixels are a moving square, not Meta-World).
//!
//! ```text
//! cargo run -p heetr-train --example synthetic_metaworld -- data/metaworld [episodes-per-dataset]
//! cargo run -p heetr-train --example synthetic_metaworld -- data/robosuite --robosuite
//! ```
//! Meta-World: `md-pretrain/` (video only), `ms-pretrain/`, `target/` (the 5 target tasks);
//! corner camera 84x84, proprio 8, action 4. Robosuite: `lift/`, agentview + eye-in-hand 84x84,
//! proprio 9, action 7.

use std::path::PathBuf;

use heetr_train::synthetic::{write_dataset, SyntheticSpec};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let root = PathBuf::from(args.first().map_or("data/metaworld", String::as_str));
    let robosuite = args.iter().any(|a| a == "--robosuite");
    let n: usize = args
        .iter()
        .skip(1)
        .find_map(|a| a.parse().ok())
        .unwrap_or(30);
    let base = SyntheticSpec {
        episodes: n,
        min_steps: 40,
        max_steps: 80,
        image: 84,
        ..Default::default()
    };
    let names = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
    let sets: Vec<(&str, SyntheticSpec)> = if robosuite {
        vec![(
            "lift",
            SyntheticSpec {
                cameras: names(&["agentview", "robot0_eye_in_hand"]),
                proprio_dim: 9,
                action_dim: 7,
                tasks: names(&["Lift"]),
                seed: 4,
                ..base.clone()
            },
        )]
    } else {
        let mw = SyntheticSpec {
            proprio_dim: 8,
            action_dim: 4,
            ..base.clone()
        };
        vec![
            (
                "md-pretrain",
                SyntheticSpec {
                    proprio_dim: 0,
                    action_dim: 0,
                    tasks: names(&["assembly-v3", "basketball-v3", "button-press-v3"]),
                    seed: 1,
                    ..mw.clone()
                },
            ),
            (
                "ms-pretrain",
                SyntheticSpec {
                    tasks: names(&["pick-out-of-hole-v3", "door-open-v3", "pick-place-wall-v3"]),
                    seed: 2,
                    ..mw.clone()
                },
            ),
            (
                "target",
                SyntheticSpec {
                    tasks: names(&[
                        "door-lock-v3",
                        "door-unlock-v3",
                        "hand-insert-v3",
                        "bin-picking-v3",
                        "box-close-v3",
                    ]),
                    seed: 3,
                    ..mw
                },
            ),
        ]
    };
    for (name, spec) in sets {
        let dir = root.join(name);
        write_dataset(&dir, &spec)?;
        println!("wrote {} episodes to {}", spec.episodes, dir.display());
    }
    Ok(())
}
