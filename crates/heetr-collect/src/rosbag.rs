//! `heetr import rosbag BAG... --mapping MAP.toml --out DIR`: ROS 2 bags (MCAP storage) as MCAP
//! episodes, written by heetr-data's `EpisodeWriter`, then indexed like any dataset.
//!
//! The mapping TOML says which topics are cameras, proprio and action ([`Mapping`]). The bags are
//! decoded in Python (`python -m heetr_env.rosbag`: `mcap` + `mcap-ros2-support`) behind
//! heetr-env's client, which reads every mapped message once and synchronises the streams on the
//! primary camera's clock before anything is written; chunks of steps then stream through the
//! streamed importers' shared writer and resume triage (`crate::streamed`). Mapping reference,
//! sync and split rules, resume: docs/IMPORT.md.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::time::Instant;

use heetr_data::{CameraRole, CameraSpec, EpisodeInfo, PolicyInfo, VectorSpec};
use heetr_env::robomimic::CameraShape;
use heetr_env::rosbag::{OpenInfo, RosbagReader, NEXT_TIMEOUT};
use heetr_env::stream::{next_chunk, Layout};
use serde::{Deserialize, Serialize};

use crate::error::{io, CollectError, Result};
use crate::output::{dataset_name, ensure_writable, file_safe};
use crate::streamed::{self, triage, write_episode, Job};
use crate::summary::StreamSummary;
use crate::Progress;

/// `source` of the episodes this importer writes, and the `extra` key naming their bag.
const SOURCE: &str = "rosbag";
const SOURCE_BAG: &str = "source_bag";

/// One `heetr import rosbag` command as plain values.
#[derive(Debug, Clone)]
pub struct RosbagSpec {
    /// Bags: `.mcap` files or rosbag2 directories (metadata.yaml + .mcap files).
    pub bags: Vec<PathBuf>,
    /// The mapping TOML.
    pub mapping: PathBuf,
    /// Output dataset directory.
    pub out: PathBuf,
    /// Frames are centre-cropped to this aspect and resized to (height, width).
    pub size: (u32, u32),
    /// A pause longer than this (seconds) between primary frames starts a new episode.
    pub split_gap: Option<f64>,
    /// Rewrite episodes of these bags that an earlier import wrote with other settings.
    pub overwrite: bool,
    /// Python interpreter with mcap + mcap-ros2-support.
    pub python: Option<PathBuf>,
}

/// The mapping TOML (docs/IMPORT.md, "Mapping TOML"). Unknown keys are errors.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Mapping {
    /// Task name of every episode.
    pub task: String,
    /// Cameras: the first, or the one with `role = "primary"`, is the clock.
    #[serde(default)]
    pub cameras: Vec<CameraMap>,
    pub proprio: Option<VectorMap>,
    pub action: Option<VectorMap>,
    /// Control rate written to the episodes (default: 1 / the median primary frame interval).
    pub control_hz: Option<f64>,
    /// Who made the actions: `human` (teleoperation), `expert`, `learned`, `unknown` (default).
    pub policy: Option<String>,
}

/// One camera: a sensor_msgs/msg/Image or CompressedImage topic.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraMap {
    /// The episode's camera name (`/camera/<name>/image`).
    pub name: String,
    pub topic: String,
    /// `primary`, `wrist` or `other` (default: primary for the first camera, else other).
    pub role: Option<String>,
}

/// A vector stream: a topic and the fields whose numbers make it up.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VectorMap {
    pub topic: String,
    /// One dotted field path (`linear`, `pose.position`); shorthand for `fields = [field]`.
    pub field: Option<String>,
    /// Dotted field paths, concatenated in order. Default for sensor_msgs/msg/JointState:
    /// `["position"]`.
    pub fields: Option<Vec<String>>,
    /// sensor_msgs/msg/JointState only: these joints, in this order, matched by name in every
    /// message (default: all joints in the first message's order).
    pub joints: Option<Vec<String>>,
}

impl VectorMap {
    fn fields(&self) -> Vec<String> {
        match (&self.field, &self.fields) {
            (Some(f), _) => vec![f.clone()],
            (None, Some(f)) => f.clone(),
            (None, None) => Vec::new(),
        }
    }
    fn describe(&self) -> String {
        let f = self.fields();
        if f.is_empty() {
            self.topic.clone()
        } else {
            format!("{}[{}]", self.topic, f.join(","))
        }
    }
}

impl Mapping {
    /// Read and check a mapping file; errors name the file and the key.
    pub fn load(path: &Path) -> Result<Mapping> {
        let text = std::fs::read_to_string(path).map_err(io(format!(
            "cannot read the mapping {} (--mapping)",
            path.display()
        )))?;
        let m: Mapping = toml::from_str(&text).map_err(|e| {
            CollectError::Input(format!(
                "{}: {}; see docs/IMPORT.md, section rosbag, for the mapping keys",
                path.display(),
                e.to_string().trim().replace('\n', " ")
            ))
        })?;
        m.check(path)?;
        Ok(m)
    }

    fn check(&self, path: &Path) -> Result<()> {
        let bad = |what: String| Err(CollectError::Input(format!("{}: {what}", path.display())));
        if self.task.trim().is_empty() {
            return bad("task is empty; name the task (task = \"pick-cube\")".into());
        }
        if self.cameras.is_empty() {
            return bad(
                "no [[cameras]]; map at least one image topic: its frames are the steps".into(),
            );
        }
        let mut names = BTreeSet::new();
        for c in &self.cameras {
            if c.name.is_empty() || file_safe(&c.name) != c.name {
                return bad(format!(
                    "camera name {:?} must be non-empty and only [A-Za-z0-9_-]",
                    c.name
                ));
            }
            if !names.insert(c.name.as_str()) {
                return bad(format!("camera {:?} is mapped twice", c.name));
            }
            if let Some(r) = &c.role {
                if role(r).is_none() {
                    return bad(format!(
                        "camera {} role {r:?}: use primary, wrist or other",
                        c.name
                    ));
                }
            }
        }
        let primaries = self
            .cameras
            .iter()
            .filter(|c| c.role.as_deref() == Some("primary"))
            .count();
        if primaries > 1 {
            return bad("more than one camera has role = \"primary\"; the primary camera is the clock, name one".into());
        }
        for (key, v) in [("proprio", &self.proprio), ("action", &self.action)] {
            let Some(v) = v else { continue };
            if v.field.is_some() && v.fields.is_some() {
                return bad(format!("[{key}] has both field and fields; use one"));
            }
            if v.fields.as_ref().is_some_and(|f| f.is_empty()) {
                return bad(format!("[{key}] fields is empty"));
            }
            if v.joints.as_ref().is_some_and(|j| j.is_empty()) {
                return bad(format!(
                    "[{key}] joints is empty; leave it out for all joints"
                ));
            }
        }
        if let Some(hz) = self.control_hz {
            if !(hz.is_finite() && hz > 0.0) {
                return bad(format!("control_hz = {hz}: must be positive"));
            }
        }
        if let Some(p) = &self.policy {
            if !["human", "expert", "learned", "unknown"].contains(&p.as_str()) {
                return bad(format!(
                    "policy = {p:?}: use human, expert, learned or unknown"
                ));
            }
        }
        Ok(())
    }

    /// The primary camera: `role = "primary"`, else the first.
    pub fn primary(&self) -> &str {
        self.cameras
            .iter()
            .find(|c| c.role.as_deref() == Some("primary"))
            .unwrap_or(&self.cameras[0])
            .name
            .as_str()
    }

    /// The JSON the reader's `open` takes.
    fn to_reader(&self, path: &Path) -> serde_json::Value {
        let vector = |v: &Option<VectorMap>| {
            v.as_ref().map(
                |v| serde_json::json!({"topic": v.topic, "fields": v.fields(), "joints": v.joints}),
            )
        };
        let primary = self.primary();
        serde_json::json!({
            "source": path.display().to_string(),
            "cameras": self.cameras.iter().map(|c| serde_json::json!({
                "name": c.name, "topic": c.topic,
                "role": if c.name == primary { "primary" } else { c.role.as_deref().unwrap_or("other") },
            })).collect::<Vec<_>>(),
            "proprio": vector(&self.proprio),
            "action": vector(&self.action),
        })
    }

    /// Every topic the mapping reads.
    fn mapped_topics(&self) -> BTreeSet<String> {
        let mut t: BTreeSet<String> = self.cameras.iter().map(|c| c.topic.clone()).collect();
        t.extend(
            self.proprio
                .iter()
                .chain(&self.action)
                .map(|v| v.topic.clone()),
        );
        t
    }

    /// `extra.topics`: what was mapped, so a rerun with another mapping is noticed.
    fn topics(&self) -> String {
        let mut parts: Vec<String> = self
            .cameras
            .iter()
            .map(|c| format!("{}={}", c.name, c.topic))
            .collect();
        if let Some(p) = &self.proprio {
            parts.push(format!("proprio={}", p.describe()));
        }
        if let Some(a) = &self.action {
            parts.push(format!("action={}", a.describe()));
        }
        parts.join(";")
    }
}

fn role(s: &str) -> Option<CameraRole> {
    match s {
        "primary" => Some(CameraRole::Primary),
        "wrist" => Some(CameraRole::Wrist),
        "other" => Some(CameraRole::Other),
        _ => None,
    }
}

/// The episode file stem of a bag: its file name without `.mcap`, or its directory's name.
fn bag_stem(bag: &Path) -> String {
    let name = if bag.is_dir() {
        bag.file_name()
    } else {
        bag.file_stem()
    };
    file_safe(&name.unwrap_or_default().to_string_lossy())
}

/// Import `spec.bags` into `spec.out` and index it. Every bag is read and checked before the
/// first episode is written, so bad input leaves `--out` as it was.
pub fn import_rosbag(spec: &RosbagSpec, progress: &dyn Progress) -> Result<StreamSummary> {
    if spec.bags.is_empty() {
        return Err(CollectError::Input(
            "no bag given; pass a rosbag2 directory or an .mcap file".into(),
        ));
    }
    let mut bags = Vec::with_capacity(spec.bags.len());
    for b in &spec.bags {
        if !b.exists() {
            return Err(CollectError::Input(format!(
                "{}: no such file or directory; pass a rosbag2 directory (metadata.yaml + .mcap files) or an .mcap file",
                b.display()
            )));
        }
        bags.push(
            b.canonicalize()
                .map_err(io(format!("cannot resolve {}", b.display())))?,
        );
    }
    let mut stems: BTreeMap<String, &Path> = BTreeMap::new();
    for b in &bags {
        if let Some(other) = stems.insert(bag_stem(b), b) {
            return Err(CollectError::Input(format!(
                "{} and {} would both write episodes named {}_*.mcap; rename one, or import them into separate --out directories",
                other.display(),
                b.display(),
                bag_stem(b)
            )));
        }
    }
    let mapping = Mapping::load(&spec.mapping)?;
    if let Some(g) = spec.split_gap {
        if !(g.is_finite() && g > 0.0) {
            return Err(CollectError::Input(format!(
                "--split-gap {g}: must be a positive number of seconds"
            )));
        }
    }
    if spec.size.0 == 0 || spec.size.1 == 0 {
        return Err(CollectError::Input(
            "--size: height and width must be positive".into(),
        ));
    }

    let python = heetr_env::python::discover(spec.python.as_deref())?;
    let what = format!("reading {}", bags[0].display());
    let mut reader = RosbagReader::spawn(&python, what)?;
    let info = reader.open(
        &bags,
        &mapping.to_reader(&spec.mapping),
        spec.size,
        spec.split_gap,
    )?;
    for w in &info.warnings {
        progress.warning(w);
    }
    ensure_writable(&spec.out)?;
    let planned = plan(spec, &mapping, &info, reader.hello())?;
    let index: BTreeMap<PathBuf, usize> = planned
        .iter()
        .enumerate()
        .map(|(i, j)| (j.path.clone(), i))
        .collect();
    let selected = planned.len();
    let ours = |i: &EpisodeInfo| i.source == SOURCE;
    let (todo, done) = triage(
        &spec.out,
        planned,
        &ours,
        "ROS 2 bags",
        spec.overwrite,
        progress,
    )?;

    let layout = Layout {
        cameras: mapping
            .cameras
            .iter()
            .map(|c| CameraShape {
                name: c.name.clone(),
                height: spec.size.0,
                width: spec.size.1,
            })
            .collect(),
        proprio: info.bags[0].names.get("proprio").map(Vec::len),
        action: info.bags[0].names.get("action").map(Vec::len),
    };
    progress.start(selected as u64);
    progress.advance(done as u64);
    let started = Instant::now();
    let (mut steps, mut bytes, mut written) = (0u64, 0u64, 0usize);
    for job in &todo {
        if progress.should_stop() {
            break;
        }
        let res = reader
            .start(index[&job.path])
            .map_err(CollectError::from)
            .and_then(|()| {
                let source = &mut reader.source;
                write_episode(
                    job,
                    &layout,
                    |max| Ok(next_chunk(source, max, &layout, NEXT_TIMEOUT)?),
                    progress,
                )
            });
        match res {
            Ok(Some((s, b))) => {
                steps += s;
                bytes += b;
                written += 1;
                progress.advance(1);
                progress.status(&format!("{steps} steps"));
            }
            Ok(None) => break, // asked to stop: the episode in flight is dropped
            // the stop reached the reader too (Ctrl-C signals the whole foreground group)
            Err(_) if progress.should_stop() => break,
            Err(e) => {
                progress.finish();
                let _ = reader.close();
                return Err(CollectError::Import {
                    file: PathBuf::from(&job.info.extra[SOURCE_BAG]),
                    out: spec.out.clone(),
                    source: Box::new(e),
                });
            }
        }
    }
    progress.finish();
    let _ = reader.close();
    let secs = started.elapsed().as_secs_f64();
    let stopped = progress.should_stop() && written < todo.len();
    let episodes = streamed::finish(&spec.out, stopped, done, written, selected)?;
    Ok(StreamSummary {
        out: spec.out.clone(),
        episodes,
        already_there: done,
        imported: written,
        selected,
        source: bags[0].clone(),
        tasks: vec![(mapping.task.trim().to_string(), written)],
        cameras: layout.cameras.clone(),
        steps,
        bytes,
        secs,
        mapped: mapped_lines(&mapping, &info),
        dropped: unmapped(&mapping, &info),
        failed: Vec::new(),
    })
}

/// What the summary says was mapped: one line per camera and vector, and the sync.
fn mapped_lines(mapping: &Mapping, info: &OpenInfo) -> Vec<String> {
    let bag = &info.bags[0];
    let mut out: Vec<String> = bag
        .cameras
        .iter()
        .map(|c| {
            let src = c
                .source_shape
                .as_ref()
                .map(|s| format!(", {}x{} in the bag", s[0], s[1]))
                .unwrap_or_default();
            format!("{} <- {} ({}{src})", c.name, c.topic, c.msg_type)
        })
        .collect();
    for (key, v) in [("proprio", &mapping.proprio), ("action", &mapping.action)] {
        if let (Some(v), Some(names)) = (v, bag.names.get(key)) {
            out.push(format!(
                "{key} <- {} ({}: {})",
                v.describe(),
                names.len(),
                names.join(" ")
            ));
        }
    }
    let dropped: usize = info.episodes.iter().map(|e| e.dropped_leading).sum();
    out.push(format!(
        "{} episode(s) from {} bag(s), one step per {} frame, other streams: the latest message at or before it; {dropped} leading frame(s) dropped (before a mapped stream's first message)",
        info.episodes.len(),
        info.bags.len(),
        bag.primary
    ));
    out
}

/// The bags' topics the mapping does not read.
fn unmapped(mapping: &Mapping, info: &OpenInfo) -> Vec<String> {
    let mapped = mapping.mapped_topics();
    let mut all: BTreeMap<&String, &String> = BTreeMap::new();
    for b in &info.bags {
        all.extend(b.topics.iter());
    }
    all.into_iter()
        .filter(|(t, _)| !mapped.contains(*t))
        .map(|(t, ty)| format!("{t} ({ty})"))
        .collect()
}

fn plan(
    spec: &RosbagSpec,
    mapping: &Mapping,
    info: &OpenInfo,
    hello: &heetr_env::Hello,
) -> Result<Vec<Job>> {
    let primary = mapping.primary();
    let cameras: Vec<CameraSpec> = mapping
        .cameras
        .iter()
        .map(|c| CameraSpec {
            name: c.name.clone(),
            role: if c.name == primary {
                CameraRole::Primary
            } else {
                c.role
                    .as_deref()
                    .and_then(role)
                    .unwrap_or(CameraRole::Other)
            },
            height: spec.size.0,
            width: spec.size.1,
        })
        .collect();
    let mut versions: BTreeMap<String, String> = info.versions.clone();
    versions.insert("python".into(), hello.python.clone());
    versions.insert("heetr".into(), env!("CARGO_PKG_VERSION").into());
    let dataset = dataset_name(&spec.out);
    // names go into a comma-separated metadata field
    let names = |v: &Vec<String>| VectorSpec {
        names: v.iter().map(|n| n.replace(',', "_")).collect(),
    };
    let mut out: Vec<Job> = Vec::with_capacity(info.episodes.len());
    for e in &info.episodes {
        let bag = &info.bags[e.bag];
        let stem = format!("{}_{:03}", bag_stem(Path::new(&bag.path)), e.segment);
        let mut extra = BTreeMap::new();
        extra.insert(SOURCE_BAG.into(), bag.path.clone());
        extra.insert("source_files".into(), bag.files.join(","));
        extra.insert("topics".into(), mapping.topics());
        extra.insert("primary_camera".into(), primary.to_string());
        extra.insert("segment".into(), e.segment.to_string());
        extra.insert("start_ns".into(), e.start_ns.to_string());
        extra.insert("end_ns".into(), e.end_ns.to_string());
        extra.insert(
            "dropped_leading_frames".into(),
            e.dropped_leading.to_string(),
        );
        extra.insert(
            "split_gap".into(),
            spec.split_gap.map(|g| g.to_string()).unwrap_or_default(),
        );
        extra.insert("sync".into(), "latest_at_or_before_primary_log_time".into());
        extra.insert("image_convention".into(), "upright".into());
        for c in &bag.cameras {
            extra.insert(format!("camera_{}_msg_type", c.name), c.msg_type.clone());
        }
        let vector = |key: &str, m: &Option<VectorMap>| {
            m.as_ref().and_then(|_| bag.names.get(key)).map(names)
        };
        let info_ep = EpisodeInfo {
            episode_id: stem.clone(),
            dataset: dataset.clone(),
            source: SOURCE.into(),
            task: mapping.task.trim().to_string(),
            variation: None,
            control_hz: mapping.control_hz.unwrap_or(e.control_hz),
            cameras: cameras.clone(),
            proprio: vector("proprio", &mapping.proprio),
            action: vector("action", &mapping.action),
            seed: 0,
            policy: PolicyInfo {
                kind: mapping.policy.clone().unwrap_or_else(|| "unknown".into()),
                noise: 0.0,
            },
            versions: versions.clone(),
            extra,
        };
        // every bag must give the same widths (one dataset, one layout)
        if let Some(first) = out.first() {
            for (what, a, b) in [
                ("proprio", &first.info.proprio, &info_ep.proprio),
                ("action", &first.info.action, &info_ep.action),
            ] {
                let (a, b) = (a.as_ref().map(|v| v.dim()), b.as_ref().map(|v| v.dim()));
                if a != b {
                    return Err(CollectError::Input(format!(
                        "{} gives {what} width {} but {} gives {}; map the same fields (or list joints = [...]) for every bag",
                        bag.path,
                        b.unwrap_or(0),
                        first.info.extra[SOURCE_BAG],
                        a.unwrap_or(0),
                    )));
                }
            }
        }
        out.push(Job {
            path: spec.out.join(format!("{stem}.mcap")),
            label: format!("{} segment {}", bag.path, e.segment),
            info: info_ep,
            steps: Some(e.steps),
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Mapping> {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("map.toml");
        std::fs::write(&p, text).unwrap();
        Mapping::load(&p)
    }

    #[test]
    fn a_mapping_parses_and_names_its_topics() {
        let m = parse(
            r#"
task = "pick"
[[cameras]]
name = "front"
topic = "/cam/front"
[[cameras]]
name = "wrist"
topic = "/cam/wrist"
role = "wrist"
[proprio]
topic = "/joint_states"
joints = ["a", "b"]
[action]
topic = "/cmd_vel"
fields = ["linear", "angular.z"]
"#,
        )
        .unwrap();
        assert_eq!(m.primary(), "front");
        assert_eq!(
            m.topics(),
            "front=/cam/front;wrist=/cam/wrist;proprio=/joint_states;action=/cmd_vel[linear,angular.z]"
        );
        let j = m.to_reader(Path::new("map.toml"));
        assert_eq!(j["cameras"][0]["role"], "primary");
        assert_eq!(j["cameras"][1]["role"], "wrist");
        assert_eq!(j["action"]["fields"][1], "angular.z");
        assert_eq!(j["proprio"]["joints"][1], "b");
    }

    #[test]
    fn bad_mappings_name_the_file_and_the_key() {
        for (text, want) in [
            ("task = \"t\"\n", "no [[cameras]]"),
            (
                "task = \"t\"\n[[cameras]]\nname = \"f\"\ntopic = \"/a\"\nrole = \"side\"\n",
                "role \"side\"",
            ),
            (
                "task = \"t\"\n[[cameras]]\nname = \"f\"\ntopic = \"/a\"\ntopc = \"/b\"\n",
                "topc",
            ),
            (
                "task = \"t\"\n[[cameras]]\nname = \"f g\"\ntopic = \"/a\"\n",
                "[A-Za-z0-9_-]",
            ),
            (
                "task = \"t\"\n[[cameras]]\nname = \"f\"\ntopic = \"/a\"\n[action]\ntopic = \"/c\"\nfield = \"x\"\nfields = [\"y\"]\n",
                "both field and fields",
            ),
        ] {
            let e = parse(text).unwrap_err().to_string();
            assert!(e.contains("map.toml") && e.contains(want), "{text}: {e}");
        }
    }

    #[test]
    fn bag_stems() {
        assert_eq!(bag_stem(Path::new("/x/run 1.mcap")), "run_1");
    }
}
