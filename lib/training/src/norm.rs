//! Batch norm followed by ReLU, the block after every convolution of the
//! touch CNN (appendix C.1, Table 5) and the vision CNN (Table 6), as one
//! operation on burn's flex CPU backend, forward and backward.
//!
//! Why: burn 0.22 computes a training batch norm from tensor operations —
//! two transposing copies for the statistics, then subtract, divide,
//! multiply and add — and its backward from a dozen more, each a pass over
//! the whole activation with a fresh buffer; with the ReLU and its mask
//! that is about 25 passes per layer. Here the forward is two passes (the
//! statistics, then `relu(γ·x̂ + β)`) and the backward two (the two sums,
//! then the input gradient), the ReLU's mask recomputed from `x`:
//!
//! - `x̂ = (x − μ)·r`, `r = 1/√(σ² + ε)`, `z = γ·x̂ + β`, `y = max(z, 0)`;
//! - `g = dy·[z > 0]`, `dβ = Σ g`, `dγ = Σ g·x̂`,
//!   `dx = γ·r·(g − dβ/M − x̂·dγ/M)` over the `M` samples of a channel.
//!
//! μ and σ² (biased) are the batch's, summed in f64 per channel in a fixed
//! order, so results do not depend on the thread count; the running
//! statistics are updated as burn's `BatchNorm` does. Anywhere else (another
//! device, a frozen layer, a layer in evaluation on an autodiff device) this
//! is `relu(norm.forward(x))`.

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, Flex, backend_extension};
use burn::nn::BatchNorm;
use burn::tensor::activation::relu;
use burn::tensor::{DType, Tensor, TensorData};
use std::mem::MaybeUninit;

use rayon::prelude::*;

use crate::device::host_f32;
use crate::host::{select, written};
use crate::vectorised;

#[backend_extension(Flex, Autodiff)]
pub trait FusedNormBackend: burn::backend::Backend {
    /// `x [B, C, …]` → `[2, C]`: each channel's mean and biased variance
    /// over the batch and the spatial positions (no gradient).
    fn channel_statistics(x: FloatTensor<Self>) -> FloatTensor<Self>;

    /// `relu(γ·(x − μ)/√(σ² + ε) + β)` of `x [B, C, …]`, with `gamma`,
    /// `beta` `[C]` and `statistics` `[2, C]` (μ, σ²). With gradients, the
    /// statistics are taken to be `x`'s own (those of
    /// [`channel_statistics`](FusedNormBackend::channel_statistics)): the
    /// backward is the training batch norm's.
    fn batch_norm_relu(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        statistics: FloatTensor<Self>,
        epsilon: f64,
    ) -> FloatTensor<Self>;
}

/// (batch, channels, positions per channel and image) of `x [B, C, …]`.
fn layout(x: &FlexTensor) -> (usize, usize, usize) {
    let shape = x.layout().shape();
    assert!(
        shape.num_dims() >= 2,
        "batch_norm_relu: x must be [B, C, ...]"
    );
    let (b, c) = (shape[0], shape[1]);
    (b, c, shape.num_elements() / (b * c).max(1))
}

/// The planes `x[b, channel]` of every image, in image order.
fn planes(x: &[f32], [b, c, n]: [usize; 3], channel: usize) -> impl Iterator<Item = &[f32]> {
    (0..b).map(move |i| &x[(i * c + channel) * n..][..n])
}

/// Lanes of the vectorised sums: each sums in f32 over at most
/// [`FLUSH`] values of a plane, then into an f64 total.
const LANES: usize = 8;
const FLUSH: usize = 1024;

/// `(Σ f(a, b), Σ h(a, b))` over the pairs of `xs` and `ys` (equal
/// lengths), in f32 lanes flushed to f64 every [`FLUSH`] values: a fixed
/// order, whatever the thread count (the portable loops; the AVX2 ones
/// below sum in the same lanes).
#[inline(always)]
fn lane_sums(xs: &[f32], ys: &[f32], f: impl Fn(f32, f32) -> (f32, f32)) -> (f64, f64) {
    let (mut total_a, mut total_b) = (0.0f64, 0.0f64);
    for (xs, ys) in xs.chunks(FLUSH).zip(ys.chunks(FLUSH)) {
        let (mut a, mut b) = ([0.0f32; LANES], [0.0f32; LANES]);
        let (xv, ys_v) = (xs.chunks_exact(LANES), ys.chunks_exact(LANES));
        let (x_rest, y_rest) = (xv.remainder(), ys_v.remainder());
        for (x, y) in xv.zip(ys_v) {
            for l in 0..LANES {
                let (p, q) = f(x[l], y[l]);
                a[l] += p;
                b[l] += q;
            }
        }
        for (&x, &y) in x_rest.iter().zip(y_rest) {
            let (p, q) = f(x, y);
            a[0] += p;
            b[0] += q;
        }
        total_a += total(&a);
        total_b += total(&b);
    }
    (total_a, total_b)
}

/// A flush of [`lane_sums`]' lanes: their f64 sum, in lane order.
fn total(lanes: &[f32; LANES]) -> f64 {
    lanes.iter().map(|&v| v as f64).sum()
}

/// The 8 lanes of an AVX register.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn lanes_of(v: std::arch::x86_64::__m256) -> [f32; LANES] {
    let mut lanes = [0.0f32; LANES];
    // SAFETY: 8 floats.
    unsafe { std::arch::x86_64::_mm256_storeu_ps(lanes.as_mut_ptr(), v) };
    lanes
}

/// `(Σ (v − shift), Σ (v − shift)²)` over a plane (the lanes of
/// [`lane_sums`]; AVX2 where the CPU has it, the same digits).
fn shifted_sums(plane: &[f32], shift: f32) -> (f64, f64) {
    #[cfg(target_arch = "x86_64")]
    if crate::host::has_avx2() {
        // SAFETY: the CPU has AVX2 (checked).
        return unsafe { shifted_sums_avx2(plane, shift) };
    }
    lane_sums(plane, plane, |v, _| {
        let v = v - shift;
        (v, v * v)
    })
}

/// [`shifted_sums`] in AVX2 registers.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn shifted_sums_avx2(plane: &[f32], shift: f32) -> (f64, f64) {
    use std::arch::x86_64::*;
    let vshift = _mm256_set1_ps(shift);
    let (mut total_a, mut total_b) = (0.0f64, 0.0f64);
    for values in plane.chunks(FLUSH) {
        let (mut a, mut b) = (_mm256_setzero_ps(), _mm256_setzero_ps());
        let whole = values.len() / LANES * LANES;
        for i in (0..whole).step_by(LANES) {
            // SAFETY: i + 8 ≤ whole ≤ the slice's length.
            let v = _mm256_sub_ps(unsafe { _mm256_loadu_ps(values.as_ptr().add(i)) }, vshift);
            a = _mm256_add_ps(a, v);
            b = _mm256_add_ps(b, _mm256_mul_ps(v, v));
        }
        let (mut la, mut lb) = (lanes_of(a), lanes_of(b));
        for &v in &values[whole..] {
            let v = v - shift;
            la[0] += v;
            lb[0] += v * v;
        }
        total_a += total(&la);
        total_b += total(&lb);
    }
    (total_a, total_b)
}

vectorised! {
    /// `y = relu(scale·x + shift)` over a plane (`y` as long as `x` or
    /// shorter).
    fn normalise_plane(y: &mut [MaybeUninit<f32>], x: &[f32], scale: f32, shift: f32) {
        for (y, &x) in y.iter_mut().zip(x) {
            y.write((scale * x + shift).max(0.0));
        }
    }
}

/// `(Σ g, Σ g·x̂)` over a plane, `g = dy·[z > 0]`, with a channel's
/// `[scale, shift, r, μ]` (the lanes of [`lane_sums`]; AVX2 where the CPU
/// has it, the same digits).
fn gradient_sums(x: &[f32], dy: &[f32], coefficients: [f32; 4]) -> (f64, f64) {
    #[cfg(target_arch = "x86_64")]
    if crate::host::has_avx2() {
        // SAFETY: the CPU has AVX2 (checked).
        return unsafe { gradient_sums_avx2(x, dy, coefficients) };
    }
    let [scale, shift, r, mean] = coefficients;
    lane_sums(x, dy, |x, d| {
        let g = select(scale * x + shift > 0.0, d);
        (g, g * ((x - mean) * r))
    })
}

/// [`gradient_sums`] in AVX2 registers. (Written out: from the portable
/// loop the compiler loads `dy` value by value behind the mask's
/// branches.)
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn gradient_sums_avx2(xs: &[f32], ys: &[f32], coefficients: [f32; 4]) -> (f64, f64) {
    use std::arch::x86_64::*;
    let [scale, shift, r, mean] = coefficients;
    assert_eq!(xs.len(), ys.len());
    let (vs, vsh, vr, vm) = (
        _mm256_set1_ps(scale),
        _mm256_set1_ps(shift),
        _mm256_set1_ps(r),
        _mm256_set1_ps(mean),
    );
    let (mut total_a, mut total_b) = (0.0f64, 0.0f64);
    for (xs, ys) in xs.chunks(FLUSH).zip(ys.chunks(FLUSH)) {
        let (mut a, mut b) = (_mm256_setzero_ps(), _mm256_setzero_ps());
        let whole = xs.len() / LANES * LANES;
        for i in (0..whole).step_by(LANES) {
            // SAFETY: i + 8 ≤ whole ≤ the slices' lengths.
            let (x, d) = unsafe {
                (
                    _mm256_loadu_ps(xs.as_ptr().add(i)),
                    _mm256_loadu_ps(ys.as_ptr().add(i)),
                )
            };
            let z = _mm256_add_ps(_mm256_mul_ps(vs, x), vsh);
            let g = _mm256_and_ps(_mm256_cmp_ps::<_CMP_GT_OQ>(z, _mm256_setzero_ps()), d);
            let normalized = _mm256_mul_ps(_mm256_sub_ps(x, vm), vr);
            a = _mm256_add_ps(a, g);
            b = _mm256_add_ps(b, _mm256_mul_ps(g, normalized));
        }
        let (mut la, mut lb) = (lanes_of(a), lanes_of(b));
        for (&x, &d) in xs[whole..].iter().zip(&ys[whole..]) {
            let g = select(scale * x + shift > 0.0, d);
            la[0] += g;
            lb[0] += g * ((x - mean) * r);
        }
        total_a += total(&la);
        total_b += total(&lb);
    }
    (total_a, total_b)
}

/// `dx = γ·r·(g − mean(g) − x̂·mean(g·x̂))` over a plane (`dx` as long as
/// `x` or shorter), with a channel's `[scale, shift, r, μ]` and
/// `[γ·r, mean(g), mean(g·x̂)]` (AVX2 where the CPU has it, the same
/// digits).
fn plane_gradient(
    dx: &mut [MaybeUninit<f32>],
    x: &[f32],
    dy: &[f32],
    coefficients: [f32; 4],
    means: [f32; 3],
) {
    let n = dx.len().min(x.len()).min(dy.len());
    let (dx, x, dy) = (&mut dx[..n], &x[..n], &dy[..n]);
    let mut done = 0;
    #[cfg(target_arch = "x86_64")]
    if crate::host::has_avx2() {
        // SAFETY: the CPU has AVX2 (checked).
        done = unsafe { plane_gradient_avx2(dx, x, dy, coefficients, means) };
    }
    let [scale, shift, r, mean] = coefficients;
    let [gr, mean_g, mean_gx] = means;
    for ((dx, &x), &d) in dx[done..].iter_mut().zip(&x[done..]).zip(&dy[done..]) {
        let g = select(scale * x + shift > 0.0, d);
        let normalized = (x - mean) * r;
        dx.write(gr * (g - mean_g - normalized * mean_gx));
    }
}

/// The whole vectors of [`plane_gradient`] (slices of one length): how
/// many values it wrote.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn plane_gradient_avx2(
    dx: &mut [MaybeUninit<f32>],
    x: &[f32],
    dy: &[f32],
    coefficients: [f32; 4],
    means: [f32; 3],
) -> usize {
    use std::arch::x86_64::*;
    let [scale, shift, r, mean] = coefficients.map(|v| _mm256_set1_ps(v));
    let [gr, mean_g, mean_gx] = means.map(|v| _mm256_set1_ps(v));
    assert!(dx.len() == x.len() && x.len() == dy.len());
    let whole = x.len() / LANES * LANES;
    for i in (0..whole).step_by(LANES) {
        // SAFETY: i + 8 ≤ whole ≤ the slices' lengths; MaybeUninit<f32>
        // has f32's layout.
        unsafe {
            let xv = _mm256_loadu_ps(x.as_ptr().add(i));
            let d = _mm256_loadu_ps(dy.as_ptr().add(i));
            let z = _mm256_add_ps(_mm256_mul_ps(scale, xv), shift);
            let g = _mm256_and_ps(_mm256_cmp_ps::<_CMP_GT_OQ>(z, _mm256_setzero_ps()), d);
            let normalized = _mm256_mul_ps(_mm256_sub_ps(xv, mean), r);
            let t = _mm256_sub_ps(_mm256_sub_ps(g, mean_g), _mm256_mul_ps(normalized, mean_gx));
            _mm256_storeu_ps(dx.as_mut_ptr().add(i).cast(), _mm256_mul_ps(gr, t));
        }
    }
    whole
}

/// Per channel: (mean, biased variance). The squares are taken about a
/// shift (the channel's first value) so that a large mean costs no
/// precision.
fn statistics(x: &[f32], dims: [usize; 3]) -> Vec<(f64, f64)> {
    let m = (dims[0] * dims[2]) as f64;
    (0..dims[1])
        .into_par_iter()
        .map(|channel| {
            let shift = planes(x, dims, channel)
                .next()
                .and_then(|p| p.first())
                .copied()
                .unwrap_or(0.0);
            let (mut sum, mut squares) = (0.0f64, 0.0f64);
            for plane in planes(x, dims, channel) {
                let (s, q) = shifted_sums(plane, shift);
                sum += s;
                squares += q;
            }
            let mean = sum / m;
            (mean + shift as f64, (squares / m - mean * mean).max(0.0))
        })
        .collect()
}

fn flex_statistics(x: &FlexTensor) -> FlexTensor {
    let (b, c, n) = layout(x);
    let stats = statistics(&host_f32(x, "batch_norm_relu"), [b, c, n]);
    let mut out: Vec<f32> = stats.iter().map(|s| s.0 as f32).collect();
    out.extend(stats.iter().map(|s| s.1 as f32));
    FlexTensor::from_data(TensorData::new(out, [2, c]))
}

/// Per channel: (scale γ·r, shift β − γ·r·μ, r, μ) of the normalisation.
fn affine(gamma: &[f32], beta: &[f32], statistics: &[f32], epsilon: f64) -> Vec<[f32; 4]> {
    let c = gamma.len();
    (0..c)
        .map(|k| {
            let (mean, var) = (statistics[k], statistics[c + k]);
            let r = 1.0 / (var as f64 + epsilon).sqrt();
            let scale = gamma[k] as f64 * r;
            [
                scale as f32,
                (beta[k] as f64 - scale * mean as f64) as f32,
                r as f32,
                mean,
            ]
        })
        .collect()
}

fn flex_forward(
    x: &FlexTensor,
    gamma: &FlexTensor,
    beta: &FlexTensor,
    statistics: &FlexTensor,
    epsilon: f64,
) -> FlexTensor {
    let (_, c, n) = layout(x);
    let shape = x.layout().shape().clone();
    let coefficients = affine(
        &host_f32(gamma, "batch_norm_relu"),
        &host_f32(beta, "batch_norm_relu"),
        &host_f32(statistics, "batch_norm_relu"),
        epsilon,
    );
    let x = host_f32(x, "batch_norm_relu");
    let n = n.max(1);
    let y = written(x.len(), n, |first, y| {
        let [scale, shift, _, _] = coefficients[first / n % c];
        normalise_plane(y, &x[first..], scale, shift)
    });
    FlexTensor::from_data(TensorData::new(y, shape))
}

/// `(dx, dγ, dβ)` of the training batch norm + ReLU.
fn backward_values(
    x: &[f32],
    dy: &[f32],
    dims: [usize; 3],
    coefficients: &[[f32; 4]],
    gamma: &[f32],
) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let [_, c, n] = dims;
    let m = (dims[0] * n) as f64;
    // Per channel: Σ g and Σ g·x̂.
    let sums: Vec<(f64, f64)> = (0..c)
        .into_par_iter()
        .map(|k| {
            let [scale, shift, r, mean] = coefficients[k];
            let (mut sg, mut sgx) = (0.0f64, 0.0f64);
            for (x, dy) in planes(x, dims, k).zip(planes(dy, dims, k)) {
                let (a, b) = gradient_sums(x, dy, [scale, shift, r, mean]);
                sg += a;
                sgx += b;
            }
            (sg, sgx)
        })
        .collect();
    let n = n.max(1);
    let dx = written(x.len(), n, |first, dx| {
        let k = first / n % c;
        let [scale, shift, r, mean] = coefficients[k];
        let gr = gamma[k] * r;
        let (mean_g, mean_gx) = ((sums[k].0 / m) as f32, (sums[k].1 / m) as f32);
        plane_gradient(
            dx,
            &x[first..],
            &dy[first..],
            [scale, shift, r, mean],
            [gr, mean_g, mean_gx],
        )
    });
    let dgamma = sums.iter().map(|s| s.1 as f32).collect();
    let dbeta = sums.iter().map(|s| s.0 as f32).collect();
    (dx, dgamma, dbeta)
}

impl FusedNormBackend for Flex {
    fn channel_statistics(x: FlexTensor) -> FlexTensor {
        flex_statistics(&x)
    }

    fn batch_norm_relu(
        x: FlexTensor,
        gamma: FlexTensor,
        beta: FlexTensor,
        statistics: FlexTensor,
        epsilon: f64,
    ) -> FlexTensor {
        flex_forward(&x, &gamma, &beta, &statistics, epsilon)
    }
}

#[derive(Debug)]
struct NoGradient;

impl Backward<Flex, 1> for NoGradient {
    type State = ();

    fn backward(self, _: Ops<(), 1>, _: &mut Gradients, _: &mut Checkpointer) {}
}

#[derive(Debug)]
struct BatchNormReluBackward;

impl Backward<Flex, 3> for BatchNormReluBackward {
    /// x, γ, β, the statistics, ε.
    type State = (FlexTensor, FlexTensor, FlexTensor, FlexTensor, f64);

    fn backward(
        self,
        ops: Ops<Self::State, 3>,
        grads: &mut Gradients,
        _checkpointer: &mut Checkpointer,
    ) {
        let [node_x, node_gamma, node_beta] = ops.parents;
        let dy = grads.consume::<Flex>(&ops.node);
        let (x, gamma, beta, statistics, epsilon) = ops.state;
        let shape = x.layout().shape().clone();
        let (b, c, n) = layout(&x);
        let gamma_values = host_f32(&gamma, "batch_norm_relu");
        let coefficients = affine(
            &gamma_values,
            &host_f32(&beta, "batch_norm_relu"),
            &host_f32(&statistics, "batch_norm_relu"),
            epsilon,
        );
        let (dx, dgamma, dbeta) = backward_values(
            &host_f32(&x, "batch_norm_relu"),
            &host_f32(&dy, "batch_norm_relu"),
            [b, c, n],
            &coefficients,
            &gamma_values,
        );
        if let Some(node) = node_x {
            grads.register::<Flex>(node.id, FlexTensor::from_data(TensorData::new(dx, shape)));
        }
        if let Some(node) = node_gamma {
            grads.register::<Flex>(node.id, FlexTensor::from_data(TensorData::new(dgamma, [c])));
        }
        if let Some(node) = node_beta {
            grads.register::<Flex>(node.id, FlexTensor::from_data(TensorData::new(dbeta, [c])));
        }
    }
}

impl<C: CheckpointStrategy> FusedNormBackend for Autodiff<Flex, C> {
    fn channel_statistics(x: FloatTensor<Self>) -> FloatTensor<Self> {
        match NoGradient
            .prepare::<C>([x.node()])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => prep.finish((), flex_statistics(x.primitive())),
            OpsKind::UnTracked(prep) => prep.finish(flex_statistics(x.primitive())),
        }
    }

    fn batch_norm_relu(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        statistics: FloatTensor<Self>,
        epsilon: f64,
    ) -> FloatTensor<Self> {
        let (xp, gp, bp, sp) = (
            x.primitive().clone(),
            gamma.primitive().clone(),
            beta.primitive().clone(),
            statistics.primitive().clone(),
        );
        let output = flex_forward(&xp, &gp, &bp, &sp, epsilon);
        match BatchNormReluBackward
            .prepare::<C>([x.node(), gamma.node(), beta.node()])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => prep.finish((xp, gp, bp, sp, epsilon), output),
            OpsKind::UnTracked(prep) => prep.finish(output),
        }
    }
}

static FUSED: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(true);

/// Turns the fused operation on or off (on by default): with it off every
/// block is `relu(norm.forward(x))`, for comparisons.
pub fn set_fused_norm(on: bool) {
    FUSED.store(on, std::sync::atomic::Ordering::Relaxed);
}

/// `relu(norm.forward(x))`: in one fused operation on flex (training: the
/// batch's statistics, which also update the running ones as burn's
/// `BatchNorm` does; inference without autodiff: the running statistics),
/// burn's batch norm and ReLU otherwise.
pub fn batch_norm_relu<const D: usize>(norm: &BatchNorm, x: Tensor<D>) -> Tensor<D> {
    let device = x.device();
    let fused = FUSED.load(std::sync::atomic::Ordering::Relaxed)
        && crate::device::fused_host_operations()
        && crate::conv::is_flex(&device)
        && x.dtype() == DType::F32;
    let training = device.is_autodiff() && norm.training.is_enabled();
    if !fused || (device.is_autodiff() && !training) {
        return relu(norm.forward(x));
    }
    let statistics: Tensor<2> = if training {
        let stats = Tensor::from_dispatch(
            <burn::backend::Dispatch as FusedNormBackend>::channel_statistics(
                x.clone().detach().into_dispatch(),
            ),
        );
        let [mean, variance] = [0, 1].map(|row| {
            let c = norm.gamma.dims()[0];
            stats.clone().slice([row..row + 1, 0..c]).reshape([c])
        });
        let m = norm.momentum;
        let running_mean = norm.running_mean.value_sync().to_device(&device);
        let running_var = norm.running_var.value_sync().to_device(&device);
        norm.running_mean.update(
            running_mean
                .mul_scalar(1.0 - m)
                .add(mean.mul_scalar(m))
                .detach(),
        );
        norm.running_var.update(
            running_var
                .mul_scalar(1.0 - m)
                .add(variance.mul_scalar(m))
                .detach(),
        );
        stats
    } else {
        Tensor::stack(vec![norm.running_mean.value(), norm.running_var.value()], 0)
    };
    Tensor::from_dispatch(
        <burn::backend::Dispatch as FusedNormBackend>::batch_norm_relu(
            x.into_dispatch(),
            norm.gamma.val().into_dispatch(),
            norm.beta.val().into_dispatch(),
            statistics.into_dispatch(),
            norm.epsilon,
        ),
    )
}

#[cfg(test)]
mod tests;
