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

/// A process-wide lock around "seed the generator, then draw from it".
static SEEDING: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Runs `init` (a network's initialisation) right after seeding
/// `device`'s generator with `seed`, holding a process-wide lock: burn's
/// generator is global, so two threads that seed and initialise at once
/// (parallel tests, a grid run in threads) would otherwise mix streams.
pub fn seeded<T>(device: &Device, seed: u64, init: impl FnOnce() -> T) -> T {
    let _guard = SEEDING.lock().unwrap_or_else(|e| e.into_inner());
    device.seed(seed);
    init()
}
