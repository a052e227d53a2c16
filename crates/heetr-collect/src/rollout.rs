//! One expert rollout through an env server, written as it runs.

use heetr_data::{EpisodeWriter, Modality, Step};
use heetr_env::{EnvClient, EnvInfo, MakeSpec, Observation};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::episode::{episode_file, expected_info, failed_marker};
use crate::error::{CollectError, Result};
use crate::output::remove_stale_temps;
use crate::plan::Plan;
use crate::resume::{marker_key, write_marker};
use crate::seed::gaussian;
use crate::settings::Settings;
use crate::Progress;

#[derive(Debug, Clone, Copy)]
pub(crate) struct EpisodeOutcome {
    pub(crate) success: bool,
    /// Observations recorded (actions taken + 1).
    pub(crate) steps: u32,
    /// Actions sent to the simulator.
    pub(crate) actions: u32,
    /// Bytes of the written file (0 when nothing was kept).
    pub(crate) bytes: u64,
    pub(crate) kept: bool,
    /// A stop was asked for mid-episode: nothing was written, nothing counts.
    pub(crate) interrupted: bool,
}

pub(crate) fn run_episode(
    client: &mut EnvClient,
    current: &mut Option<(String, bool, EnvInfo)>,
    plan: &Plan,
    s: &Settings,
    task: &str,
    attempt: u64,
    progress: &dyn Progress,
) -> Result<EpisodeOutcome> {
    let video = plan.modalities.contains(&Modality::Video);
    let want_proprio = plan.modalities.contains(&Modality::Proprio);
    let want_action = plan.modalities.contains(&Modality::Action);
    let needs_make = !matches!(current, Some((t, v, _)) if t == task && *v == video);
    if needs_make {
        let spec = MakeSpec {
            suite: s.suite.name().into(),
            task: task.to_string(),
            cameras: if video { s.cameras.clone() } else { Vec::new() },
            height: s.resolution,
            width: s.resolution,
            max_steps: s.max_steps,
            options: s.make_options(),
        };
        let info = client.make(&spec)?;
        *current = Some((task.to_string(), video, info));
    }
    let env = current
        .as_ref()
        .map(|(_, _, e)| e.clone())
        .expect("made above");
    let mut info = expected_info(plan, s, Some(&env), task, attempt);
    let mut versions = client.hello().versions.clone();
    versions.extend(env.versions.clone());
    versions.insert("python".into(), client.hello().python.clone());
    versions.insert("heetr".into(), env!("CARGO_PKG_VERSION").into());
    info.versions = versions;

    let mut obs = client.reset(s.split, attempt, true)?;
    if let Some(v) = &obs.variation {
        for (k, val) in &v.details {
            info.extra.insert(k.clone(), val.clone());
        }
    }
    let path = episode_file(plan, task, s.split, attempt);
    remove_stale_temps(&path);
    let mut writer = EpisodeWriter::create(&path, info.clone())?;
    let mut rng = ChaCha8Rng::seed_from_u64(info.seed);
    let range: Vec<f64> = env
        .action_high
        .iter()
        .zip(&env.action_low)
        .map(|(h, l)| h - l)
        .collect();

    let mut consecutive = 0u32;
    let mut first_success: Option<u32> = None;
    let mut goal: Option<Vec<Vec<u8>>> = None;
    let mut recorded = 0u32;
    loop {
        // No step is in flight here, so the server stays usable (and is closed, not killed).
        if progress.should_stop() {
            drop(writer); // deletes the temp file
            return Ok(EpisodeOutcome {
                success: false,
                steps: 0,
                actions: recorded,
                bytes: 0,
                kept: false,
                interrupted: true,
            });
        }
        let clean = obs
            .expert_action
            .clone()
            .ok_or(CollectError::NoExpertAction)?;
        let action: Vec<f32> = clean
            .iter()
            .enumerate()
            .map(|(i, &a)| {
                let noisy = if s.noise > 0.0 {
                    a + s.noise * range[i] * gaussian(&mut rng)
                } else {
                    a
                };
                noisy.clamp(env.action_low[i], env.action_high[i]) as f32
            })
            .collect();
        if obs.success {
            consecutive += 1;
            if first_success.is_none() {
                first_success = Some(recorded);
                if video {
                    goal = Some(obs.images.iter().map(|i| i.data.clone()).collect());
                }
            }
        } else {
            consecutive = 0;
        }
        let stop = consecutive >= s.success_hold || obs.truncated || obs.t >= s.max_steps;
        if !stop {
            // The server steps and renders while this thread writes the current frame.
            let a64: Vec<f64> = action.iter().map(|&a| a as f64).collect();
            client.step_start(&a64, true)?;
        }
        push(&mut writer, &obs, want_proprio, want_action, &action)?;
        recorded += 1;
        if stop {
            break;
        }
        obs = client.step_finish()?;
    }
    let success = first_success.is_some();
    if s.only_successful && !success {
        drop(writer); // deletes the temp file
        let marker = failed_marker(plan, task, s.split, attempt);
        write_marker(&marker, &marker_key(plan, s, task, attempt))?;
        return Ok(EpisodeOutcome {
            success,
            steps: recorded,
            actions: recorded - 1,
            bytes: 0,
            kept: false,
            interrupted: false,
        });
    }
    if let Some(g) = goal {
        for (i, img) in g.iter().enumerate() {
            writer.set_goal(i, img)?;
        }
    }
    writer.finish(success, first_success)?;
    let bytes = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
    Ok(EpisodeOutcome {
        success,
        steps: recorded,
        actions: recorded - 1,
        bytes,
        kept: true,
        interrupted: false,
    })
}

fn push(
    writer: &mut EpisodeWriter,
    obs: &Observation,
    want_proprio: bool,
    want_action: bool,
    action: &[f32],
) -> Result<()> {
    let images: Vec<&[u8]> = obs.images.iter().map(|i| i.data.as_slice()).collect();
    let proprio: Vec<f32> = obs.proprio.iter().map(|&x| x as f32).collect();
    writer.push(Step {
        images: &images,
        proprio: want_proprio.then_some(proprio.as_slice()),
        action: want_action.then_some(action),
    })?;
    Ok(())
}
