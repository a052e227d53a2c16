//! Save and load: `<dir>/model.safetensors` (every parameter and BatchNorm running statistic,
//! named by its module path, e.g. `gpt.blocks.0.attn.qkv.weight`), `<dir>/config.json`, and
//! `<dir>/param_ids.json` (so a saved [`crate::Optimizer`] finds its parameters again).
//!
//! Loading is strict: before anything is applied, the file's header is compared with the
//! model's tensors, and a shape mismatch (naming the tensor and both shapes), a missing tensor or
//! an unexpected one is an error.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param, ParamId};
use burn::store::{ModuleSnapshot, SafetensorsStore};
use burn::tensor::{Device, Tensor};

use crate::config::ModelConfig;
use crate::error::{HeetrError, Result};
use crate::model::Heetr;

/// Weights file name inside a checkpoint directory.
pub const WEIGHTS_FILE: &str = "model.safetensors";
/// Config file name inside a checkpoint directory.
pub const CONFIG_FILE: &str = "config.json";
/// Parameter ids by tensor path: burn keys optimizer state by parameter id, so a reloaded model
/// gets its saved ids back and a saved [`crate::Optimizer`] resumes with its moments.
pub const IDS_FILE: &str = "param_ids.json";

/// A run directory's checkpoints live in `<run>/checkpoints`: `step-NNNNNN` per kept step and
/// `best` (lowest validation score by the run's `train.best_metric`, by default the action loss;
/// its `state.json` says which). The trainer writes this layout; eval and `--init` read it.
pub const RUN_CHECKPOINTS: &str = "checkpoints";
/// Prefix of the step checkpoints' directory names.
pub const STEP_PREFIX: &str = "step-";
/// The best checkpoint's directory name.
pub const BEST: &str = "best";

/// Which checkpoint of a run directory a path stands for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pick {
    /// The newest step checkpoint (eval's default: the number a run ends with).
    Last,
    /// `best`; an error when the run has none.
    Best,
    /// `best`, else the newest step (fine-tuning's `--init`).
    BestElseLast,
}

/// A checkpoint directory chosen from what a user gave, and how it was chosen.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Chosen {
    /// Holds `config.json` and `model.safetensors`.
    pub dir: PathBuf,
    /// `final`, or `best-val` (chosen by the run's validation metric), so a number selected over
    /// checkpoints is never mistaken for a final one.
    pub label: String,
}

/// True when `dir` holds a checkpoint (config and weights).
pub fn is_checkpoint(dir: &Path) -> bool {
    dir.join(CONFIG_FILE).is_file() && dir.join(WEIGHTS_FILE).is_file()
}

/// A run directory's step checkpoints (complete ones: config and weights), oldest first.
pub fn step_checkpoints(run: &Path) -> Vec<(u64, PathBuf)> {
    let mut v: Vec<(u64, PathBuf)> = std::fs::read_dir(run.join(RUN_CHECKPOINTS))
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| {
            let n = e.file_name().to_string_lossy().to_string();
            let step = n.strip_prefix(STEP_PREFIX)?.parse().ok()?;
            is_checkpoint(&e.path()).then(|| (step, e.path()))
        })
        .collect();
    v.sort();
    v
}

/// Accepts a checkpoint directory, a file inside one, or a run directory, and picks from a run
/// directory by `pick`. A checkpoint directory given directly is itself, labelled `final`,
/// unless `pick` is [`Pick::Best`] and it is a run directory too.
pub fn choose(path: &Path, pick: Pick) -> Result<Chosen> {
    let err = |msg: String| HeetrError::Checkpoint {
        path: path.display().to_string(),
        msg,
    };
    if !path.exists() {
        return Err(err("does not exist".into()));
    }
    let fin = |dir: PathBuf| Chosen {
        dir,
        label: "final".into(),
    };
    if path.is_file() {
        let dir = path.parent().unwrap_or(Path::new(".")).to_path_buf();
        if !is_checkpoint(&dir) {
            return Err(err(format!(
                "{} is not a checkpoint directory (needs {CONFIG_FILE} and {WEIGHTS_FILE})",
                dir.display()
            )));
        }
        return Ok(fin(dir));
    }
    if is_checkpoint(path) && pick != Pick::Best {
        return Ok(fin(path.to_path_buf()));
    }
    let ckpts = path.join(RUN_CHECKPOINTS);
    if !ckpts.is_dir() {
        return Err(err(format!(
            "neither a checkpoint directory ({CONFIG_FILE} + {WEIGHTS_FILE}) nor a run directory with {RUN_CHECKPOINTS}/"
        )));
    }
    let steps = step_checkpoints(path);
    let best = ckpts.join(BEST);
    let best = || Chosen {
        dir: best.clone(),
        label: "best-val".into(),
    };
    match pick {
        Pick::Best | Pick::BestElseLast if is_checkpoint(&ckpts.join(BEST)) => Ok(best()),
        Pick::Best => Err(err(format!(
            "the run has no {RUN_CHECKPOINTS}/{BEST} (did validation ever run?)"
        ))),
        Pick::Last | Pick::BestElseLast => match steps.last() {
            Some((_, p)) => Ok(fin(p.clone())),
            None => Err(err(format!(
                "the run has no checkpoints in {RUN_CHECKPOINTS}/ yet"
            ))),
        },
    }
}

#[derive(Default)]
struct IdCollector {
    path: Vec<String>,
    ids: BTreeMap<String, u64>,
}
impl ModuleVisitor for IdCollector {
    fn enter_module(&mut self, name: &str, _: &str) {
        self.path.push(name.to_string());
    }
    fn exit_module(&mut self, _: &str, _: &str) {
        self.path.pop();
    }
    fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
        self.ids.insert(self.path.join("."), p.id.val());
    }
}

struct IdSetter {
    path: Vec<String>,
    ids: BTreeMap<String, u64>,
}
impl ModuleMapper for IdSetter {
    fn enter_module(&mut self, name: &str, _: &str) {
        self.path.push(name.to_string());
    }
    fn exit_module(&mut self, _: &str, _: &str) {
        self.path.pop();
    }
    fn map_float<const D: usize>(&mut self, p: Param<Tensor<D>>) -> Param<Tensor<D>> {
        match self.ids.get(&self.path.join(".")) {
            Some(&id) => {
                let (_, value, mapper) = p.consume();
                Param::from_mapped_value(ParamId::from(id), value, mapper)
            }
            None => p,
        }
    }
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> HeetrError + '_ {
    move |source| HeetrError::Io {
        path: path.display().to_string(),
        source,
    }
}

/// Tensor names and shapes from a safetensors header (8-byte LE length, then JSON).
pub fn read_safetensors_shapes(path: &Path) -> Result<BTreeMap<String, Vec<usize>>> {
    use std::io::Read;
    let bad = |msg: String| HeetrError::Checkpoint {
        path: path.display().to_string(),
        msg,
    };
    let mut f = std::fs::File::open(path).map_err(io(path))?;
    let mut len = [0u8; 8];
    f.read_exact(&mut len).map_err(io(path))?;
    let len = u64::from_le_bytes(len);
    if len > 100 << 20 {
        return Err(bad(format!("header length {len} is implausible")));
    }
    let mut hdr = vec![0u8; len as usize];
    f.read_exact(&mut hdr).map_err(io(path))?;
    let v: serde_json::Value = serde_json::from_slice(&hdr).map_err(|e| bad(e.to_string()))?;
    let obj = v
        .as_object()
        .ok_or_else(|| bad("header is not a JSON object".into()))?;
    let mut out = BTreeMap::new();
    for (name, t) in obj {
        if name == "__metadata__" {
            continue;
        }
        let shape = t
            .get("shape")
            .and_then(|s| s.as_array())
            .ok_or_else(|| bad(format!("tensor `{name}` has no shape")))?
            .iter()
            .map(|d| d.as_u64().map(|d| d as usize))
            .collect::<Option<Vec<_>>>()
            .ok_or_else(|| bad(format!("tensor `{name}` has a bad shape")))?;
        out.insert(name.clone(), shape);
    }
    Ok(out)
}

impl Heetr {
    /// The model's tensor names and shapes, as written by [`Heetr::save`].
    pub fn tensor_shapes(&self) -> BTreeMap<String, Vec<usize>> {
        self.sync_buffers();
        self.collect(None, None, false)
            .into_iter()
            .map(|t| (t.name.clone(), t.shape.to_vec()))
            .collect()
    }

    /// Writes `dir/model.safetensors` and `dir/config.json` (creating `dir`).
    pub fn save(&self, dir: impl AsRef<Path>) -> Result<()> {
        let dir = dir.as_ref();
        self.sync_buffers();
        std::fs::create_dir_all(dir).map_err(io(dir))?;
        let cfg_path = dir.join(CONFIG_FILE);
        std::fs::write(&cfg_path, serde_json::to_vec_pretty(self.config())?)
            .map_err(io(&cfg_path))?;
        let mut ids = IdCollector::default();
        self.visit(&mut ids);
        let ids_path = dir.join(IDS_FILE);
        std::fs::write(&ids_path, serde_json::to_vec(&ids.ids)?).map_err(io(&ids_path))?;
        let w = dir.join(WEIGHTS_FILE);
        let mut store = SafetensorsStore::from_file(&w).overwrite(true);
        self.save_into(&mut store)
            .map_err(|e| HeetrError::Checkpoint {
                path: w.display().to_string(),
                msg: e.to_string(),
            })
    }

    /// Builds the model from `dir/config.json` and loads `dir/model.safetensors` strictly.
    pub fn load(dir: impl AsRef<Path>, device: &Device) -> Result<Self> {
        let dir = dir.as_ref();
        let cfg_path = dir.join(CONFIG_FILE);
        let bytes = std::fs::read(&cfg_path).map_err(io(&cfg_path))?;
        let cfg: ModelConfig = serde_json::from_slice(&bytes)?;
        let mut m = Heetr::new(&cfg, device)?;
        m.load_weights(dir.join(WEIGHTS_FILE))?;
        let ids_path = dir.join(IDS_FILE);
        if ids_path.exists() {
            let ids: BTreeMap<String, u64> =
                serde_json::from_slice(&std::fs::read(&ids_path).map_err(io(&ids_path))?)?;
            m = m.map(&mut IdSetter {
                path: Vec::new(),
                ids,
            });
        }
        Ok(m)
    }

    /// Loads a safetensors file into this model. Every tensor must exist on both sides with the
    /// same shape; nothing is applied otherwise.
    pub fn load_weights(&mut self, path: impl AsRef<Path>) -> Result<()> {
        let path = path.as_ref();
        let found = read_safetensors_shapes(path)?;
        let expected = self.tensor_shapes();
        for (name, shape) in &expected {
            if let Some(f) = found.get(name) {
                if f != shape {
                    return Err(HeetrError::ShapeMismatch {
                        name: name.clone(),
                        expected: shape.clone(),
                        found: f.clone(),
                    });
                }
            }
        }
        let missing: Vec<String> = expected
            .keys()
            .filter(|k| !found.contains_key(*k))
            .cloned()
            .collect();
        let unexpected: Vec<String> = found
            .keys()
            .filter(|k| !expected.contains_key(*k))
            .cloned()
            .collect();
        if !missing.is_empty() || !unexpected.is_empty() {
            return Err(HeetrError::Mismatch {
                missing,
                unexpected,
            });
        }
        let mut store = SafetensorsStore::from_file(path);
        let res = self
            .load_from(&mut store)
            .map_err(|e| HeetrError::Checkpoint {
                path: path.display().to_string(),
                msg: e.to_string(),
            })?;
        if !res.errors.is_empty() || !res.missing.is_empty() {
            return Err(HeetrError::Checkpoint {
                path: path.display().to_string(),
                msg: format!(
                    "apply failed: {} errors, missing {:?}",
                    res.errors.len(),
                    res.missing
                ),
            });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fake_checkpoint(dir: &Path) {
        std::fs::create_dir_all(dir).unwrap();
        std::fs::write(dir.join(CONFIG_FILE), b"{}").unwrap();
        std::fs::write(dir.join(WEIGHTS_FILE), b"").unwrap();
    }

    #[test]
    fn choose_picks_from_run_directories_and_names_what_it_picked() {
        let t = tempfile::tempdir().unwrap();
        let run = t.path();
        let c = run.join(RUN_CHECKPOINTS);
        fake_checkpoint(&c.join("step-000010"));
        fake_checkpoint(&c.join("step-000020"));
        std::fs::create_dir_all(c.join("step-000030")).unwrap(); // incomplete: skipped
        let last = choose(run, Pick::Last).unwrap();
        assert_eq!(
            (last.dir, last.label.as_str()),
            (c.join("step-000020"), "final")
        );
        assert_eq!(
            choose(run, Pick::BestElseLast).unwrap().dir,
            c.join("step-000020")
        );
        let e = choose(run, Pick::Best).unwrap_err().to_string();
        assert!(e.contains("no checkpoints/best"), "{e}");
        fake_checkpoint(&c.join(BEST));
        let best = choose(run, Pick::Best).unwrap();
        assert_eq!((best.dir, best.label.as_str()), (c.join(BEST), "best-val"));
        assert_eq!(choose(run, Pick::BestElseLast).unwrap().dir, c.join(BEST));
        // A checkpoint directory, or a file in one, is itself.
        let step = c.join("step-000010");
        assert_eq!(choose(&step, Pick::BestElseLast).unwrap().dir, step);
        assert_eq!(
            choose(&step.join(WEIGHTS_FILE), Pick::Last).unwrap().dir,
            step
        );
    }

    #[test]
    fn choose_says_what_a_wrong_path_is() {
        let t = tempfile::tempdir().unwrap();
        let e = choose(&t.path().join("nope"), Pick::Last)
            .unwrap_err()
            .to_string();
        assert!(e.contains("does not exist"), "{e}");
        let e = choose(t.path(), Pick::Last).unwrap_err().to_string();
        assert!(e.contains("neither a checkpoint directory"), "{e}");
        std::fs::create_dir_all(t.path().join(RUN_CHECKPOINTS)).unwrap();
        let e = choose(t.path(), Pick::Last).unwrap_err().to_string();
        assert!(e.contains("no checkpoints in checkpoints/ yet"), "{e}");
    }
}
