//! Where a model runs, as users write it: `cpu` (burn's `flex`, always built), `cuda` or
//! `cuda:N`, `wgpu` or `wgpu:N`. The GPU backends are cargo features (`cuda`, `wgpu`) that
//! the defaults and CI never enable: `cuda` fetches LLVM while it builds, so it builds only
//! where the internet is reachable; `wgpu` builds offline but takes long.

use burn::tensor::Device;

use crate::error::{HeetrError, Result};

/// The device names [`device`] accepts, for help texts and errors.
pub const DEVICE_NAMES: &str = "cpu, cuda, cuda:N, wgpu, wgpu:N";

/// Parses a device name (see [`DEVICE_NAMES`]). A GPU name in a build without its feature is an
/// error that says how to build it.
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
        ("wgpu", i) => wgpu(i),
        _ => Err(HeetrError::Device(format!(
            "unknown device `{name}` (expected one of {DEVICE_NAMES})"
        ))),
    }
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
fn wgpu(index: Option<usize>) -> Result<Device> {
    use burn::tensor::DeviceKind;
    Ok(Device::wgpu(index.map_or(
        DeviceKind::DefaultDevice,
        DeviceKind::DiscreteGpu,
    )))
}

#[cfg(not(feature = "wgpu"))]
fn wgpu(_: Option<usize>) -> Result<Device> {
    Err(not_built("wgpu", " (Vulkan, Metal or DX12 where it runs)"))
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
        ] {
            let e = device(bad).unwrap_err().to_string();
            assert!(e.contains(want), "{bad}: {e}");
        }
        #[cfg(not(feature = "cuda"))]
        {
            let e = device("cuda:0").unwrap_err().to_string();
            assert!(e.contains("--features cuda"), "{e}");
        }
    }
}
