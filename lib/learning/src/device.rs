//! The compute device, chosen at run time: `cpu` (burn's flex backend, the
//! fastest CPU backend tried) or `wgpu` (burn's wgpu backend on any Vulkan
//! GPU, or lavapipe; needs the `wgpu` cargo feature).

use anyhow::{Result, bail};
use burn::tensor::Device;

/// The device named `name`.
pub fn device(name: &str) -> Result<Device> {
    match name {
        "cpu" | "flex" => Ok(Device::flex()),
        #[cfg(feature = "wgpu")]
        "wgpu" => Ok(Device::wgpu(Default::default())),
        #[cfg(not(feature = "wgpu"))]
        "wgpu" => bail!("device \"wgpu\" needs a build with `--features wgpu`"),
        other => bail!("unknown device {other:?}: use \"cpu\" or \"wgpu\""),
    }
}
