//! The compute device, chosen at run time: `cpu` (burn's flex backend, the
//! fastest CPU backend tried) or `wgpu` (burn's wgpu backend on any Vulkan
//! GPU, or lavapipe; needs the root package's `gpu` feature, which turns on
//! this crate's `wgpu`).

use anyhow::{Result, bail};
use burn::tensor::Device;

/// The device named `name`.
pub fn device(name: &str) -> Result<Device> {
    match name {
        "cpu" | "flex" => Ok(Device::flex()),
        #[cfg(feature = "wgpu")]
        "wgpu" => Ok(Device::wgpu(Default::default())),
        #[cfg(not(feature = "wgpu"))]
        "wgpu" => bail!(
            "device \"wgpu\" needs a build with `--features gpu` (cargo build --release --features gpu)"
        ),
        other => bail!("unknown device {other:?}: use \"cpu\" or \"wgpu\""),
    }
}

/// The device names this build accepts.
#[cfg(feature = "wgpu")]
pub const DEVICES: [&str; 3] = ["cpu", "flex", "wgpu"];
#[cfg(not(feature = "wgpu"))]
pub const DEVICES: [&str; 2] = ["cpu", "flex"];

/// Checks a config's device field against [`DEVICES`] (a build without the
/// `wgpu` feature refuses "wgpu" at load, before any work).
pub fn check_name(c: &mut activetouch_config::Checks, field: &str, name: &str) {
    if !DEVICES.contains(&name) {
        let hint = if name == "wgpu" {
            " (this build has no GPU backend: build with `--features gpu`)"
        } else {
            ""
        };
        c.fail(
            field,
            format!("{name:?}"),
            &format!("must be one of {}{hint}", DEVICES.join(", ")),
        );
    }
}

/// Whether `device` is the CPU backend without autodiff (inference): where
/// a few of the reconstruction model's operations take a host path that
/// computes the same numbers, digit for digit, with less memory traffic
/// (`recon::layers::nerf_embedding`, `recon::graph::BatchGraph`).
pub fn is_plain_cpu(device: &Device) -> bool {
    !device.is_autodiff() && *device == Device::flex()
}

/// A process-wide lock around "seed the generator, then draw from it".
static SEEDING: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Draws every parameter of a module now: burn initialises parameters
/// lazily, at their first use.
struct Materialise;

impl burn::module::ModuleVisitor for Materialise {
    fn visit_float<const D: usize>(
        &mut self,
        param: &burn::module::Param<burn::tensor::Tensor<D>>,
    ) {
        let _ = param.val();
    }
}

/// Runs `init` (a network's initialisation) right after seeding
/// `device`'s generator with `seed`, and draws all its parameters, holding
/// a process-wide lock: burn's generator is global and its parameters are
/// initialised lazily, so two threads that initialise at once (parallel
/// tests, a grid run in threads) would otherwise mix streams.
pub fn seeded<M: burn::module::Module>(device: &Device, seed: u64, init: impl FnOnce() -> M) -> M {
    let _guard = SEEDING.lock().unwrap_or_else(|e| e.into_inner());
    device.seed(seed);
    let module = init();
    module.visit(&mut Materialise);
    module
}
