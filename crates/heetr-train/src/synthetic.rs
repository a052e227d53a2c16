//! Small learnable datasets without a simulator, for tests, benchmarks and the demo: a bright
//! square moves across a dark frame at a per-episode velocity; the action is that velocity
//! (in [-1, 1]) and proprio is the square's position. An MD dataset is the same videos with no
//! proprio or action channel.

use std::path::Path;

use heetr_data::fixtures;
use heetr_data::{EpisodeWriter, Step};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::error::Result;

/// What to generate.
#[derive(Debug, Clone)]
pub struct SyntheticSpec {
    /// Episodes to write.
    pub episodes: usize,
    /// Episode lengths are uniform in `min_steps..=max_steps`.
    pub min_steps: usize,
    /// See `min_steps`.
    pub max_steps: usize,
    /// Square image size.
    pub image: u32,
    /// Camera names, each showing the same scene (empty: no video, a proprio + action dataset).
    pub cameras: Vec<String>,
    /// Proprio dimension (0: absent). Values: position, then zeros.
    pub proprio_dim: usize,
    /// Action dimension (0: absent, an MD dataset). Values: velocity, then zeros.
    pub action_dim: usize,
    /// Task names; episodes cycle through them.
    pub tasks: Vec<String>,
    /// Seed.
    pub seed: u64,
}

impl Default for SyntheticSpec {
    fn default() -> Self {
        Self {
            episodes: 8,
            min_steps: 12,
            max_steps: 20,
            image: 16,
            cameras: vec!["corner".into()],
            proprio_dim: 4,
            action_dim: 2,
            tasks: vec!["synthetic".into()],
            seed: 0,
        }
    }
}

/// Writes `spec.episodes` episodes into `dir` (created).
pub fn write_dataset(dir: &Path, spec: &SyntheticSpec) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(crate::error::TrainError::io(dir))?;
    let mut rng = ChaCha8Rng::seed_from_u64(spec.seed);
    let s = spec.image as usize;
    for e in 0..spec.episodes {
        let steps = rng.gen_range(spec.min_steps..=spec.max_steps);
        let v: [f32; 2] = [rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0)];
        let p0: [f32; 2] = [rng.gen_range(0.0..s as f32), rng.gen_range(0.0..s as f32)];
        let task = spec.tasks[e % spec.tasks.len().max(1)].clone();
        let info = fixtures::info(
            &format!("ep{e:04}"),
            &task,
            spec.cameras
                .iter()
                .map(|c| fixtures::camera(c, spec.image, spec.image))
                .collect(),
            spec.proprio_dim,
            spec.action_dim,
        );
        let path = dir.join(format!("ep{e:04}.mcap"));
        let mut w = EpisodeWriter::create(&path, info)?;
        for t in 0..steps {
            let pos = |k: usize| (p0[k] + v[k] * t as f32).rem_euclid(s as f32);
            let (px, py) = (pos(0) as usize, pos(1) as usize);
            let mut frame = vec![20u8; s * s * 3];
            for dy in 0..3 {
                for dx in 0..3 {
                    let (x, y) = ((px + dx) % s, (py + dy) % s);
                    let i = (y * s + x) * 3;
                    frame[i] = 250;
                    frame[i + 1] = (128.0 + 120.0 * v[0]) as u8;
                    frame[i + 2] = (128.0 + 120.0 * v[1]) as u8;
                }
            }
            let mut p = vec![0f32; spec.proprio_dim];
            for (k, x) in p.iter_mut().take(2).enumerate() {
                *x = pos(k) / s as f32;
            }
            let mut a = vec![0f32; spec.action_dim];
            for (k, x) in a.iter_mut().take(2).enumerate() {
                *x = v[k];
            }
            let images: Vec<&[u8]> = spec.cameras.iter().map(|_| frame.as_slice()).collect();
            w.push(Step {
                images: &images,
                proprio: (spec.proprio_dim > 0).then_some(p.as_slice()),
                action: (spec.action_dim > 0).then_some(a.as_slice()),
            })?;
        }
        w.finish(true, Some(steps as u32 - 1))?;
    }
    Ok(())
}
