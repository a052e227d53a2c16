//! GPT-2 style causal transformer: pre-LN blocks `x + attn(ln1(x))`, `x + mlp(ln2(x))`, final LN.
//! Weights N(0, 0.02), biases 0, as PLEX's `_init_weights` (no scaled c_proj init).

use burn::module::Module;
use burn::nn::{
    Dropout, DropoutConfig, Initializer, LayerNorm, LayerNormConfig, Linear, LinearConfig,
};
use burn::tensor::activation::{gelu, relu, softmax};
use burn::tensor::{Bool, Device, Tensor};

use crate::config::{Activation, ModelConfig};
use heetr_kernels::DropoutRng;

fn gpt_linear(din: usize, dout: usize, device: &Device) -> Linear {
    LinearConfig::new(din, dout)
        .with_initializer(Initializer::Normal {
            mean: 0.0,
            std: 0.02,
        })
        .init(device)
}

/// Multi-head causal self-attention with one fused QKV projection.
#[derive(Module, Debug)]
pub struct Attention {
    /// H -> 3H.
    pub qkv: Linear,
    /// H -> H.
    pub proj: Linear,
    /// Attention-probability dropout.
    pub attn_drop: Dropout,
    /// Head count.
    pub heads: usize,
}

impl Attention {
    /// `mask`: [B, heads, N, N], true = blocked (future or padded key).
    fn forward(
        &self,
        x: Tensor<3>,
        mask: Tensor<4, Bool>,
        drop_rng: Option<&DropoutRng>,
    ) -> Tensor<3> {
        let [b, n, h] = x.dims();
        let (nh, dh) = (self.heads, h / self.heads);
        // [B, N, 3, nh, dh] -> [3, B, nh, N, dh]
        let qkv = self
            .qkv
            .forward(x)
            .reshape([b, n, 3, nh, dh])
            .permute([2, 0, 3, 1, 4]);
        let take = |i: usize| qkv.clone().narrow(0, i, 1).reshape([b, nh, n, dh]);
        let (q, k, v) = (take(0), take(1), take(2));
        let scores = q
            .matmul(k.swap_dims(2, 3))
            .mul_scalar(1.0 / (dh as f64).sqrt());
        let scores = scores.mask_fill(mask, f32::NEG_INFINITY);
        let mut att = softmax(scores, 3);
        if let Some(rng) = drop_rng {
            att = heetr_kernels::dropout(&self.attn_drop, att, rng);
        }
        let y = att.matmul(v).swap_dims(1, 2).reshape([b, n, h]);
        self.proj.forward(y)
    }
}

/// One pre-LN block.
#[derive(Module, Debug)]
pub struct Block {
    /// Before attention.
    pub ln1: LayerNorm,
    /// Attention.
    pub attn: Attention,
    /// Before the MLP.
    pub ln2: LayerNorm,
    /// H -> 4H.
    pub fc: Linear,
    /// 4H -> H.
    pub fc_out: Linear,
    /// Residual dropout.
    pub drop: Dropout,
    /// true = GELU, false = ReLU.
    pub gelu: bool,
}

impl Block {
    fn forward(
        &self,
        x: Tensor<3>,
        mask: Tensor<4, Bool>,
        drop_rng: Option<&DropoutRng>,
    ) -> Tensor<3> {
        let drop = |t: Tensor<3>| match drop_rng {
            Some(rng) => heetr_kernels::dropout(&self.drop, t, rng),
            None => t,
        };
        let a = self
            .attn
            .forward(self.ln1.forward(x.clone()), mask, drop_rng);
        let x = x + drop(a);
        let m = self.fc.forward(self.ln2.forward(x.clone()));
        let m = if self.gelu { gelu(m) } else { relu(m) };
        x + drop(self.fc_out.forward(m))
    }
}

/// The stack of blocks plus the final LayerNorm.
#[derive(Module, Debug)]
pub struct Gpt {
    /// Blocks, input first.
    pub blocks: Vec<Block>,
    /// Final LayerNorm (`ln_f`).
    pub ln_f: LayerNorm,
}

impl Gpt {
    /// Random init from the config.
    pub fn new(cfg: &ModelConfig, device: &Device) -> Self {
        let h = cfg.width;
        let blocks = (0..cfg.layers)
            .map(|_| Block {
                ln1: LayerNormConfig::new(h).init(device),
                attn: Attention {
                    qkv: gpt_linear(h, 3 * h, device),
                    proj: gpt_linear(h, h, device),
                    attn_drop: DropoutConfig::new(cfg.dropout).init(),
                    heads: cfg.heads,
                },
                ln2: LayerNormConfig::new(h).init(device),
                fc: gpt_linear(h, 4 * h, device),
                fc_out: gpt_linear(4 * h, h, device),
                drop: DropoutConfig::new(cfg.dropout).init(),
                gelu: cfg.activation == Activation::Gelu,
            })
            .collect();
        Self {
            blocks,
            ln_f: LayerNormConfig::new(h).init(device),
        }
    }

    /// `x`: [B, N, H]; `mask`: [B, N, N] true = blocked. Returns [B, N, H]. `drop_rng`: dropout
    /// with masks from this stream (training), none when `None`.
    pub fn forward(
        &self,
        x: Tensor<3>,
        mask: Tensor<3, Bool>,
        drop_rng: Option<&DropoutRng>,
    ) -> Tensor<3> {
        let [b, n, _] = x.dims();
        let heads = self.blocks.first().map_or(1, |bl| bl.attn.heads);
        let mask = mask.unsqueeze_dim::<4>(1).expand([b, heads, n, n]);
        let mut x = x;
        for blk in &self.blocks {
            x = blk.forward(x, mask.clone(), drop_rng);
        }
        self.ln_f.forward(x)
    }
}
