//! The model configuration. Defaults are PLEX's (microsoft/PLEX experiment scripts), see
//! `plex-code-facts.md` sections 2-3. Serialised as JSON next to every checkpoint.

use serde::{Deserialize, Serialize};

use crate::error::{HeetrError, Result};

/// Which image encoder trunk each camera uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EncoderKind {
    /// robomimic `ResNet18Conv` (torchvision resnet18 without avgpool/fc), random init. PLEX's choice.
    Resnet18,
    /// Three strided 3x3 convs (32-64-64 channels): for runs that must fit a CPU.
    Small,
}

/// Normalisation layers inside the image trunk.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NormKind {
    /// BatchNorm2d, as torchvision and PLEX.
    Batch,
    /// GroupNorm with `norm_groups` groups: batch-size independent.
    Group,
    /// No normalisation. The small encoder without it is nearly blind at initialisation (the
    /// signal shrinks several-fold per layer and the keypoints sit at the map centre).
    None,
}

/// How token positions are embedded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PositionKind {
    /// A learned embedding by position in the window (the paper's scheme).
    Window,
    /// Decision Transformer's learned embedding by absolute episode timestep (ablation).
    Timestep,
}

/// The action head.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ActionHead {
    /// One Linear layer (the paper's text).
    Linear,
    /// Linear(H,H) -> ReLU -> Linear(H,A) -> Tanh (PLEX `deterministic`).
    MlpTanh,
}

/// MLP activation in the transformer blocks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Activation {
    /// PLEX's choice; also much faster than GELU on burn-flex.
    Relu,
    /// GPT-2's choice (erf form).
    Gelu,
}

/// A modality that can be kept out of the model's input while it stays a loss target.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum InputModality {
    /// Proprioceptive state tokens.
    Proprio,
    /// Past-action tokens.
    Action,
}

/// Everything that fixes the model's shapes and behaviour.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ModelConfig {
    /// Camera names, one encoder each (no weight sharing, as robomimic). Order = token order.
    pub cameras: Vec<String>,
    /// Stored image size (square), pixels. PLEX: 84.
    pub image_size: usize,
    /// Crop size, random in training and centred at eval. PLEX: ceil(0.9*84) = 76.
    pub crop_size: usize,
    /// Image trunk.
    pub encoder: EncoderKind,
    /// Normalisation in the trunk.
    pub norm: NormKind,
    /// Groups for [`NormKind::Group`].
    pub norm_groups: usize,
    /// Spatial-softmax keypoints. PLEX: 32.
    pub keypoints: usize,
    /// Learn the spatial softmax's temperature (robomimic's `learnable_temperature`; PLEX:
    /// false, temperature 1). Stored as a log so it stays positive; starts at temperature 1.
    pub learn_temperature: bool,
    /// Per-camera image feature size after Linear+ReLU. PLEX: 64.
    pub feature_dim: usize,
    /// Proprio dimension P (0 = no proprio token at all).
    pub proprio_dim: usize,
    /// Action dimension A.
    pub action_dim: usize,
    /// Window length W (steps). PLEX: 30.
    pub window: usize,
    /// Transformer width H. PLEX: 256.
    pub width: usize,
    /// Attention heads. PLEX: 4.
    pub heads: usize,
    /// Transformer blocks. PLEX: 3.
    pub layers: usize,
    /// MLP activation. PLEX: relu.
    pub activation: Activation,
    /// Residual and attention dropout. PLEX: 0.2.
    pub dropout: f64,
    /// Dropout on the input embeddings. GPT2Config default, 0.1.
    pub embedding_dropout: f64,
    /// Position scheme.
    pub position: PositionKind,
    /// Table size for [`PositionKind::Timestep`] (timesteps are clamped to it). DT: 2000.
    pub max_timestep: usize,
    /// Action head.
    pub action_head: ActionHead,
    /// Modalities always replaced by their placeholder as inputs, even where present; they stay
    /// loss targets. The paper feeds everything (default `[]`); the authors' code (PLEX,
    /// `modalities_to_mask`) masks proprio and action on Meta-World and action on robosuite, so
    /// a policy cannot lean on copying its own previous action.
    pub masked_inputs: Vec<InputModality>,
}

impl Default for ModelConfig {
    fn default() -> Self {
        Self {
            cameras: vec!["corner".to_string()],
            image_size: 84,
            crop_size: 76,
            encoder: EncoderKind::Resnet18,
            norm: NormKind::Batch,
            norm_groups: 16,
            keypoints: 32,
            learn_temperature: false,
            feature_dim: 64,
            proprio_dim: 18,
            action_dim: 4,
            window: 30,
            width: 256,
            heads: 4,
            layers: 3,
            activation: Activation::Relu,
            dropout: 0.2,
            embedding_dropout: 0.1,
            position: PositionKind::Window,
            max_timestep: 2000,
            action_head: ActionHead::MlpTanh,
            masked_inputs: Vec::new(),
        }
    }
}

impl ModelConfig {
    /// A CPU-sized model: the small conv encoder (GroupNorm, learned softmax temperature) on
    /// 64x64 crops of 72x72 images, width 128.
    pub fn small() -> Self {
        Self {
            image_size: 72,
            crop_size: 64,
            encoder: EncoderKind::Small,
            norm: NormKind::Group,
            learn_temperature: true,
            width: 128,
            ..Self::default()
        }
    }

    /// Tokens per step: one per camera, one proprio, one action.
    pub fn tokens_per_step(&self) -> usize {
        self.cameras.len() + 2
    }

    /// Sequence length: the goal token plus `window` steps.
    pub fn seq_len(&self) -> usize {
        1 + self.window * self.tokens_per_step()
    }

    /// Size of the image embedding the video head predicts: all cameras' features, concatenated.
    pub fn embed_dim(&self) -> usize {
        self.feature_dim * self.cameras.len()
    }

    /// Checks ranges and consistency; every constructor calls it.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(HeetrError::Config(m));
        if self.cameras.is_empty() {
            return bad("at least one camera is required (goal conditioning is by image)".into());
        }
        let mut names = self.cameras.clone();
        names.sort();
        names.dedup();
        if names.len() != self.cameras.len() {
            return bad(format!("duplicate camera names in {:?}", self.cameras));
        }
        if self.crop_size == 0 || self.crop_size > self.image_size {
            return bad(format!(
                "crop_size {} must be in 1..={}",
                self.crop_size, self.image_size
            ));
        }
        if self.encoder == EncoderKind::Resnet18 && self.crop_size < 32 {
            return bad("resnet18 needs crops of at least 32 pixels".into());
        }
        if self.encoder == EncoderKind::Small && self.crop_size < 8 {
            return bad("the small encoder needs crops of at least 8 pixels".into());
        }
        if self.norm == NormKind::Group
            && (self.norm_groups == 0 || !32usize.is_multiple_of(self.norm_groups))
        {
            return bad(format!(
                "norm_groups {} must divide 32 (every trunk channel count is a multiple of 32)",
                self.norm_groups
            ));
        }
        for (name, v) in [
            ("keypoints", self.keypoints),
            ("feature_dim", self.feature_dim),
            ("action_dim", self.action_dim),
            ("window", self.window),
            ("width", self.width),
            ("heads", self.heads),
            ("layers", self.layers),
            ("max_timestep", self.max_timestep),
        ] {
            if v == 0 {
                return bad(format!("{name} must be > 0"));
            }
        }
        if !self.width.is_multiple_of(self.heads) {
            return bad(format!(
                "width {} must be divisible by heads {}",
                self.width, self.heads
            ));
        }
        for (name, p) in [
            ("dropout", self.dropout),
            ("embedding_dropout", self.embedding_dropout),
        ] {
            if !(0.0..1.0).contains(&p) {
                return bad(format!("{name} {p} must be in [0, 1)"));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_plex_and_roundtrip_json() {
        let c = ModelConfig::default();
        c.validate().unwrap();
        assert_eq!((c.width, c.heads, c.layers, c.window), (256, 4, 3, 30));
        assert_eq!(c.seq_len(), 1 + 30 * 3);
        let s = serde_json::to_string(&c).unwrap();
        assert_eq!(serde_json::from_str::<ModelConfig>(&s).unwrap(), c);
        ModelConfig::small().validate().unwrap();
    }

    #[test]
    fn unknown_fields_are_rejected() {
        assert!(serde_json::from_str::<ModelConfig>(r#"{"widht": 3}"#).is_err());
    }
}
