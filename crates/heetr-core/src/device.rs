//! Where a model runs, as users write it: `cpu` (burn's `flex`, always built), `cuda` or
//! `cuda:N`, `wgpu` or `wgpu:N`, `vulkan` or `vulkan:N`. The GPU backends are cargo features
//! (`cuda`, `wgpu`, `vulkan`, each with burn's `autotune` and `fusion`) that the defaults and CI
//! never enable: `cuda` fetches LLVM while it builds, so it builds only where the internet is
//! reachable (docs/TRAINING.md, "GPUs"); `wgpu` (WGSL shaders) and `vulkan` (SPIR-V, which
//! reaches the tensor cores) build offline. `vulkan` implies `wgpu`.
//!
//! A wgpu or Vulkan device is opened here, once per name and process, so that a machine with no
//! adapter fails with an error naming what to install instead of a panic at the first tensor.

use burn::tensor::Device;

use crate::error::{HeetrError, Result};

/// The device names [`device`] accepts, for help texts and errors.
pub const DEVICE_NAMES: &str = "cpu, cuda, cuda:N, wgpu, wgpu:N, vulkan, vulkan:N";

/// Parses a device name (see [`DEVICE_NAMES`]). A GPU name in a build without its feature is an
/// error that says how to build it; a wgpu or Vulkan name with no adapter behind it, one that
/// says what to install.
pub fn device(name: &str) -> Result<Device> {
    let (kind, index) = match name.split_once(':') {
        Some((k, i)) => {
            let i = i.parse::<usize>().map_err(|_| {
                HeetrError::Device(format!(
                    "`{name}`: the index after `:` must be a number, e.g. cuda:0"
                ))
            })?;
            (k, Some(i))
        }
        None => (name, None),
    };
    match (kind, index) {
        ("cpu", None) => Ok(Device::flex()),
        ("cuda", i) => cuda(i),
        ("wgpu", i) => wgpu(name, i),
        ("vulkan", i) => vulkan(name, i),
        _ => Err(HeetrError::Device(format!(
            "unknown device `{name}` (expected one of {DEVICE_NAMES})"
        ))),
    }
}

/// What a device is, for logs: the CPU backend and its threads, or the GPU's own name and what
/// its kernels are compiled for (e.g. `NVIDIA H100 PCIe, ptx_sm90`; `llvmpipe (LLVM 15.0.6,
/// 256 bits), spirv...` for Mesa's software Vulkan device).
pub fn describe(dev: &Device) -> String {
    #[cfg(any(feature = "wgpu", feature = "cuda"))]
    if let Some(id) = dev.identity() {
        return format!("{} ({})", id.name, id.fingerprint);
    }
    let _ = dev;
    format!(
        "cpu (burn flex, {} threads)",
        std::thread::available_parallelism().map_or(1, |n| n.get())
    )
}

fn not_built(feature: &str, note: &str) -> HeetrError {
    HeetrError::Device(format!(
        "this heetr was built without the `{feature}` feature; rebuild with \
         `cargo build --release -p heetr-cli --features {feature}`{note}"
    ))
}

#[cfg(feature = "cuda")]
fn cuda(index: Option<usize>) -> Result<Device> {
    use burn::tensor::DeviceIndex;
    Ok(Device::cuda(
        index.map_or(DeviceIndex::Default, DeviceIndex::Specified),
    ))
}

#[cfg(not(feature = "cuda"))]
fn cuda(_: Option<usize>) -> Result<Device> {
    Err(not_built(
        "cuda",
        " (needs the CUDA driver where it runs and the internet while it builds)",
    ))
}

#[cfg(feature = "wgpu")]
fn wgpu(name: &str, index: Option<usize>) -> Result<Device> {
    open_wgpu(name, index, burn::tensor::wgpu::WgpuBackend::Auto)
}

#[cfg(not(feature = "wgpu"))]
fn wgpu(_: &str, _: Option<usize>) -> Result<Device> {
    Err(not_built(
        "wgpu",
        " (Vulkan, Metal or DX12 where it runs; no internet needed)",
    ))
}

#[cfg(feature = "vulkan")]
fn vulkan(name: &str, index: Option<usize>) -> Result<Device> {
    open_wgpu(name, index, burn::tensor::wgpu::WgpuBackend::Vulkan)
}

#[cfg(not(feature = "vulkan"))]
fn vulkan(_: &str, _: Option<usize>) -> Result<Device> {
    Err(not_built(
        "vulkan",
        " (a Vulkan driver where it runs; no internet needed)",
    ))
}

/// Opens the wgpu runtime for `name` (no index: the adapter wgpu ranks best, which
/// `CUBECL_WGPU_DEFAULT_DEVICE` overrides, e.g. `Cpu` for Mesa's lavapipe; `N`: the N-th discrete
/// GPU) on `api`, once per name: later calls get the same device.
#[cfg(feature = "wgpu")]
fn open_wgpu(
    name: &str,
    index: Option<usize>,
    api: burn::tensor::wgpu::WgpuBackend,
) -> Result<Device> {
    use burn::tensor::wgpu::WgpuInitError;
    use burn::tensor::DeviceKind;
    use std::sync::Mutex;

    static OPENED: Mutex<Vec<(String, Device)>> = Mutex::new(Vec::new());
    let mut opened = OPENED.lock().unwrap_or_else(|e| e.into_inner());
    if let Some((_, dev)) = opened.iter().find(|(n, _)| n == name) {
        return Ok(dev.clone());
    }
    let kind = index.map_or(DeviceKind::DefaultDevice, DeviceKind::DiscreteGpu);
    let dev = Device::wgpu_options()
        .device_kind(kind)
        .graphics_api(api)
        .init()
        .map_err(|e| {
            let hint = match e {
                WgpuInitError::AdapterUnavailable { .. } | WgpuInitError::RequestDevice { .. } => {
                    "; no usable adapter: install the Vulkan loader and a driver (Debian/Ubuntu: \
                     `apt-get install libvulkan1 mesa-vulkan-drivers` for Mesa's drivers, \
                     lavapipe among them, a CPU Vulkan device; NVIDIA: the driver's Vulkan ICD, \
                     `libnvidia-gl-<version>` in containers); `vulkaninfo --summary` \
                     (vulkan-tools) lists the adapters; `NAME` without an index takes the best \
                     adapter, `NAME:N` the N-th discrete GPU, and CUBECL_WGPU_DEFAULT_DEVICE=Cpu \
                     makes the CPU one the best"
                }
                _ => "",
            };
            HeetrError::Device(format!("`{name}`: {e}{hint}"))
        })?;
    opened.push((name.to_string(), dev.clone()));
    Ok(dev)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_parse_or_say_what_is_expected() {
        assert!(device("cpu").is_ok());
        for (bad, want) in [
            ("tpu", "unknown device `tpu`"),
            ("cpu:1", "unknown device `cpu:1`"),
            ("cuda:x", "must be a number"),
            ("vulkan:x", "must be a number"),
        ] {
            let e = device(bad).unwrap_err().to_string();
            assert!(e.contains(want), "{bad}: {e}");
        }
        for (name, feature, built) in [
            ("cuda:0", "cuda", cfg!(feature = "cuda")),
            ("wgpu", "wgpu", cfg!(feature = "wgpu")),
            ("vulkan:1", "vulkan", cfg!(feature = "vulkan")),
        ] {
            if !built {
                let e = device(name).unwrap_err().to_string();
                assert!(e.contains(&format!("--features {feature}")), "{e}");
            }
        }
        assert!(describe(&Device::flex()).starts_with("cpu (burn flex"));
    }
}
