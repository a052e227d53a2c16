//! Per-camera image encoder, robomimic `VisualCore` style:
//! crop (random in training, centred at eval) -> pixels/255 -> conv trunk (ResNet-18 or small)
//! -> 1x1 conv to K keypoint maps -> spatial softmax (expected x,y per keypoint; optionally a
//! learned temperature) -> Linear(2K, F) -> ReLU.
//!
//! Images stay `u8` HWC on the host until here: cropping and the `/255` conversion happen in one
//! pass over the bytes, so a batch never holds a float copy of the uncropped frames.
//!
//! Eval crop: PLEX's robomimic fork crops at random even at eval; we centre the crop at eval
//! (newer robomimic does too) so a policy is deterministic and the frame cache is exact.

use burn::module::{Module, Param};
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::pool::{MaxPool2d, MaxPool2dConfig};
use burn::nn::{
    BatchNorm, BatchNormConfig, GroupNorm, GroupNormConfig, Linear, LinearConfig, PaddingConfig2d,
};
use burn::tensor::activation::{relu, softmax};
use burn::tensor::{Device, Tensor, TensorData};
use rand::Rng;

use crate::config::{EncoderKind, ModelConfig, NormKind};

/// BatchNorm, GroupNorm or nothing. Two options instead of an enum keep tensor paths stable.
#[derive(Module, Debug)]
pub struct Norm {
    /// Set for [`NormKind::Batch`].
    pub bn: Option<BatchNorm>,
    /// Set for [`NormKind::Group`].
    pub gn: Option<GroupNorm>,
}

impl Norm {
    fn new(kind: NormKind, groups: usize, channels: usize, device: &Device) -> Self {
        Self {
            bn: (kind == NormKind::Batch).then(|| BatchNormConfig::new(channels).init(device)),
            gn: (kind == NormKind::Group)
                .then(|| GroupNormConfig::new(groups.min(channels), channels).init(device)),
        }
    }

    /// Folds pending running-statistic updates into the stored value. burn's `RunningState`
    /// may lag one update behind until synced, and save/`valid()` read the stored value.
    pub fn sync(&self) {
        if let Some(bn) = &self.bn {
            let _ = bn.running_mean.value_sync();
            let _ = bn.running_var.value_sync();
        }
    }

    /// `train = false` forces BatchNorm's running statistics even on an autodiff device.
    /// `relu`: a ReLU follows (fused into the norm's kernel).
    fn forward(&self, x: Tensor<4>, train: bool, relu: bool) -> Tensor<4> {
        if let Some(bn) = &self.bn {
            if train {
                // Burn's rule: batch statistics when the device is autodiff and the layer is not frozen.
                return heetr_kernels::batch_norm(bn, x, relu);
            }
            return heetr_kernels::batch_norm_running(bn, x, relu);
        }
        if let Some(gn) = &self.gn {
            return heetr_kernels::group_norm(gn, x, relu);
        }
        heetr_kernels::maybe_relu(x, relu)
    }
}

/// Conv followed by a norm (conv bias only when there is no norm).
#[derive(Module, Debug)]
pub struct ConvNorm {
    /// The convolution.
    pub conv: Conv2d,
    /// Its normalisation.
    pub norm: Norm,
}

impl ConvNorm {
    #[allow(clippy::too_many_arguments)]
    fn new(
        cin: usize,
        cout: usize,
        k: usize,
        stride: usize,
        pad: usize,
        norm: NormKind,
        groups: usize,
        device: &Device,
    ) -> Self {
        let conv = Conv2dConfig::new([cin, cout], [k, k])
            .with_stride([stride, stride])
            .with_padding(PaddingConfig2d::Explicit(pad, pad, pad, pad))
            .with_bias(norm == NormKind::None)
            .init(device);
        Self {
            conv,
            norm: Norm::new(norm, groups, cout, device),
        }
    }

    /// Conv, norm, and ReLU when `relu`.
    fn forward(&self, x: Tensor<4>, train: bool, relu: bool) -> Tensor<4> {
        self.norm
            .forward(heetr_kernels::conv2d(&self.conv, x), train, relu)
    }
}

/// torchvision BasicBlock: conv3x3-norm-relu-conv3x3-norm + (downsampled) identity, relu.
#[derive(Module, Debug)]
pub struct BasicBlock {
    /// First conv (carries the stride).
    pub c1: ConvNorm,
    /// Second conv.
    pub c2: ConvNorm,
    /// 1x1 projection when the shape changes.
    pub down: Option<ConvNorm>,
}

impl BasicBlock {
    fn sync(&self) {
        self.c1.norm.sync();
        self.c2.norm.sync();
        if let Some(d) = &self.down {
            d.norm.sync();
        }
    }

    fn forward(&self, x: Tensor<4>, train: bool) -> Tensor<4> {
        let y = self.c1.forward(x.clone(), train, true);
        let y = self.c2.forward(y, train, false);
        let id = match &self.down {
            Some(d) => d.forward(x, train, false),
            None => x,
        };
        relu(y + id)
    }
}

/// One camera's encoder.
#[derive(Module, Debug)]
pub struct CameraEncoder {
    /// ResNet stem conv7x7/2 + norm (ResNet-18 only).
    pub stem: Option<ConvNorm>,
    /// ResNet stem max-pool 3x3/2.
    pub pool: Option<MaxPool2d>,
    /// ResNet-18: 8 BasicBlocks (64, 64, 128, 128, 256, 256, 512, 512).
    pub blocks: Vec<BasicBlock>,
    /// Small encoder: strided 3x3 convs.
    pub convs: Vec<ConvNorm>,
    /// 1x1 conv to keypoint maps.
    pub keypoints: Conv2d,
    /// log(temperature) of the spatial softmax, when it is learned ([1]; starts at 0 = T 1).
    /// An `Option` so models without it keep their tensor paths.
    pub log_temperature: Option<Param<Tensor<1>>>,
    /// Linear(2K, F), followed by ReLU.
    pub fc: Linear,
}

impl CameraEncoder {
    /// Random init (PLEX trains from scratch).
    pub fn new(cfg: &ModelConfig, device: &Device) -> Self {
        let (n, g) = (cfg.norm, cfg.norm_groups);
        let (stem, pool, blocks, convs, c_out) = match cfg.encoder {
            EncoderKind::Resnet18 => {
                let stem = ConvNorm::new(3, 64, 7, 2, 3, n, g, device);
                let pool = MaxPool2dConfig::new([3, 3])
                    .with_strides([2, 2])
                    .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
                    .init();
                let mut blocks = Vec::new();
                let mut cin = 64;
                for (i, cout) in [64, 128, 256, 512].into_iter().enumerate() {
                    for j in 0..2 {
                        let stride = if i > 0 && j == 0 { 2 } else { 1 };
                        let down = (stride != 1 || cin != cout)
                            .then(|| ConvNorm::new(cin, cout, 1, stride, 0, n, g, device));
                        let c1 = ConvNorm::new(cin, cout, 3, stride, 1, n, g, device);
                        let c2 = ConvNorm::new(cout, cout, 3, 1, 1, n, g, device);
                        blocks.push(BasicBlock { c1, c2, down });
                        cin = cout;
                    }
                }
                (Some(stem), Some(pool), blocks, Vec::new(), 512)
            }
            EncoderKind::Small => {
                let convs = [(3, 32), (32, 64), (64, 64)]
                    .into_iter()
                    .map(|(cin, cout)| ConvNorm::new(cin, cout, 3, 2, 1, n, g, device))
                    .collect();
                (None, None, Vec::new(), convs, 64)
            }
        };
        Self {
            stem,
            pool,
            blocks,
            convs,
            keypoints: Conv2dConfig::new([c_out, cfg.keypoints], [1, 1]).init(device),
            log_temperature: cfg
                .learn_temperature
                .then(|| Param::from_tensor(Tensor::<1>::zeros([1], device))),
            fc: LinearConfig::new(2 * cfg.keypoints, cfg.feature_dim).init(device),
        }
    }

    /// Syncs every BatchNorm's running statistics (see [`Norm::sync`]).
    pub fn sync_buffers(&self) {
        if let Some(s) = &self.stem {
            s.norm.sync();
        }
        self.blocks.iter().for_each(BasicBlock::sync);
        self.convs.iter().for_each(|c| c.norm.sync());
    }

    /// `x`: [N, 3, c, c] floats in [0, 1]. Returns [N, F].
    pub fn forward(&self, x: Tensor<4>, train: bool) -> Tensor<2> {
        relu(self.fc.forward(self.keypoints_of(x, train)))
    }

    /// The keypoints (expected x, y per map, in [-1, 1]) before the Linear+ReLU. Returns [N, 2K].
    pub fn keypoints_of(&self, x: Tensor<4>, train: bool) -> Tensor<2> {
        let mut x = x;
        if let (Some(stem), Some(pool)) = (&self.stem, &self.pool) {
            x = heetr_kernels::max_pool2d(pool, stem.forward(x, train, true));
        }
        for b in &self.blocks {
            x = b.forward(x, train);
        }
        for c in &self.convs {
            x = c.forward(x, train, true);
        }
        let mut maps = self.keypoints.forward(x);
        if let Some(lt) = &self.log_temperature {
            // logits / T = logits * exp(-log T)
            maps = maps * lt.val().neg().exp().reshape([1, 1, 1, 1]);
        }
        spatial_softmax(maps)
    }
}

/// Softmax over each map's H*W positions, then the expected (x, y) on a [-1, 1] grid.
/// Output [N, 2K], ordered kp0x, kp0y, kp1x, ... (robomimic's order).
pub fn spatial_softmax(maps: Tensor<4>) -> Tensor<2> {
    let [n, k, h, w] = maps.dims();
    let dev = maps.device();
    let p = softmax(maps.reshape([n, k, h * w]), 2);
    let lin = |m: usize| -> Vec<f32> {
        (0..m)
            .map(|i| {
                if m == 1 {
                    0.0
                } else {
                    -1.0 + 2.0 * i as f32 / (m - 1) as f32
                }
            })
            .collect()
    };
    let (lx, ly) = (lin(w), lin(h));
    let mut pos = Vec::with_capacity(h * w * 2);
    for yy in ly.iter().take(h) {
        for xx in lx.iter().take(w) {
            pos.push(*xx);
            pos.push(*yy);
        }
    }
    // [N, K, HW] @ [HW, 2] -> [N, K, 2]: one matmul instead of two weighted sums.
    let pos = Tensor::<2>::from_data(TensorData::new(pos, [h * w, 2]), &dev)
        .unsqueeze::<3>()
        .expand([n, h * w, 2]);
    p.matmul(pos).reshape([n, 2 * k])
}

/// Crop and convert `n` HWC u8 frames of side `size` to a [n, 3, crop, crop] float buffer in
/// [0, 1]. `offsets` gives each frame's (top, left); `None` centres the crop.
pub fn crop_to_chw(
    data: &[u8],
    n: usize,
    size: usize,
    crop: usize,
    offsets: Option<&[(usize, usize)]>,
) -> Vec<f32> {
    let centre = (size - crop) / 2;
    let mut out = vec![0f32; n * 3 * crop * crop];
    let plane = crop * crop;
    for i in 0..n {
        let (top, left) = offsets.map_or((centre, centre), |o| o[i]);
        let img = &data[i * size * size * 3..(i + 1) * size * size * 3];
        let dst = &mut out[i * 3 * plane..(i + 1) * 3 * plane];
        for y in 0..crop {
            let row = &img[((top + y) * size + left) * 3..((top + y) * size + left + crop) * 3];
            for x in 0..crop {
                for c in 0..3 {
                    dst[c * plane + y * crop + x] = row[x * 3 + c] as f32 * (1.0 / 255.0);
                }
            }
        }
    }
    out
}

/// Uniform random crop offsets in `0..=size-crop`, one per frame (robomimic draws per image).
pub fn random_offsets(
    rng: &mut impl Rng,
    n: usize,
    size: usize,
    crop: usize,
) -> Vec<(usize, usize)> {
    (0..n)
        .map(|_| {
            (
                rng.gen_range(0..=size - crop),
                rng.gen_range(0..=size - crop),
            )
        })
        .collect()
}

/// Upload `n` frames to `device` as a [n, 3, crop, crop] tensor.
pub fn frames_to_tensor(
    data: &[u8],
    n: usize,
    cfg: &ModelConfig,
    offsets: Option<&[(usize, usize)]>,
    device: &Device,
) -> Tensor<4> {
    let c = cfg.crop_size;
    let buf = crop_to_chw(data, n, cfg.image_size, c, offsets);
    Tensor::from_data(TensorData::new(buf, [n, 3, c, c]), device)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn centre_crop_picks_the_middle_and_scales() {
        // 1 frame 4x4, value = pixel index, crop 2 -> rows 1..3, cols 1..3.
        let mut d = vec![0u8; 4 * 4 * 3];
        for p in 0..16 {
            for c in 0..3 {
                d[p * 3 + c] = (p * 3 + c) as u8;
            }
        }
        let o = crop_to_chw(&d, 1, 4, 2, None);
        assert_eq!(o.len(), 12);
        assert!((o[0] - (5.0 * 3.0) / 255.0).abs() < 1e-6); // (y=1,x=1), channel 0
        assert!((o[4] - (5.0 * 3.0 + 1.0) / 255.0).abs() < 1e-6); // channel 1 plane
        assert!((o[3] - (10.0 * 3.0) / 255.0).abs() < 1e-6); // (y=2,x=2)
    }
}
