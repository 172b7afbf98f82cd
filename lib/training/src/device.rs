//! The compute device, chosen at run time: `cpu` (burn's flex backend, the
//! fastest CPU backend tried) or `wgpu` (burn's wgpu backend on any Vulkan
//! GPU, or lavapipe; needs the root package's `gpu` feature, which turns on
//! this crate's `wgpu`).

use anyhow::Result;
use burn::tensor::Device;
use serde::{Deserialize, Serialize};

/// Where a model runs: a config's `device` field and the tools' `--device`.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Default,
    Serialize,
    Deserialize,
    clap::ValueEnum,
    schemars::JsonSchema,
)]
#[serde(rename_all = "lowercase")]
pub enum DeviceKind {
    /// burn's CPU backend (flex).
    #[default]
    #[serde(alias = "flex")]
    #[value(alias = "flex")]
    Cpu,
    /// burn's wgpu backend: any Vulkan GPU, or lavapipe (a build with
    /// `--features gpu`).
    Wgpu,
}

impl DeviceKind {
    /// The name a config's `device` field takes.
    pub fn name(self) -> &'static str {
        match self {
            DeviceKind::Cpu => "cpu",
            DeviceKind::Wgpu => "wgpu",
        }
    }

    /// Whether this build has the backend.
    pub fn is_built(self) -> bool {
        match self {
            DeviceKind::Cpu => true,
            DeviceKind::Wgpu => cfg!(feature = "wgpu"),
        }
    }

    /// The device (an error in a build without its backend).
    pub fn device(self) -> Result<Device> {
        match self {
            DeviceKind::Cpu => Ok(Device::flex()),
            #[cfg(feature = "wgpu")]
            DeviceKind::Wgpu => Ok(Device::wgpu(Default::default())),
            #[cfg(not(feature = "wgpu"))]
            DeviceKind::Wgpu => anyhow::bail!(
                "device \"wgpu\" needs a build with `--features gpu` (cargo build --release --features gpu)"
            ),
        }
    }
}

/// Checks a config's device field: a build without the `wgpu` feature
/// refuses "wgpu" at load, before any work (names it does not know are
/// refused when the config is read).
pub fn check(c: &mut activetouch_config::Checks, field: &str, kind: DeviceKind) {
    c.rule(
        field,
        "must be a backend of this build (\"wgpu\" needs `--features gpu`)",
    );
    if !kind.is_built() {
        c.fail(
            field,
            format!("{:?}", kind.name()),
            "must be \"cpu\" (this build has no GPU backend: build with `--features gpu`)",
        );
    }
}

/// The values of an f32 tensor of burn's CPU backend as one slice (copied
/// only when its layout is not contiguous): what every host operation of
/// CPU training (`conv`, `norm`, the reconstruction model's fused
/// operations) reads. `op` names the operation in the panic on another
/// dtype.
pub fn host_f32<'a>(
    t: &'a burn::backend::flex::FlexTensor,
    op: &str,
) -> std::borrow::Cow<'a, [f32]> {
    assert_eq!(
        t.dtype(),
        burn::tensor::DType::F32,
        "{op} supports f32 tensors only"
    );
    match t.as_slice::<f32>() {
        Some(s) => std::borrow::Cow::Borrowed(s),
        None => std::borrow::Cow::Owned(t.to_contiguous().as_slice::<f32>().unwrap().to_vec()),
    }
}

/// Whether the fused host operations of CPU training may run in this
/// process: the batch norm + ReLU blocks (`norm`), the reconstruction
/// model's graph aggregation, positional code and bilinear sampling of
/// the image features, and the direct convolution (`conv`'s layers of
/// stride 1 and 2). `ACTIVETOUCH_UNFUSED=1` in the
/// environment turns them all off for a whole process (a tool's run, a
/// bench): burn's tensor operations and the im2col lowering compute every
/// step, for comparisons; each but the last also has its own switch for
/// tests.
pub fn fused_host_operations() -> bool {
    static OFF: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    !*OFF.get_or_init(|| std::env::var_os("ACTIVETOUCH_UNFUSED").is_some_and(|v| v != "0"))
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
