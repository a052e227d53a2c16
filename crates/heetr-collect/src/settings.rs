use std::path::PathBuf;

use heetr_data::Modality;
use heetr_env::Split;

use crate::error::{CollectError, Result};
use crate::output::{ensure_writable, trimmed};
use crate::suite::Suite;

/// Ready-made sets of datasets.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Preset {
    /// The paper's three datasets (section 3): `target/` (75 MS demos for each of the 5 ML45
    /// test tasks), `ms-pretrain/` (pick-out-of-hole, door-open, pick-place-wall, 15 MS each) and
    /// `md-pretrain/` (video only, 100 for each of the other 42 ML45 train tasks); successes only.
    Figure2,
}

const METAWORLD_HORIZON: u32 = 500;
/// Longest robosuite episode `heetr collect robosuite` accepts (the default is PLEX's 700).
const ROBOSUITE_MAX_STEPS: u32 = 10_000;

/// One `heetr collect` command as plain values (the CLI fills it from its flags). [`crate::collect`]
/// checks it before any server starts; the messages name the flags.
#[derive(Debug, Clone)]
pub struct CollectSpec {
    pub suite: Suite,
    /// Tasks as written (`door-lock` or `door-lock-v3`; robosuite names case-insensitive).
    pub tasks: Vec<String>,
    /// All tasks of a benchmark the server lists (`ml45-train`, `paper`, ...), before `tasks`.
    pub benchmark: Option<String>,
    /// Tasks of `benchmark` to leave out (as written; resolved like `tasks`).
    pub exclude: Vec<String>,
    /// Meta-World only: the paper's datasets instead of `tasks`/`episodes`/`modalities`; implies
    /// `only_successful`.
    pub preset: Option<Preset>,
    /// Episodes per task (kept episodes: successes only with `only_successful`).
    pub episodes: u32,
    /// Recorded modalities (duplicates are dropped; at least one). The CLI's comma-separated
    /// `--modalities` goes through [`parse_modalities`].
    pub modalities: Vec<Modality>,
    /// Gaussian action noise, std = noise x action range, clipped to the action box.
    pub noise: f64,
    pub cameras: Vec<String>,
    /// Square image size in pixels.
    pub resolution: u32,
    /// Seed of the action noise (and recorded in every episode).
    pub seed: u64,
    /// Env servers running in parallel.
    pub workers: usize,
    /// Output dataset directory (with a preset: the parent of its datasets).
    pub out: PathBuf,
    pub only_successful: bool,
    /// Stop an episode once success has held for this many consecutive steps.
    pub success_hold: u32,
    /// Stop an episode after this many actions.
    pub max_steps: u32,
    pub split: Split,
    /// Meta-World only: the fraction of each big mesh's faces the renderer draws, (0, 1]; 1 is
    /// the full meshes (heetr_env.meshes: the physics is the same at any value).
    pub mesh_detail: f64,
    /// Interpreter of the env server (default: `heetr_env::python::discover`'s search).
    pub python: Option<PathBuf>,
}

/// What every rollout of a command shares, checked.
#[derive(Debug, Clone)]
pub(crate) struct Settings {
    pub(crate) suite: Suite,
    pub(crate) cameras: Vec<String>,
    pub(crate) resolution: u32,
    pub(crate) noise: f64,
    pub(crate) seed: u64,
    pub(crate) split: Split,
    pub(crate) only_successful: bool,
    pub(crate) success_hold: u32,
    pub(crate) max_steps: u32,
    pub(crate) mesh_detail: f64,
}

impl Settings {
    /// The suite options of every `make`: only what differs from the server's defaults, so a
    /// server (or suite) that does not know an option never sees it.
    pub(crate) fn make_options(&self) -> serde_json::Map<String, serde_json::Value> {
        heetr_env::mesh_options(self.mesh_detail)
    }
}

/// `--modalities` as the command line writes it: a comma-separated subset of video, proprio,
/// action.
pub fn parse_modalities(s: &str) -> Result<Vec<Modality>> {
    let mut out = Vec::new();
    for part in s.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        out.push(Modality::parse(part).ok_or_else(|| {
            CollectError::Input(format!("unknown modality `{part}` in --modalities; use a comma-separated subset of video, proprio, action"))
        })?);
    }
    checked_modalities(&out)
}

/// The modalities to record, each once; at least one.
pub(crate) fn checked_modalities(ms: &[Modality]) -> Result<Vec<Modality>> {
    let mut out = Vec::new();
    for &m in ms {
        if !out.contains(&m) {
            out.push(m);
        }
    }
    if out.is_empty() {
        return Err(CollectError::Input(
            "--modalities is empty; use a comma-separated subset of video, proprio, action".into(),
        ));
    }
    Ok(out)
}

/// The flags both suites share, checked the same way.
pub(crate) fn settings(c: &CollectSpec) -> Result<Settings> {
    let bad = |msg: String| Err(CollectError::Input(msg));
    let horizon = match c.suite {
        Suite::Metaworld => METAWORLD_HORIZON,
        Suite::Robosuite => ROBOSUITE_MAX_STEPS,
    };
    if c.max_steps == 0 || c.max_steps > horizon {
        return bad(format!(
            "--max-steps {} is out of range: {} episodes have 1..={horizon} steps",
            c.max_steps,
            c.suite.label()
        ));
    }
    if c.resolution == 0 || c.resolution > 480 {
        return bad(format!(
            "--resolution {} is out of range 1..=480",
            c.resolution
        ));
    }
    if !(c.noise.is_finite() && c.noise >= 0.0) {
        return bad(format!("--noise {} must be a non-negative number", c.noise));
    }
    if c.workers == 0 {
        return bad("--workers must be at least 1".into());
    }
    if let Some(msg) = heetr_env::mesh_detail_error(c.mesh_detail) {
        return bad(msg);
    }
    if c.mesh_detail != 1.0 && c.suite != Suite::Metaworld {
        return bad(format!(
            "--mesh-detail is a Meta-World option; {} renders its full meshes",
            c.suite.label()
        ));
    }
    let cameras = trimmed(&c.cameras);
    if cameras.is_empty() {
        return bad(format!(
            "--camera is empty; name at least one camera, e.g. {}",
            c.suite.default_camera()
        ));
    }
    // Fail on an unusable output directory before starting any server.
    ensure_writable(&c.out)?;
    Ok(Settings {
        suite: c.suite,
        cameras,
        resolution: c.resolution,
        noise: c.noise,
        seed: c.seed,
        split: c.split,
        // the preset's datasets are successes only
        only_successful: c.only_successful || c.preset.is_some(),
        success_hold: c.success_hold.max(1),
        max_steps: c.max_steps,
        mesh_detail: c.mesh_detail,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn modalities_parse() {
        assert_eq!(parse_modalities("video").unwrap(), vec![Modality::Video]);
        assert_eq!(
            parse_modalities("video, proprio,action,video")
                .unwrap()
                .len(),
            3
        );
        let e = parse_modalities("video,depth").unwrap_err().to_string();
        assert!(
            e.contains("`depth`") && e.contains("video, proprio, action"),
            "{e}"
        );
        assert!(parse_modalities(",").is_err());
    }
}
