//! Parameter groups for freezing (finetuning keeps parts of the pretrained model fixed).
//!
//! | name | parameters |
//! |---|---|
//! | `encoder.<camera>` | that camera's trunk, keypoints, fc and camera-token projection |
//! | `transformer` | goal projection, position table, input LN, all blocks, final LN |
//! | `transformer.last<N>` | the last N blocks and the final LN (PLEX `last_block` = `last1`) |
//! | `heads` | action head and image-embedding head |
//! | `placeholders` | the missing-modality vectors |
//! | `proprio_encoder`, `action_encoder` | the linear encoders |
//!
//! Freezing only stops gradients (`set_require_grad(false)`): BatchNorm running statistics keep
//! updating in training, as in PLEX, where a frozen encoder stays in `train()` mode.

use std::str::FromStr;

use burn::module::{Module, ModuleVisitor, Param, ParamId};
use burn::tensor::Tensor;

use crate::error::{HeetrError, Result};
use crate::model::Heetr;

/// A named parameter group.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Group {
    /// `encoder.<camera>`.
    Encoder(String),
    /// `transformer`.
    Transformer,
    /// `transformer.last<N>`.
    TransformerLast(usize),
    /// `heads`.
    Heads,
    /// `placeholders`.
    Placeholders,
    /// `proprio_encoder`.
    ProprioEncoder,
    /// `action_encoder`.
    ActionEncoder,
}

impl FromStr for Group {
    type Err = HeetrError;
    fn from_str(s: &str) -> Result<Self> {
        Ok(match s {
            "transformer" => Group::Transformer,
            "heads" => Group::Heads,
            "placeholders" => Group::Placeholders,
            "proprio_encoder" => Group::ProprioEncoder,
            "action_encoder" => Group::ActionEncoder,
            _ => {
                if let Some(cam) = s.strip_prefix("encoder.") {
                    Group::Encoder(cam.to_string())
                } else if let Some(n) = s.strip_prefix("transformer.last") {
                    Group::TransformerLast(n.parse().map_err(|_| HeetrError::Group(s.into()))?)
                } else {
                    return Err(HeetrError::Group(s.into()));
                }
            }
        })
    }
}

impl std::fmt::Display for Group {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Group::Encoder(c) => write!(f, "encoder.{c}"),
            Group::Transformer => write!(f, "transformer"),
            Group::TransformerLast(n) => write!(f, "transformer.last{n}"),
            Group::Heads => write!(f, "heads"),
            Group::Placeholders => write!(f, "placeholders"),
            Group::ProprioEncoder => write!(f, "proprio_encoder"),
            Group::ActionEncoder => write!(f, "action_encoder"),
        }
    }
}

fn set<M: Module>(m: M, t: bool) -> M {
    m.set_require_grad(t)
}

/// Collects trainable parameter ids: BatchNorm running statistics are visited as float
/// parameters too, but they are buffers, so they are skipped by field name.
#[derive(Default)]
struct Ids(Vec<ParamId>, Vec<String>);
impl ModuleVisitor for Ids {
    fn enter_module(&mut self, name: &str, _container_type: &str) {
        self.1.push(name.to_string());
    }
    fn exit_module(&mut self, _name: &str, _container_type: &str) {
        self.1.pop();
    }
    fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
        let leaf = self.1.last().map(String::as_str);
        if !matches!(leaf, Some("running_mean") | Some("running_var")) {
            self.0.push(p.id);
        }
    }
}

fn ids<M: Module>(m: &M, out: &mut Ids) {
    m.visit(out);
}

impl Heetr {
    fn camera_index(&self, cam: &str) -> Result<usize> {
        self.config()
            .cameras
            .iter()
            .position(|c| c == cam)
            .ok_or_else(|| HeetrError::Group(format!("encoder.{cam}")))
    }

    fn check_last(&self, n: usize) -> Result<usize> {
        let l = self.gpt.blocks.len();
        if n == 0 || n > l {
            return Err(HeetrError::Group(format!(
                "transformer.last{n} (model has {l} blocks)"
            )));
        }
        Ok(l - n)
    }

    /// Makes a group trainable (`true`) or frozen (`false`). Other groups are untouched.
    pub fn set_trainable(mut self, group: &Group, trainable: bool) -> Result<Self> {
        let t = trainable;
        match group {
            Group::Encoder(cam) => {
                let i = self.camera_index(cam)?;
                self.encoders[i] = set(self.encoders[i].clone(), t);
                self.image_tokens[i] = set(self.image_tokens[i].clone(), t);
            }
            Group::Transformer => {
                self.embedder = set(self.embedder, t);
                self.gpt = set(self.gpt, t);
            }
            Group::TransformerLast(n) => {
                let from = self.check_last(*n)?;
                for b in from..self.gpt.blocks.len() {
                    self.gpt.blocks[b] = set(self.gpt.blocks[b].clone(), t);
                }
                self.gpt.ln_f = set(self.gpt.ln_f, t);
            }
            Group::Heads => self.heads = set(self.heads, t),
            Group::Placeholders => self.placeholders = set(self.placeholders, t),
            Group::ProprioEncoder => self.proprio_encoder = self.proprio_encoder.map(|m| set(m, t)),
            Group::ActionEncoder => self.action_encoder = set(self.action_encoder, t),
        }
        Ok(self)
    }

    /// Freezes everything, then makes only `groups` trainable (the PLEX `set_requires_grad` style).
    pub fn train_only(self, groups: &[Group]) -> Result<Self> {
        let mut m = self.set_require_grad(false);
        for g in groups {
            m = m.set_trainable(g, true)?;
        }
        Ok(m)
    }

    /// Ids of a group's parameters (to inspect gradients or build optimizer groups).
    pub fn group_param_ids(&self, group: &Group) -> Result<Vec<ParamId>> {
        let mut v = Ids::default();
        match group {
            Group::Encoder(cam) => {
                let i = self.camera_index(cam)?;
                ids(&self.encoders[i], &mut v);
                ids(&self.image_tokens[i], &mut v);
            }
            Group::Transformer => {
                ids(&self.embedder, &mut v);
                ids(&self.gpt, &mut v);
            }
            Group::TransformerLast(n) => {
                let from = self.check_last(*n)?;
                for b in &self.gpt.blocks[from..] {
                    ids(b, &mut v);
                }
                ids(&self.gpt.ln_f, &mut v);
            }
            Group::Heads => ids(&self.heads, &mut v),
            Group::Placeholders => ids(&self.placeholders, &mut v),
            Group::ProprioEncoder => {
                if let Some(p) = &self.proprio_encoder {
                    ids(p, &mut v)
                }
            }
            Group::ActionEncoder => ids(&self.action_encoder, &mut v),
        }
        Ok(v.0)
    }

    /// Every group of this model (one encoder group per camera).
    pub fn all_groups(&self) -> Vec<Group> {
        let mut g: Vec<Group> = self
            .config()
            .cameras
            .iter()
            .cloned()
            .map(Group::Encoder)
            .collect();
        g.extend([
            Group::Transformer,
            Group::Heads,
            Group::Placeholders,
            Group::ProprioEncoder,
            Group::ActionEncoder,
        ]);
        g
    }
}
