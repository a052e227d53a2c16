//! Save and load: `<dir>/model.safetensors` (every parameter and BatchNorm running statistic,
//! named by its module path, e.g. `gpt.blocks.0.attn.qkv.weight`), `<dir>/config.json`, and
//! `<dir>/param_ids.json` (so a saved [`crate::Optimizer`] finds its parameters again).
//!
//! Loading is strict: before anything is applied, the file's header is compared with the
//! model's tensors, and a shape mismatch (naming the tensor and both shapes), a missing tensor or
//! an unexpected one is an error.

use std::collections::BTreeMap;
use std::path::Path;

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
