//! Adam as every trainer runs it: burn's Adam (β = (0.9, 0.999), no
//! weight decay, no AMSGrad), with its update computed on burn's CPU
//! backend in three passes over a parameter — the first moment, the
//! second, the parameter — where burn's tensor operations make thirteen,
//! each into a fresh buffer (40 ms of a 0.33 s touch CNN step, 8.9 M
//! parameters). The same f32 operations in the same order: the same
//! digits (a test checks it), the same state (`burn::optim::AdamState`, so
//! checkpoints read and write as burn's Adam's). On other devices, on a
//! parameter's first step and with `ACTIVETOUCH_UNFUSED=1`, burn's Adam
//! computes the step.

use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::{Flex, backend_extension};
use burn::optim::{AdamConfig, AdamState, AdaptiveMomentumState, LearningRate, Optimizer};
use burn::tensor::{Device, Tensor, TensorData};
use rayon::prelude::*;

use crate::device::host_f32;
use crate::vectorised;

#[backend_extension(Flex)]
pub trait FusedAdamBackend: burn::backend::Backend {
    /// `moment · beta + g · factor`, `g` squared first if `square`.
    fn adam_moment(
        moment: FloatTensor<Self>,
        grad: FloatTensor<Self>,
        beta: f32,
        factor: f32,
        square: bool,
    ) -> FloatTensor<Self>;

    /// `param − (m · combined / (√v + epsilon)) · lr`.
    fn adam_update(
        param: FloatTensor<Self>,
        moment_1: FloatTensor<Self>,
        moment_2: FloatTensor<Self>,
        combined: f32,
        epsilon: f32,
        lr: f32,
    ) -> FloatTensor<Self>;
}

/// Elements per parallel task.
const CHUNK: usize = 1 << 14;

fn tensor_like(like: &FlexTensor, values: Vec<f32>) -> FlexTensor {
    FlexTensor::from_data(TensorData::new(values, like.layout().shape().clone()))
}

/// The values of `t`, to overwrite in place, when `t` holds them alone
/// (contiguous from its start, f32).
fn owned_values(t: &mut FlexTensor) -> Option<&mut [f32]> {
    let n = t.layout().num_elements();
    if t.dtype() != burn::tensor::DType::F32 || !t.is_contiguous() || t.layout().start_offset() != 0
    {
        return None;
    }
    t.try_storage_mut::<f32>().map(|s| &mut s[..n])
}

vectorised! {
    /// `m = m·β + g·factor` (`g²` if `square`).
    fn moment_in_place(m: &mut [f32], g: &[f32], coefficients: [f32; 2], square: bool) {
        let [beta, factor] = coefficients;
        let pairs = m.iter_mut().zip(g);
        if square {
            pairs.for_each(|(m, &g)| *m = *m * beta + (g * g) * factor);
        } else {
            pairs.for_each(|(m, &g)| *m = *m * beta + g * factor);
        }
    }
}

vectorised! {
    /// `p = p − (m·combined / (√v + ε))·lr`.
    fn update_in_place(p: &mut [f32], m: &[f32], v: &[f32], coefficients: [f32; 3]) {
        let [combined, epsilon, lr] = coefficients;
        for ((p, &m), &v) in p.iter_mut().zip(m).zip(v) {
            *p -= ((m * combined) / (v.sqrt() + epsilon)) * lr;
        }
    }
}

impl FusedAdamBackend for Flex {
    fn adam_moment(
        mut moment: FlexTensor,
        grad: FlexTensor,
        beta: f32,
        factor: f32,
        square: bool,
    ) -> FlexTensor {
        let g = host_f32(&grad, "adam");
        // In place where the tensor holds its values alone (every step
        // after the first), else in a copy.
        let mut copy = None;
        let m = match owned_values(&mut moment) {
            Some(m) => {
                IN_PLACE.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                m
            }
            None => copy.insert(host_f32(&moment, "adam").into_owned()),
        };
        assert_eq!(
            m.len(),
            g.len(),
            "adam: a moment and its gradient of one size"
        );
        m.par_chunks_mut(CHUNK)
            .zip(g.par_chunks(CHUNK))
            .for_each(|(m, g)| moment_in_place(m, g, [beta, factor], square));
        match copy {
            Some(values) => tensor_like(&moment, values),
            None => moment,
        }
    }

    fn adam_update(
        mut param: FlexTensor,
        moment_1: FlexTensor,
        moment_2: FlexTensor,
        combined: f32,
        epsilon: f32,
        lr: f32,
    ) -> FlexTensor {
        let (m, v) = (host_f32(&moment_1, "adam"), host_f32(&moment_2, "adam"));
        let mut copy = None;
        let p = match owned_values(&mut param) {
            Some(p) => {
                IN_PLACE.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                p
            }
            None => copy.insert(host_f32(&param, "adam").into_owned()),
        };
        assert!(
            m.len() == p.len() && v.len() == p.len(),
            "adam: moments of the parameter's size"
        );
        p.par_chunks_mut(CHUNK)
            .zip(m.par_chunks(CHUNK).zip(v.par_chunks(CHUNK)))
            .for_each(|(p, (m, v))| update_in_place(p, m, v, [combined, epsilon, lr]));
        match copy {
            Some(values) => tensor_like(&param, values),
            None => param,
        }
    }
}

static IN_PLACE: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);

/// How many of the fused update's moments and parameters were updated in
/// place (their tensors held their values alone) in this process.
pub fn in_place_updates() -> usize {
    IN_PLACE.load(std::sync::atomic::Ordering::Relaxed)
}

static FUSED_STEPS: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);

/// How many parameter steps the fused update took in this process (for
/// tests: that a comparison exercised it).
pub fn fused_steps() -> usize {
    FUSED_STEPS.load(std::sync::atomic::Ordering::Relaxed)
}

/// Adam's β₁ and β₂ (burn's and PyTorch's defaults).
const BETA_1: f32 = 0.9;
const BETA_2: f32 = 0.999;

/// The trainers' Adam (see the module's documentation).
#[derive(Clone)]
pub struct FusedAdam {
    burn: burn::optim::Adam,
    epsilon: f32,
}

impl FusedAdam {
    /// β = (0.9, 0.999) and the given ε, as `AdamConfig::new().with_epsilon(ε)`.
    pub fn new(epsilon: f32) -> FusedAdam {
        let config = AdamConfig::new()
            .with_beta_1(BETA_1)
            .with_beta_2(BETA_2)
            .with_epsilon(epsilon);
        FusedAdam {
            burn: config.build(),
            epsilon,
        }
    }
}

static FUSED: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(true);

/// Turns the fused update on or off (on by default): off, burn's Adam
/// computes every step, for comparisons.
pub fn set_fused_adam(on: bool) {
    FUSED.store(on, std::sync::atomic::Ordering::Relaxed);
}

fn on_flex<const D: usize>(t: &Tensor<D>) -> bool {
    FUSED.load(std::sync::atomic::Ordering::Relaxed)
        && crate::device::fused_host_operations()
        && crate::conv::is_flex(&t.device())
        && !t.device().is_autodiff()
        && t.dtype() == burn::tensor::DType::F32
}

impl Optimizer for FusedAdam {
    type State<const D: usize> = AdamState<D>;

    fn step<const D: usize>(
        &self,
        lr: LearningRate,
        tensor: Tensor<D>,
        grad: Tensor<D>,
        state: Option<AdamState<D>>,
    ) -> (Tensor<D>, Option<AdamState<D>>) {
        let fused = |s: &AdamState<D>| {
            on_flex(&tensor)
                && on_flex(&grad)
                && s.momentum.max_moment_2.is_none()
                && [&s.momentum.moment_1, &s.momentum.moment_2]
                    .iter()
                    .all(|m| on_flex(m) && m.dims() == tensor.dims())
        };
        let state = match state {
            Some(s) if fused(&s) => s,
            state => return self.burn.step(lr, tensor, grad, state),
        };
        FUSED_STEPS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let AdaptiveMomentumState {
            time,
            moment_1,
            moment_2,
            ..
        } = state.momentum;
        type Ext = burn::backend::Dispatch;
        let m = Tensor::<D>::from_dispatch(<Ext as FusedAdamBackend>::adam_moment(
            moment_1.into_dispatch(),
            grad.clone().into_dispatch(),
            BETA_1,
            1.0 - BETA_1,
            false,
        ));
        let v = Tensor::<D>::from_dispatch(<Ext as FusedAdamBackend>::adam_moment(
            moment_2.into_dispatch(),
            grad.into_dispatch(),
            BETA_2,
            1.0 - BETA_2,
            true,
        ));
        let time = time + 1;
        let t = time as i32;
        // As burn's AdaptiveMomentum::transform computes them, in f32.
        let bias_correction2_sqrt = (1.0 - BETA_2.powi(t)).sqrt();
        let combined = bias_correction2_sqrt / (1.0 - BETA_1.powi(t));
        let p = Tensor::<D>::from_dispatch(<Ext as FusedAdamBackend>::adam_update(
            tensor.into_dispatch(),
            m.clone().into_dispatch(),
            v.clone().into_dispatch(),
            combined,
            self.epsilon * bias_correction2_sqrt,
            lr as f32,
        ));
        let momentum = AdaptiveMomentumState::new(time, m, v);
        (p, Some(AdamState::new(momentum)))
    }

    fn to_device<const D: usize>(state: AdamState<D>, device: &Device) -> AdamState<D> {
        <burn::optim::Adam as Optimizer>::to_device(state, device)
    }
}
