//! What goes into the image encoder during training: each distinct frame once.
//!
//! A batch of W-step windows drawn from a few demos holds the same frames many times, and a
//! frozen encoder's output for a fixed crop never changes. Both facts are used here, at the
//! boundary between the sampler's batch and the model, so the transformer never knows:
//!
//! - [`EmbeddingCache`] (frozen encoder, `train.embedding_cache`): every frame and goal image of
//!   the datasets is encoded once, in inference mode, before the first step; a step then builds
//!   [`Features`] from host memory and runs only [`Heetr::forward_features`].
//! - [`encode_distinct`] (trainable encoder, `train.frame_dedup`): each distinct
//!   (episode, step) image and each distinct goal in a batch goes through the encoder once, and
//!   its embedding is gathered back to every window that holds it (the gather's backward sums the
//!   windows' gradients, which is what the duplicated encoder calls would have added up to).
//!
//! Frame identity comes from the sampler's batch ([`FrameIds::of`]): `episode`, `goal_episode`
//! and the per-step `timestep`.

use std::collections::HashMap;
use std::sync::Arc;
use std::time::Instant;

use heetr_core::burn::tensor::{Int, Tensor, TensorData};
use heetr_core::encoder::{frames_to_tensor, random_offsets};
use heetr_core::{Device, Features, Heetr, ModelInput};
use heetr_data::sampler::{goal_frame, Batch, WindowSampler};
use heetr_data::Dataset;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::error::{Result, TrainError};

/// Which image each slot of a batch shows (copied off the sampler's [`Batch`] before
/// `to_input` consumes it).
#[derive(Debug, Clone, PartialEq)]
pub struct FrameIds {
    /// W.
    pub window: usize,
    /// Per window: its episode (dataset index).
    pub episode: Vec<u32>,
    /// Per window: the episode its goal image comes from.
    pub goal_episode: Vec<u32>,
    /// Per step [B, W]: the episode step shown (meaningful where the step is real).
    pub step: Vec<u32>,
}

impl FrameIds {
    /// The identities of `b`'s images.
    pub fn of(b: &Batch) -> Self {
        Self {
            window: b.window,
            episode: b.episode.clone(),
            goal_episode: b.goal_episode.clone(),
            step: b.timestep.clone(),
        }
    }
}

/// One image to encode: a goal (of an episode) or a frame (episode, step).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
enum Key {
    Goal(u32),
    Frame(u32, u32),
}

/// The distinct images of a batch and where each slot's embedding comes from.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// Per distinct image: the slot its bytes are read from (`Err(b)` = goal of window b,
    /// `Ok(b * W + t)` = frame slot).
    sources: Vec<std::result::Result<usize, usize>>,
    /// Per window: its goal's row in the distinct list.
    goal_row: Vec<usize>,
    /// Per step slot: its row, for real steps of windows with video (others are not encoded,
    /// as in [`Heetr::encode`]).
    frame_row: Vec<Option<usize>>,
}

impl Plan {
    /// Plans `input`'s distinct images.
    pub fn new(input: &ModelInput, ids: &FrameIds) -> Self {
        let (b, w) = (input.batch, input.window);
        let mut rows: HashMap<Key, usize> = HashMap::new();
        let mut sources = Vec::new();
        let mut row_of = |k: Key, src: std::result::Result<usize, usize>| {
            *rows.entry(k).or_insert_with(|| {
                sources.push(src);
                sources.len() - 1
            })
        };
        let goal_row: Vec<usize> = (0..b)
            .map(|bi| row_of(Key::Goal(ids.goal_episode[bi]), Err(bi)))
            .collect();
        let frame_row = (0..b * w)
            .map(|r| {
                let bi = r / w;
                (input.presence.video[bi] && input.valid[r])
                    .then(|| row_of(Key::Frame(ids.episode[bi], ids.step[r]), Ok(r)))
            })
            .collect();
        Self {
            sources,
            goal_row,
            frame_row,
        }
    }

    /// Images the encoder sees (per camera).
    pub fn distinct(&self) -> usize {
        self.sources.len()
    }

    /// Images the per-window path would encode (goals plus real video frames).
    pub fn total(&self) -> usize {
        self.goal_row.len() + self.frame_row.iter().flatten().count()
    }
}

/// Gathers per-image rows `enc` [N, E] into [`Features`]: goals [B, E], frames [B, W, E] with
/// zeros where a step was not encoded.
fn gather(enc: Tensor<2>, plan: &Plan, w: usize, dev: &Device) -> Features {
    let (b, e) = (plan.goal_row.len(), enc.dims()[1]);
    let idx = |v: Vec<i64>| Tensor::<1, Int>::from_data(TensorData::new(v.clone(), [v.len()]), dev);
    let goal = enc
        .clone()
        .select(0, idx(plan.goal_row.iter().map(|&r| r as i64).collect()));
    // Row 0 of `padded` is zeros, row 1 + j is image j.
    let padded = Tensor::cat(vec![Tensor::zeros([1, e], dev), enc], 0);
    let fr = plan
        .frame_row
        .iter()
        .map(|r| r.map_or(0, |r| 1 + r as i64))
        .collect();
    let frames = padded.select(0, idx(fr)).reshape([b, w, e]);
    Features { goal, frames }
}

/// Encodes each distinct image of `input` once (per camera, goals and frames in one encoder
/// call, so BatchNorm sees each distinct image once) and gathers the embeddings back to every
/// slot. `train`: a random crop per distinct image from `rng` (every window holding the image
/// sees the same crop) and batch statistics; otherwise centre crops and running statistics.
pub fn encode_distinct(
    model: &Heetr,
    input: &ModelInput,
    plan: &Plan,
    rng: &mut impl Rng,
    train: bool,
) -> Features {
    let cfg = model.config();
    let fsz = cfg.image_size * cfg.image_size * 3;
    let (n, dev) = (plan.distinct(), model.device());
    let per_cam: Vec<Tensor<2>> = model
        .encoders
        .iter()
        .enumerate()
        .map(|(c, enc)| {
            let mut bytes = Vec::with_capacity(n * fsz);
            for s in &plan.sources {
                let (buf, i) = match *s {
                    Err(bi) => (&input.goal[c], bi),
                    Ok(r) => (&input.frames[c], r),
                };
                bytes.extend_from_slice(&buf[i * fsz..(i + 1) * fsz]);
            }
            let offsets = train.then(|| random_offsets(rng, n, cfg.image_size, cfg.crop_size));
            let x = frames_to_tensor(&bytes, n, cfg, offsets.as_deref(), &dev);
            enc.forward(x, train)
        })
        .collect();
    gather(Tensor::cat(per_cam, 1), plan, input.window, &dev)
}

/// Embeddings of one dataset's episodes, `variants` per image: variant 0 is the centre crop
/// (eval's), variants 1.. are fixed random crops.
struct DatasetEmbeddings {
    variants: usize,
    /// Per episode: [variants, steps, E] (empty for an episode without video).
    frames: Vec<Vec<f32>>,
    /// Per episode: [variants, E], the goal image the sampler gives its windows.
    goals: Vec<Vec<f32>>,
}

/// The frozen encoder's embedding of every frame and goal image of the training (and
/// validation) datasets, in host memory.
pub struct EmbeddingCache {
    e: usize,
    /// Per source: training data, validation data (`None`: the source has no video).
    sets: Vec<Option<(Arc<DatasetEmbeddings>, Arc<DatasetEmbeddings>)>>,
    /// Host bytes held.
    pub bytes: u64,
    /// Images encoded while building, per camera.
    pub images: u64,
    /// Seconds the build took.
    pub build_s: f64,
}

/// Bytes a cache of `frames` images with `variants` crops of `e` floats takes.
fn cache_bytes(images: u64, variants: usize, e: usize) -> u64 {
    images * variants as u64 * e as u64 * 4
}

/// Images to cache for `ds`: every step of its video episodes plus one goal per episode.
fn images_of(ds: &Dataset) -> u64 {
    ds.episodes()
        .iter()
        .map(|e| {
            1 + if e.meta.has.video {
                e.meta.num_steps as u64
            } else {
                0
            }
        })
        .sum()
}

/// One dataset to cache: its episodes, where to load them, how model cameras map to its own.
pub struct CacheSource<'a> {
    /// Training episodes and the sampler (its episode cache loads them).
    pub train: (&'a Dataset, &'a WindowSampler),
    /// Validation episodes and their sampler; `None` when they are the training episodes.
    pub validation: Option<(&'a Dataset, &'a WindowSampler)>,
    /// Model camera -> dataset camera; `None` entries mean no video (nothing is cached).
    pub camera_map: &'a [Option<usize>],
}

impl EmbeddingCache {
    /// Checks the size against `budget` (before encoding anything), then encodes every image
    /// with `model`'s inference copy. `crops` random crops per image besides the centre one,
    /// seeded by `seed`.
    pub fn build(
        model: &Heetr,
        sources: &[CacheSource<'_>],
        crops: usize,
        seed: u64,
        budget: u64,
    ) -> Result<Self> {
        let t0 = Instant::now();
        let cfg = model.config();
        let (e, variants) = (cfg.embed_dim(), 1 + crops);
        let video = |s: &CacheSource<'_>| s.camera_map.iter().all(Option::is_some);
        let images: u64 = sources
            .iter()
            .filter(|s| video(s))
            .map(|s| images_of(s.train.0) + s.validation.map_or(0, |v| images_of(v.0)))
            .sum();
        let need = cache_bytes(images, variants, e);
        if need > budget {
            return Err(TrainError::Config {
                field: "train.embedding_cache".into(),
                msg: format!(
                    "the frozen encoder's embedding cache needs {:.2} GiB ({images} images x {variants} crops x {e} floats), over train.cache_bytes = {:.2} GiB; raise train.cache_bytes, lower train.embedding_crops, or set train.embedding_cache=false to re-encode every step",
                    need as f64 / (1u64 << 30) as f64,
                    budget as f64 / (1u64 << 30) as f64
                ),
            });
        }
        let inf = model.inference();
        let mut sets = Vec::new();
        for (i, s) in sources.iter().enumerate() {
            if !video(s) {
                sets.push(None);
                continue;
            }
            let map: Vec<usize> = s.camera_map.iter().map(|j| j.expect("video")).collect();
            let salt = crate::rng::mix(seed, 0x656d_6200 + i as u64);
            let tr = Arc::new(encode_dataset(&inf, s.train, &map, variants, salt)?);
            let va = match s.validation {
                Some(v) => Arc::new(encode_dataset(&inf, v, &map, variants, !salt)?),
                None => tr.clone(),
            };
            sets.push(Some((tr, va)));
        }
        Ok(Self {
            e,
            sets,
            bytes: need,
            images,
            build_s: t0.elapsed().as_secs_f64(),
        })
    }

    /// Features of a training batch of source `src`: per image, variant 0 when the cache holds
    /// no random crops, else one of the random crops drawn from `rng`. `None`: the source has
    /// no video; use [`Heetr::encode`] (it encodes nothing but zero goals then).
    pub fn features(
        &self,
        src: usize,
        validation: bool,
        input: &ModelInput,
        ids: &FrameIds,
        rng: &mut impl Rng,
        dev: &Device,
    ) -> Option<Features> {
        let set = self.sets[src].as_ref()?;
        let d = if validation { &set.1 } else { &set.0 };
        let (b, w, e) = (input.batch, input.window, self.e);
        let mut pick = || {
            if d.variants == 1 || validation {
                0
            } else {
                rng.gen_range(1..d.variants)
            }
        };
        let mut goal = Vec::with_capacity(b * e);
        for &g in &ids.goal_episode {
            let v = pick();
            goal.extend_from_slice(&d.goals[g as usize][v * e..(v + 1) * e]);
        }
        let mut frames = vec![0f32; b * w * e];
        for r in 0..b * w {
            let bi = r / w;
            if input.presence.video[bi] && input.valid[r] {
                let ep = &d.frames[ids.episode[bi] as usize];
                let steps = ep.len() / (d.variants * e);
                let at = (pick() * steps + ids.step[r] as usize) * e;
                frames[r * e..(r + 1) * e].copy_from_slice(&ep[at..at + e]);
            }
        }
        Some(Features {
            goal: Tensor::from_data(TensorData::new(goal, [b, e]), dev),
            frames: Tensor::from_data(TensorData::new(frames, [b, w, e]), dev),
        })
    }
}

/// Frames per encoder call while building (bounds the activation memory of ResNet-18).
const BUILD_CHUNK: usize = 256;

/// Encodes camera `c`'s frames `bytes` (n images) with the given crops, in chunks. [n * F].
fn encode_chunks(
    inf: &Heetr,
    c: usize,
    bytes: &[u8],
    offsets: Option<&[(usize, usize)]>,
) -> Vec<f32> {
    let cfg = inf.config();
    let fsz = cfg.image_size * cfg.image_size * 3;
    let n = bytes.len() / fsz;
    let dev = inf.device();
    let mut out = Vec::with_capacity(n * cfg.feature_dim);
    for s in (0..n).step_by(BUILD_CHUNK) {
        let m = BUILD_CHUNK.min(n - s);
        let off = offsets.map(|o| &o[s..s + m]);
        let x = frames_to_tensor(&bytes[s * fsz..(s + m) * fsz], m, cfg, off, &dev);
        let f = inf.encoders[c].forward(x, false);
        out.extend(f.into_data().try_to_vec::<f32>().expect("f32 features"));
    }
    out
}

/// The frozen encoder's embedding of `n` images per camera (`images[c]`: camera c's frames,
/// HxWx3 each), centre crop, as the embedding cache's variant 0 holds them: row-major
/// `n x embed_dim` (the cameras' features side by side).
pub fn embed_images(model: &Heetr, images: &[Vec<u8>]) -> Vec<f32> {
    let inf = model.inference();
    let cfg = inf.config();
    let (fd, e, s) = (cfg.feature_dim, cfg.embed_dim(), cfg.image_size);
    let n = images.first().map_or(0, |b| b.len() / (s * s * 3));
    let mut out = vec![0f32; n * e];
    for (c, bytes) in images.iter().enumerate() {
        let f = encode_chunks(&inf, c, bytes, None);
        for r in 0..n {
            out[r * e + c * fd..r * e + (c + 1) * fd].copy_from_slice(&f[r * fd..(r + 1) * fd]);
        }
    }
    out
}

/// Encodes one dataset's episodes: per episode, its frames then its goal, per variant and
/// camera. Variant v's crops come from a stream seeded by (`salt`, episode).
fn encode_dataset(
    inf: &Heetr,
    (ds, sampler): (&Dataset, &WindowSampler),
    map: &[usize],
    variants: usize,
    salt: u64,
) -> Result<DatasetEmbeddings> {
    let cfg = inf.config();
    let (fd, e, s, cs) = (
        cfg.feature_dim,
        cfg.embed_dim(),
        cfg.image_size,
        cfg.crop_size,
    );
    let fsz = s * s * 3;
    let mut frames = Vec::with_capacity(ds.len());
    let mut goals = Vec::with_capacity(ds.len());
    for i in 0..ds.len() {
        let data = sampler.cache().get(i, &ds.path_of(i))?;
        let steps = if data.meta.has.video {
            data.num_steps()
        } else {
            0
        };
        let n = steps + 1;
        let mut f = vec![0f32; variants * steps * e];
        let mut g = vec![0f32; variants * e];
        let mut rng = ChaCha8Rng::seed_from_u64(crate::rng::mix(salt, i as u64));
        for (c, &j) in map.iter().enumerate() {
            let mut bytes = Vec::with_capacity(n * fsz);
            if steps > 0 {
                bytes.extend_from_slice(&data.frames[j][..steps * fsz]);
                bytes.extend_from_slice(goal_frame(&data, j));
            } else {
                bytes.resize(fsz, 0); // the sampler's goal of an episode without video
            }
            for v in 0..variants {
                let off = (v > 0).then(|| random_offsets(&mut rng, n, s, cs));
                let out = encode_chunks(inf, c, &bytes, off.as_deref());
                for r in 0..n {
                    let src = &out[r * fd..(r + 1) * fd];
                    let dst = if r < steps {
                        &mut f[(v * steps + r) * e..]
                    } else {
                        &mut g[v * e..]
                    };
                    dst[c * fd..(c + 1) * fd].copy_from_slice(src);
                }
            }
        }
        frames.push(f);
        goals.push(g);
    }
    Ok(DatasetEmbeddings {
        variants,
        frames,
        goals,
    })
}

/// How a step's images reach the model, chosen once per run from the config.
pub enum Images {
    /// Frozen encoder, `train.embedding_cache`: embeddings from host memory.
    Cached(EmbeddingCache),
    /// Trainable encoder, `train.frame_dedup`: each distinct image encoded once.
    Distinct,
    /// Every slot encoded as it stands ([`Heetr::encode`]).
    PerWindow,
}

impl Images {
    /// The path for a run: the cache when the encoder is frozen and the cache is on, distinct
    /// images when the encoder trains and dedup is on, else per window.
    pub fn choose(frozen_encoder: bool, t: &crate::TrainConfig) -> Self {
        match (frozen_encoder, t.embedding_cache, t.frame_dedup) {
            (true, true, _) => Self::PerWindow, // replaced by `Cached` once built
            (false, _, true) => Self::Distinct,
            _ => Self::PerWindow,
        }
    }

    /// Features of a training batch of source `src`. `crop_seed` seeds this step's crops on
    /// the cached and distinct paths; the per-window path uses the model's crop RNG (seeded by
    /// the trainer with the same value).
    pub fn train_features(
        &self,
        model: &Heetr,
        src: usize,
        input: &ModelInput,
        ids: &FrameIds,
        crop_seed: u64,
    ) -> Features {
        let mut rng = ChaCha8Rng::seed_from_u64(crop_seed);
        match self {
            Self::Cached(c) => c
                .features(src, false, input, ids, &mut rng, &model.device())
                .unwrap_or_else(|| zero_features(model, input)),
            Self::Distinct => encode_distinct(model, input, &Plan::new(input, ids), &mut rng, true),
            Self::PerWindow => model.encode(input, true),
        }
    }

    /// Features of a validation batch for `inf` (an inference copy): centre crops, running
    /// statistics, from the cache when there is one.
    pub fn validation_features(
        &self,
        inf: &Heetr,
        src: usize,
        input: &ModelInput,
        ids: &FrameIds,
    ) -> Features {
        let mut rng = ChaCha8Rng::seed_from_u64(0); // unused: validation takes the centre crop
        match self {
            Self::Cached(c) => c
                .features(src, true, input, ids, &mut rng, &inf.device())
                .unwrap_or_else(|| zero_features(inf, input)),
            _ => inf.encode(input, false),
        }
    }
}

/// Features of a batch without video: nothing reads them (the goal and camera tokens are
/// placeholders, L_V needs video), so zeros stand in for encoding the zero goal images.
fn zero_features(model: &Heetr, input: &ModelInput) -> Features {
    let (b, w, e, dev) = (
        input.batch,
        input.window,
        model.config().embed_dim(),
        model.device(),
    );
    Features {
        goal: Tensor::zeros([b, e], &dev),
        frames: Tensor::zeros([b, w, e], &dev),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use heetr_core::burn::module::{Module, ModuleVisitor, Param, ParamId};
    use heetr_core::burn::optim::GradientsParams;
    use heetr_core::{losses, EncoderKind, Group, LossWeights, NormKind, StepData};
    use heetr_data::sampler::{GoalSource, SamplerConfig};
    use heetr_data::EpisodeCache;

    use crate::synthetic::{write_dataset, SyntheticSpec};

    const CAMS: [&str; 2] = ["corner", "wrist"];

    fn model_cfg(norm: NormKind, crop: usize) -> heetr_core::ModelConfig {
        heetr_core::ModelConfig {
            cameras: CAMS.iter().map(|c| c.to_string()).collect(),
            image_size: 16,
            crop_size: crop,
            encoder: EncoderKind::Small,
            norm,
            norm_groups: 4,
            keypoints: 4,
            feature_dim: 8,
            proprio_dim: 4,
            action_dim: 2,
            window: 4,
            width: 32,
            heads: 2,
            layers: 1,
            ..Default::default()
        }
    }

    /// A 3-episode, 2-camera dataset and a sampler of 8 windows (so frames repeat).
    fn data(dir: &std::path::Path, goal: GoalSource) -> (Dataset, WindowSampler) {
        let spec = SyntheticSpec {
            episodes: 3,
            min_steps: 7,
            max_steps: 9,
            cameras: CAMS.iter().map(|c| c.to_string()).collect(),
            tasks: vec!["t".into()],
            ..Default::default()
        };
        write_dataset(dir, &spec).unwrap();
        let ds = Dataset::open(dir).unwrap();
        let sc = SamplerConfig {
            window: 4,
            batch_size: 8,
            goal,
            seed: 5,
        };
        let sampler = WindowSampler::new(&ds, sc, Arc::new(EpisodeCache::new(64 << 20))).unwrap();
        (ds, sampler)
    }

    fn input_of(cfg: &heetr_core::ModelConfig, b: Batch) -> ModelInput {
        crate::data::batch_input(b, cfg).unwrap()
    }

    struct Collect<'a> {
        grads: &'a GradientsParams,
        out: Vec<(ParamId, Vec<f32>)>,
    }
    impl ModuleVisitor for Collect<'_> {
        fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
            if let Some(g) = self.grads.get::<D>(p.id) {
                self.out
                    .push((p.id, g.into_data().try_to_vec::<f32>().unwrap()));
            }
        }
    }

    /// (loss, gradient of every parameter that has one) of one training forward.
    fn loss_and_grads(
        model: &Heetr,
        out: heetr_core::Outputs,
        input: &ModelInput,
    ) -> (f32, Vec<(ParamId, Vec<f32>)>) {
        let l = losses(&out, input, LossWeights::default(), true);
        let loss: f32 = l.total.clone().into_scalar();
        let grads = GradientsParams::from_grads(l.total.backward(), model);
        let mut c = Collect {
            grads: &grads,
            out: Vec::new(),
        };
        model.visit(&mut c);
        (loss, c.out)
    }

    fn assert_close(a: &(f32, Vec<(ParamId, Vec<f32>)>), b: &(f32, Vec<(ParamId, Vec<f32>)>)) {
        assert!(
            (a.0 - b.0).abs() <= 1e-5 * a.0.abs().max(1.0),
            "loss {} vs {}",
            a.0,
            b.0
        );
        assert_eq!(a.1.len(), b.1.len(), "parameters with a gradient");
        for ((ia, ga), (ib, gb)) in a.1.iter().zip(&b.1) {
            assert_eq!(ia, ib);
            let scale = ga.iter().fold(0f32, |m, x| m.max(x.abs())).max(1e-3);
            for (x, y) in ga.iter().zip(gb) {
                assert!(
                    (x - y).abs() <= 1e-4 * scale,
                    "gradient {x} vs {y} (max {scale})"
                );
            }
        }
    }

    fn model(cfg: &heetr_core::ModelConfig, frozen_encoder: bool) -> (Heetr, Device) {
        let dev = Device::flex().autodiff();
        dev.seed(3);
        let mut m = Heetr::new(cfg, &dev).unwrap();
        if frozen_encoder {
            for c in CAMS {
                m = m.set_trainable(&Group::Encoder(c.into()), false).unwrap();
            }
        }
        (m, dev)
    }

    #[test]
    fn a_step_on_cached_embeddings_equals_the_uncached_step() {
        let tmp = tempfile::tempdir().unwrap();
        let (ds, sampler) = data(tmp.path(), GoalSource::OtherEpisode);
        // Crop = image, so the uncached path's random crop is the cache's centre crop. GroupNorm:
        // with BatchNorm the uncached path uses batch statistics (docs/TRAINING.md), the cache
        // running ones, by design.
        // Dropout on (0.2, 0.1): both paths draw their masks from the model's stream, reseeded.
        let cfg = model_cfg(NormKind::Group, 16);
        let (m, dev) = model(&cfg, true);
        let batch = sampler.batch(0).unwrap();
        let ids = FrameIds::of(&batch);
        let input = input_of(&cfg, batch);

        m.seed_crops(1);
        m.seed_dropout(7);
        let uncached = loss_and_grads(&m, m.forward(&input, true).unwrap(), &input);

        let src = CacheSource {
            train: (&ds, &sampler),
            validation: None,
            camera_map: &[Some(0), Some(1)],
        };
        let cache = EmbeddingCache::build(&m, &[src], 0, 0, 1 << 30).unwrap();
        assert_eq!(
            cache.images,
            ds.episodes()
                .iter()
                .map(|e| e.meta.num_steps as u64 + 1)
                .sum::<u64>()
        );
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let feats = cache
            .features(0, false, &input, &ids, &mut rng, &dev)
            .unwrap();
        m.seed_dropout(7);
        let out = m.forward_features(&feats, StepData::from(&input), true);
        let cached = loss_and_grads(&m, out, &input);
        assert!(!cached.1.is_empty(), "the transformer has gradients");
        assert_close(&uncached, &cached);
    }

    #[test]
    fn a_cache_over_the_budget_is_a_config_error_before_encoding() {
        let tmp = tempfile::tempdir().unwrap();
        let (ds, sampler) = data(tmp.path(), GoalSource::SameEpisode);
        let (m, _) = model(&model_cfg(NormKind::Batch, 12), true);
        let src = CacheSource {
            train: (&ds, &sampler),
            validation: None,
            camera_map: &[Some(0), Some(1)],
        };
        let e = EmbeddingCache::build(&m, &[src], 3, 0, 1000)
            .err()
            .unwrap()
            .to_string();
        assert!(
            e.contains("train.embedding_cache") && e.contains("train.cache_bytes"),
            "{e}"
        );
        assert!(e.contains("x 4 crops"), "{e}");
    }

    #[test]
    fn distinct_frames_give_the_duplicated_paths_loss_and_gradients() {
        let tmp = tempfile::tempdir().unwrap();
        let (_, sampler) = data(tmp.path(), GoalSource::SameEpisode);
        // GroupNorm normalises per image, so statistics do not depend on duplicates.
        let cfg = model_cfg(NormKind::Group, 16);
        let (m, _) = model(&cfg, false);
        let batch = sampler.batch(0).unwrap();
        let ids = FrameIds::of(&batch);
        let input = input_of(&cfg, batch);
        let plan = Plan::new(&input, &ids);
        assert!(
            plan.distinct() < plan.total(),
            "{} vs {}",
            plan.distinct(),
            plan.total()
        );
        m.seed_crops(1);
        m.seed_dropout(7);
        let dup = loss_and_grads(&m, m.forward(&input, true).unwrap(), &input);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        m.seed_dropout(7);
        let feats = encode_distinct(&m, &input, &plan, &mut rng, true);
        let out = m.forward_features(&feats, StepData::from(&input), true);
        let distinct = loss_and_grads(&m, out, &input);
        assert!(
            distinct.1.len() > 20,
            "encoder parameters have gradients too"
        );
        assert_close(&dup, &distinct);
    }

    #[test]
    fn a_frame_shared_by_windows_gets_one_random_crop() {
        let tmp = tempfile::tempdir().unwrap();
        let (_, sampler) = data(tmp.path(), GoalSource::SameEpisode);
        let cfg = model_cfg(NormKind::Group, 10);
        let (m, _) = model(&cfg, false);
        let batch = sampler.batch(0).unwrap();
        let ids = FrameIds::of(&batch);
        let input = input_of(&cfg, batch);
        let plan = Plan::new(&input, &ids);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let f = encode_distinct(&m, &input, &plan, &mut rng, true);
        let e = cfg.embed_dim();
        let v: Vec<f32> = f.frames.into_data().try_to_vec().unwrap();
        let (mut shared, mut differ) = (0, 0);
        for r in 0..plan.frame_row.len() {
            for q in 0..r {
                if let (Some(a), Some(b)) = (plan.frame_row[r], plan.frame_row[q]) {
                    let same = v[r * e..(r + 1) * e] == v[q * e..(q + 1) * e];
                    if a == b {
                        assert!(same, "slots {r} and {q} show one frame");
                        shared += 1;
                    } else if !same {
                        differ += 1;
                    }
                }
            }
        }
        assert!(
            shared > 0 && differ > 0,
            "{shared} shared, {differ} differing pairs"
        );
    }
}
