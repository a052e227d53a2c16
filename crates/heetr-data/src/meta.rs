//! The `heetr.episode` metadata record: what an episode is, which modalities it holds, and what
//! made it. Stored as MCAP metadata (a flat string map indexed in the summary), so a reader learns
//! all of it without touching a chunk.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{DataError, Result};

/// Version of the episode layout (topics, metadata keys). Bumped on any incompatible change.
pub const SCHEMA_VERSION: u32 = 1;

/// The three modalities. Video may span several cameras. Ordered video, proprio, action (the
/// order messages list them in).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Modality {
    Video,
    Proprio,
    Action,
}

impl Modality {
    pub const ALL: [Modality; 3] = [Modality::Video, Modality::Proprio, Modality::Action];
    pub fn name(self) -> &'static str {
        match self {
            Modality::Video => "video",
            Modality::Proprio => "proprio",
            Modality::Action => "action",
        }
    }
    pub fn parse(s: &str) -> Option<Modality> {
        Modality::ALL.into_iter().find(|m| m.name() == s)
    }
}

impl std::fmt::Display for Modality {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CameraRole {
    /// The main third-person view (Meta-World `corner`, robosuite `agentview`).
    Primary,
    /// A camera mounted on the arm (robosuite `robot0_eye_in_hand`).
    Wrist,
    Other,
}

impl CameraRole {
    fn name(self) -> &'static str {
        match self {
            CameraRole::Primary => "primary",
            CameraRole::Wrist => "wrist",
            CameraRole::Other => "other",
        }
    }
    fn parse(s: &str) -> Option<Self> {
        [CameraRole::Primary, CameraRole::Wrist, CameraRole::Other]
            .into_iter()
            .find(|r| r.name() == s)
    }
}

/// One camera. Frames are stored rgb8, row-major HxWx3, and always upright: simulators that
/// render rotated or flipped frames are corrected before writing, and the record says so
/// (`camera.<name>.convention = upright`), so video from different sources never mixes orientations.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct CameraSpec {
    pub name: String,
    pub role: CameraRole,
    pub height: u32,
    pub width: u32,
}

impl CameraSpec {
    pub fn frame_bytes(&self) -> usize {
        self.height as usize * self.width as usize * 3
    }
}

/// A low-dimensional vector modality; its dimension is the number of element names.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct VectorSpec {
    pub names: Vec<String>,
}

impl VectorSpec {
    pub fn dim(&self) -> usize {
        self.names.len()
    }
}

/// What produced the actions (or, for video-only data, the motion).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PolicyInfo {
    /// `expert` (scripted), `human`, `learned`, `unknown`.
    pub kind: String,
    /// Action noise as a fraction of the action range (PLEX's convention); 0 for none.
    pub noise: f32,
}

/// Everything known about an episode before it is rolled out.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeInfo {
    pub episode_id: String,
    pub dataset: String,
    /// `metaworld`, `robosuite`, `robomimic`, ...
    pub source: String,
    pub task: String,
    /// Index of the task variation (initial-state draw), when the source has one.
    pub variation: Option<u64>,
    pub control_hz: f64,
    /// Empty means the episode has no video.
    pub cameras: Vec<CameraSpec>,
    /// `None` means the episode has no proprio channel at all.
    pub proprio: Option<VectorSpec>,
    /// `None` means the episode has no action channel at all (modally deficient).
    pub action: Option<VectorSpec>,
    pub seed: u64,
    pub policy: PolicyInfo,
    /// Versions of the packages that made the episode (`mujoco`, `metaworld`, ...): MuJoCo
    /// versions change expert success and even rendered frames.
    pub versions: BTreeMap<String, String>,
    /// Free-form string fields, e.g. `split = train`.
    pub extra: BTreeMap<String, String>,
}

/// Which modalities an episode holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Presence {
    pub video: bool,
    pub proprio: bool,
    pub action: bool,
}

impl Presence {
    /// The presence of a set of modalities (e.g. those present in at least one episode).
    pub fn of(present: impl IntoIterator<Item = Modality>) -> Self {
        let mut p = Presence::default();
        for m in present {
            match m {
                Modality::Video => p.video = true,
                Modality::Proprio => p.proprio = true,
                Modality::Action => p.action = true,
            }
        }
        p
    }
    pub fn has(&self, m: Modality) -> bool {
        match m {
            Modality::Video => self.video,
            Modality::Proprio => self.proprio,
            Modality::Action => self.action,
        }
    }
    /// Modally sufficient: percepts and actions.
    pub fn is_ms(&self) -> bool {
        self.action && (self.video || self.proprio)
    }
}

/// The full record: the info plus what the rollout produced.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeMeta {
    pub schema_version: u32,
    pub info: EpisodeInfo,
    pub num_steps: u32,
    pub success: bool,
    pub first_success_step: Option<u32>,
    pub t0_ns: u64,
    pub has: Presence,
}

impl EpisodeMeta {
    pub fn dt_ns(&self) -> u64 {
        (1e9 / self.info.control_hz).round() as u64
    }

    pub fn to_record(&self) -> BTreeMap<String, String> {
        let i = &self.info;
        let mut m = BTreeMap::new();
        let mut put = |k: &str, v: String| {
            m.insert(k.to_string(), v);
        };
        put("schema_version", self.schema_version.to_string());
        put("episode_id", i.episode_id.clone());
        put("dataset", i.dataset.clone());
        put("source", i.source.clone());
        put("task", i.task.clone());
        put(
            "variation",
            i.variation.map(|v| v.to_string()).unwrap_or_default(),
        );
        put("num_steps", self.num_steps.to_string());
        put("control_hz", i.control_hz.to_string());
        put("t0_ns", self.t0_ns.to_string());
        put("success", self.success.to_string());
        put(
            "first_success_step",
            self.first_success_step
                .map(|s| s.to_string())
                .unwrap_or_default(),
        );
        put("has.video", self.has.video.to_string());
        put("has.proprio", self.has.proprio.to_string());
        put("has.action", self.has.action.to_string());
        let cams: Vec<&str> = i.cameras.iter().map(|c| c.name.as_str()).collect();
        put("cameras", cams.join(","));
        for c in &i.cameras {
            put(&format!("camera.{}.role", c.name), c.role.name().into());
            put(&format!("camera.{}.convention", c.name), "upright".into());
            put(
                &format!("camera.{}.shape", c.name),
                format!("{}x{}x3", c.height, c.width),
            );
        }
        for (key, spec) in [("proprio", &i.proprio), ("action", &i.action)] {
            if let Some(s) = spec {
                put(&format!("{key}.dim"), s.dim().to_string());
                put(&format!("{key}.names"), s.names.join(","));
            }
        }
        put("seed", i.seed.to_string());
        put("policy.kind", i.policy.kind.clone());
        put("policy.noise", i.policy.noise.to_string());
        for (k, v) in &i.versions {
            put(&format!("version.{k}"), v.clone());
        }
        for (k, v) in &i.extra {
            put(&format!("extra.{k}"), v.clone());
        }
        m
    }

    pub fn from_record(path: &Path, m: &BTreeMap<String, String>) -> Result<Self> {
        let get = |k: &str| -> Result<&str> {
            m.get(k)
                .map(|s| s.as_str())
                .ok_or_else(|| DataError::meta(path, k, "missing"))
        };
        fn num<T: std::str::FromStr>(path: &Path, k: &str, v: &str) -> Result<T> {
            v.parse()
                .map_err(|_| DataError::meta(path, k, format!("`{v}` is not a valid number")))
        }
        let boolean = |k: &str| -> Result<bool> {
            match get(k)? {
                "true" => Ok(true),
                "false" => Ok(false),
                v => Err(DataError::meta(
                    path,
                    k,
                    format!("`{v}` is not `true` or `false`"),
                )),
            }
        };
        let opt_num = |k: &str| -> Result<Option<u64>> {
            match m.get(k).map(|s| s.as_str()) {
                None | Some("") => Ok(None),
                Some(v) => num(path, k, v).map(Some),
            }
        };

        let schema_version: u32 = num(path, "schema_version", get("schema_version")?)?;
        if schema_version > SCHEMA_VERSION {
            return Err(DataError::SchemaVersion {
                path: path.into(),
                found: schema_version,
                supported: SCHEMA_VERSION,
            });
        }
        let cameras_field = get("cameras")?;
        let mut cameras = Vec::new();
        for name in cameras_field.split(',').filter(|s| !s.is_empty()) {
            let role_key = format!("camera.{name}.role");
            let role = CameraRole::parse(get(&role_key)?).ok_or_else(|| {
                DataError::meta(path, &role_key, "expected primary, wrist or other")
            })?;
            let conv_key = format!("camera.{name}.convention");
            let conv = get(&conv_key)?;
            if conv != "upright" {
                return Err(DataError::meta(
                    path,
                    &conv_key,
                    format!("`{conv}`: only upright frames are stored"),
                ));
            }
            let shape_key = format!("camera.{name}.shape");
            let shape = get(&shape_key)?;
            let dims: Vec<&str> = shape.split('x').collect();
            let bad = || DataError::meta(path, &shape_key, format!("`{shape}` is not HxWx3"));
            if dims.len() != 3 || dims[2] != "3" {
                return Err(bad());
            }
            let height: u32 = dims[0].parse().map_err(|_| bad())?;
            let width: u32 = dims[1].parse().map_err(|_| bad())?;
            if height == 0 || width == 0 {
                return Err(bad());
            }
            cameras.push(CameraSpec {
                name: name.to_string(),
                role,
                height,
                width,
            });
        }
        let vector = |key: &str| -> Result<Option<VectorSpec>> {
            let dim_key = format!("{key}.dim");
            let Some(dim) = m.get(&dim_key) else {
                return Ok(None);
            };
            let dim: usize = num(path, &dim_key, dim)?;
            let names_key = format!("{key}.names");
            let names: Vec<String> = get(&names_key)?.split(',').map(String::from).collect();
            if names.len() != dim || dim == 0 {
                return Err(DataError::meta(
                    path,
                    &names_key,
                    format!("{} names for dimension {dim}", names.len()),
                ));
            }
            Ok(Some(VectorSpec { names }))
        };
        let prefixed = |prefix: &str| -> BTreeMap<String, String> {
            m.iter()
                .filter_map(|(k, v)| k.strip_prefix(prefix).map(|k| (k.to_string(), v.clone())))
                .collect()
        };
        let control_hz: f64 = num(path, "control_hz", get("control_hz")?)?;
        if !(control_hz.is_finite() && control_hz > 0.0) {
            return Err(DataError::meta(path, "control_hz", "must be positive"));
        }
        let info = EpisodeInfo {
            episode_id: get("episode_id")?.to_string(),
            dataset: get("dataset")?.to_string(),
            source: get("source")?.to_string(),
            task: get("task")?.to_string(),
            variation: opt_num("variation")?,
            control_hz,
            cameras,
            proprio: vector("proprio")?,
            action: vector("action")?,
            seed: num(path, "seed", get("seed")?)?,
            policy: PolicyInfo {
                kind: get("policy.kind")?.to_string(),
                noise: num(path, "policy.noise", get("policy.noise")?)?,
            },
            versions: prefixed("version."),
            extra: prefixed("extra."),
        };
        let has = Presence {
            video: boolean("has.video")?,
            proprio: boolean("has.proprio")?,
            action: boolean("has.action")?,
        };
        // The flags must agree with the declared specs, not only with the data (checked later).
        for (flag, declared, field) in [
            (has.video, !info.cameras.is_empty(), "has.video"),
            (has.proprio, info.proprio.is_some(), "has.proprio"),
            (has.action, info.action.is_some(), "has.action"),
        ] {
            if flag != declared {
                return Err(DataError::meta(
                    path,
                    field,
                    format!(
                        "says {flag} but the record {} this modality's shape",
                        if declared {
                            "declares"
                        } else {
                            "does not declare"
                        }
                    ),
                ));
            }
        }
        let num_steps: u32 = num(path, "num_steps", get("num_steps")?)?;
        let first_success_step = opt_num("first_success_step")?.map(|s| s as u32);
        if let Some(s) = first_success_step {
            if s >= num_steps {
                return Err(DataError::meta(
                    path,
                    "first_success_step",
                    format!("{s} is past the last step ({num_steps} steps)"),
                ));
            }
        }
        Ok(EpisodeMeta {
            schema_version,
            info,
            num_steps,
            success: boolean("success")?,
            first_success_step,
            t0_ns: num(path, "t0_ns", get("t0_ns")?)?,
            has,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presence_of_a_set_and_modally_sufficient() {
        use Modality::*;
        let p = Presence::of([Video, Action]);
        assert_eq!(
            p,
            Presence {
                video: true,
                proprio: false,
                action: true
            }
        );
        assert!(p.is_ms() && Presence::of([Proprio, Action]).is_ms());
        // video only (MD), actions without percepts, nothing: not MS
        for set in [&[Video][..], &[Action], &[Video, Proprio], &[]] {
            assert!(!Presence::of(set.iter().copied()).is_ms(), "{set:?}");
        }
        // messages list modalities in this order, by these names
        let mut all = [Action, Video, Proprio];
        all.sort();
        assert_eq!(
            all.iter().map(|m| m.to_string()).collect::<Vec<_>>(),
            ["video", "proprio", "action"]
        );
    }
}
