//! `heetr bench`: the model's training step and policy step on one device, on random inputs of
//! its shapes (heetr_core::bench), one JSON object a line (first the device as heetr opened it);
//! what `scripts/gpu_check.sh` runs on each device beside the CPU.

use anyhow::{Context, Result};
use clap::{Args, ValueEnum};
use heetr_core::ModelConfig;

#[derive(Clone, Copy, ValueEnum)]
pub enum ModelArg {
    /// PLEX's model (ResNet-18 encoder, 3 blocks of 256, window 30): the paper's.
    Paper,
    /// The small GroupNorm encoder of the cpu budget (`ModelConfig::small`).
    Small,
}

#[derive(Args)]
pub struct BenchArgs {
    /// Where it runs (heetr_core::DEVICE_NAMES: cpu, cuda[:N], wgpu[:N], vulkan[:N]).
    #[arg(long, default_value = "cpu")]
    pub device: String,
    /// Which model.
    #[arg(long, value_enum, default_value = "paper")]
    pub model: ModelArg,
    /// Windows per training step.
    #[arg(long, default_value_t = 2)]
    pub batch: usize,
    /// Timed training steps (after one warm-up step); 0 skips training.
    #[arg(long, default_value_t = 3)]
    pub steps: usize,
    /// Timed policy steps at a full window (after the window fills); 0 skips them.
    #[arg(long, default_value_t = 20)]
    pub policy_steps: usize,
}

pub fn run(a: BenchArgs) -> Result<()> {
    let cfg = match a.model {
        ModelArg::Paper => ModelConfig::default(),
        ModelArg::Small => ModelConfig::small(),
    };
    let model = match a.model {
        ModelArg::Paper => "paper",
        ModelArg::Small => "small",
    };
    anyhow::ensure!(a.batch > 0, "--batch must be at least 1");
    let dev = heetr_core::device(&a.device)?;
    let what = heetr_core::device::describe(&dev);
    let head = format!(
        "\"device\":{},\"adapter\":{},\"model\":\"{model}\"",
        serde_json::to_string(&a.device)?,
        serde_json::to_string(&what)?
    );
    println!("{{{head},\"mode\":\"device\"}}");
    if a.steps > 0 {
        let t = heetr_core::bench::train(&cfg, &dev, a.batch, a.steps)
            .with_context(|| format!("training steps on {}", a.device))?;
        println!(
            "{{{head},\"mode\":\"train\",\"batch\":{},\"steps\":{},\"s_per_step\":{:.4},\"windows_per_s\":{:.3},\"fwd_s\":{:.4},\"bwd_opt_s\":{:.4}}}",
            a.batch, a.steps, t.s_per_step, t.windows_per_s, t.fwd_s, t.bwd_opt_s
        );
    }
    if a.policy_steps > 0 {
        for cache in [true, false] {
            let ms = heetr_core::bench::policy_step_ms(&cfg, &dev, a.policy_steps, cache)
                .with_context(|| format!("policy steps on {}", a.device))?;
            println!(
                "{{{head},\"mode\":\"infer\",\"cache\":{cache},\"steps\":{},\"ms_per_step\":{ms:.2}}}",
                a.policy_steps
            );
        }
    }
    Ok(())
}
