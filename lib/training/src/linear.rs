//! Fully connected layers (burn's `Linear`) with a fast CPU path: on
//! burn's flex backend with gradients, one operation of our own with its
//! own backward pass (a burn backend extension); anywhere else, burn's
//! `Linear::forward`.
//!
//! Why: burn 0.22's flex creates every matrix product's output as a zeroed
//! byte buffer copied into an aligned one (`FlexTensor::empty`), adds the
//! bias as a broadcast tensor operation, and, for inputs with a batch
//! dimension (`[B, N, in]`, the reconstruction model's graph layers),
//! multiplies batch by batch and sums the weight gradient over the batch
//! afterwards. Here, with `x` flattened to `rows × in` and `W [in, out]`
//! (burn's layout):
//!
//! - forward `y = x·W + b`: one `gemm` product written straight into the
//!   output, then the bias;
//! - backward `dx = dy·Wᵀ`, `dW = xᵀ·dy` (one product over every row),
//!   `db = Σ_rows dy` (f64 sums in row order).
//!
//! `gemm` splits its work over the output, never a sum, so results do not
//! depend on the thread count. The forward pass is burn's computation (the
//! same `gemm` product, then the bias; within 1e-6 of burn's in the test);
//! the gradients differ from burn's in the order of their sums (within
//! 1e-5, relative).

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, Flex, backend_extension};
use burn::nn::Linear;
use burn::tensor::{Tensor, TensorData};

use crate::conv::Operand::{self, Rows, Transposed};
use crate::conv::flex_tensor;
use crate::device::host_f32;

#[backend_extension(Flex, Autodiff)]
pub trait FastLinearBackend: burn::backend::Backend {
    /// `x [.., in]`, `weight [in, out]`, `bias [out]` → `[.., out]`.
    fn fast_linear(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
    ) -> FloatTensor<Self>;
}

/// Products of at least this many multiply-adds use every thread.
const PARALLEL_WORK: usize = 1 << 18;

/// `lhs [m, k] · rhs [k, n]` → a new row-major `[m, n]` (every thread for
/// a large product).
fn product(mnk: [usize; 3], lhs: Operand, rhs: Operand) -> Vec<f32> {
    let parallelism = if mnk.iter().product::<usize>() >= PARALLEL_WORK {
        gemm::Parallelism::Rayon(rayon::current_num_threads())
    } else {
        gemm::Parallelism::None
    };
    crate::conv::product(mnk, lhs, rhs, parallelism)
}

/// (rows, in, out) of `x [.., in]` and `weight [in, out]`, and the
/// output's shape.
fn dims(x: &FlexTensor, weight: &FlexTensor) -> ([usize; 3], Vec<usize>) {
    let xs = x.layout().shape().clone();
    let ws = weight.layout().shape().clone();
    assert_eq!(ws.num_dims(), 2, "fast_linear: weight must be [in, out]");
    let d = xs.num_dims();
    assert!(d >= 1, "fast_linear: x must be [.., in]");
    assert_eq!(
        xs[d - 1],
        ws[0],
        "fast_linear: x's last dimension differs from the weight's input"
    );
    let mut out: Vec<usize> = (0..d).map(|i| xs[i]).collect();
    out[d - 1] = ws[1];
    ([xs.num_elements() / ws[0].max(1), ws[0], ws[1]], out)
}

/// `y = x·W + b` on host values.
pub fn forward_values([rows, i, o]: [usize; 3], x: &[f32], w: &[f32], b: &[f32]) -> Vec<f32> {
    let mut y = product([rows, o, i], Rows(x), Rows(w));
    for row in y.chunks_exact_mut(o.max(1)) {
        for (v, &b) in row.iter_mut().zip(b) {
            *v += b;
        }
    }
    y
}

/// `(dx, dW, db)` of [`forward_values`] given `dy [rows, out]` (`dx`
/// empty unless `input_gradient`).
pub fn backward_values(
    [rows, i, o]: [usize; 3],
    x: &[f32],
    w: &[f32],
    dy: &[f32],
    input_gradient: bool,
) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let dx = if input_gradient {
        product([rows, i, o], Rows(dy), Transposed(w))
    } else {
        Vec::new()
    };
    let dw = product([i, o, rows], Transposed(x), Rows(dy));
    let mut sums = vec![0.0f64; o];
    for row in dy.chunks_exact(o.max(1)) {
        for (s, &v) in sums.iter_mut().zip(row) {
            *s += v as f64;
        }
    }
    (dx, dw, sums.into_iter().map(|s| s as f32).collect())
}

fn flex_forward(x: &FlexTensor, weight: &FlexTensor, bias: &FlexTensor) -> FlexTensor {
    let (sizes, shape) = dims(x, weight);
    let y = forward_values(
        sizes,
        &host_f32(x, "fast_linear"),
        &host_f32(weight, "fast_linear"),
        &host_f32(bias, "fast_linear"),
    );
    flex_tensor(y, shape)
}

impl FastLinearBackend for Flex {
    fn fast_linear(x: FlexTensor, weight: FlexTensor, bias: FlexTensor) -> FlexTensor {
        flex_forward(&x, &weight, &bias)
    }
}

#[derive(Debug)]
struct FastLinearBackward;

impl Backward<Flex, 3> for FastLinearBackward {
    /// The input and the weight.
    type State = (FlexTensor, FlexTensor);

    fn backward(
        self,
        ops: Ops<Self::State, 3>,
        grads: &mut Gradients,
        _checkpointer: &mut Checkpointer,
    ) {
        let [node_x, node_w, node_b] = ops.parents;
        let dy = grads.consume::<Flex>(&ops.node);
        let (x, weight) = ops.state;
        let (sizes, _) = dims(&x, &weight);
        let (dx, dw, db) = backward_values(
            sizes,
            &host_f32(&x, "fast_linear"),
            &host_f32(&weight, "fast_linear"),
            &host_f32(&dy, "fast_linear"),
            node_x.is_some(),
        );
        if let Some(node) = node_x {
            let shape = x.layout().shape().clone();
            grads.register::<Flex>(node.id, FlexTensor::from_data(TensorData::new(dx, shape)));
        }
        if let Some(node) = node_w {
            grads.register::<Flex>(node.id, flex_tensor(dw, vec![sizes[1], sizes[2]]));
        }
        if let Some(node) = node_b {
            grads.register::<Flex>(node.id, flex_tensor(db, vec![sizes[2]]));
        }
    }
}

impl<C: CheckpointStrategy> FastLinearBackend for Autodiff<Flex, C> {
    fn fast_linear(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        match FastLinearBackward
            .prepare::<C>([x.node(), weight.node(), bias.node()])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => {
                TRACKED_CALLS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                let (xp, wp) = (x.primitive().clone(), weight.primitive().clone());
                let output = flex_forward(&xp, &wp, bias.primitive());
                prep.finish((xp, wp), output)
            }
            OpsKind::UnTracked(prep) => prep.finish(flex_forward(
                x.primitive(),
                weight.primitive(),
                bias.primitive(),
            )),
        }
    }
}

static TRACKED_CALLS: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);

/// How many layers the fast path ran with gradients in this process (for
/// tests: that a comparison exercised it).
pub fn tracked_calls() -> usize {
    TRACKED_CALLS.load(std::sync::atomic::Ordering::Relaxed)
}

static FAST_PATH: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(true);

/// Turns the fast path on or off (on by default): off, every layer is
/// burn's `Linear::forward`, for comparisons.
pub fn set_fast_path(on: bool) {
    FAST_PATH.store(on, std::sync::atomic::Ordering::Relaxed);
}

/// `layer`'s forward pass on `x [.., in]`: the fast path in training on
/// the CPU (flex with gradients, a layer with a bias, f32), burn's
/// `Linear::forward` otherwise.
pub fn linear<const D: usize>(layer: &Linear, x: Tensor<D>) -> Tensor<D> {
    let device = x.device();
    let fast = FAST_PATH.load(std::sync::atomic::Ordering::Relaxed)
        && crate::device::fused_host_operations()
        && crate::conv::is_flex(&device)
        && device.is_autodiff()
        && x.dtype() == burn::tensor::DType::F32;
    match (&layer.bias, fast) {
        (Some(bias), true) => {
            Tensor::from_dispatch(<burn::backend::Dispatch as FastLinearBackend>::fast_linear(
                x.into_dispatch(),
                layer.weight.val().into_dispatch(),
                bias.val().into_dispatch(),
            ))
        }
        _ => layer.forward(x),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::LinearConfig;
    use burn::tensor::{Device, Distribution};

    fn max_abs(a: Tensor<1>, b: Tensor<1>) -> f32 {
        (a - b).abs().max().into_scalar::<f32>()
    }

    /// The fast layer against burn's: output and the gradients of the
    /// input, the weight and the bias, for a 2D and a 3D input (the touch
    /// CNN's and the graph layers' shapes, smaller), with a large product
    /// (gemm's threads) and a small one.
    #[test]
    fn fast_linear_matches_burn() {
        let device = Device::flex().autodiff();
        device.seed(11);
        for (dims, i, o) in [
            (vec![32usize], 300usize, 200usize),
            (vec![4, 97], 35, 64),
            (vec![5], 7, 3),
        ] {
            let layer = LinearConfig::new(i, o).init(&device);
            let mut shape = dims.clone();
            shape.push(i);
            let n: usize = shape.iter().product();
            let x = Tensor::<1>::random([n], Distribution::Uniform(-1.0, 1.0), &device);
            let run = |fast: bool| {
                let x = x.clone().detach().require_grad();
                let y = if dims.len() == 1 {
                    let x2: Tensor<2> = x.clone().reshape([dims[0], i]);
                    let y = if fast {
                        linear(&layer, x2)
                    } else {
                        layer.forward(x2)
                    };
                    y.reshape([dims[0] * o])
                } else {
                    let x3: Tensor<3> = x.clone().reshape([dims[0], dims[1], i]);
                    let y = if fast {
                        linear(&layer, x3)
                    } else {
                        layer.forward(x3)
                    };
                    y.reshape([dims[0] * dims[1] * o])
                };
                let weights: Vec<f32> = (0..y.dims()[0]).map(|k| ((k % 13) as f32) - 6.0).collect();
                let loss =
                    (y.clone() * Tensor::<1>::from_floats(weights.as_slice(), &device)).sum();
                let grads = loss.backward();
                (
                    y.detach(),
                    x.grad(&grads).unwrap(),
                    layer.weight.val().grad(&grads).unwrap().reshape([i * o]),
                    layer.bias.as_ref().unwrap().val().grad(&grads).unwrap(),
                )
            };
            let calls = tracked_calls();
            let (y, dx, dw, db) = run(true);
            assert!(tracked_calls() > calls, "{dims:?}: the fast path ran");
            let (y0, dx0, dw0, db0) = run(false);
            let inner = |t: Tensor<1>| Tensor::<1>::from_data(t.into_data(), &Device::flex());
            let scale = |t: &Tensor<1>| inner(t.clone()).abs().max().into_scalar::<f32>().max(1.0);
            assert!(
                max_abs(inner(y.clone()), inner(y0)) <= 1e-6 * scale(&y),
                "{dims:?}: y"
            );
            assert!(
                max_abs(inner(dx.clone()), inner(dx0)) <= 1e-5 * scale(&dx),
                "{dims:?}: dx"
            );
            assert!(
                max_abs(inner(dw.clone()), inner(dw0)) <= 1e-5 * scale(&dw),
                "{dims:?}: dW"
            );
            assert!(
                max_abs(inner(db.clone()), inner(db0)) <= 1e-5 * scale(&db),
                "{dims:?}: db"
            );
        }
    }

    /// The products split over threads give the digits of one thread.
    #[test]
    fn products_do_not_depend_on_the_thread_count() {
        let x: Vec<f32> = (0..64 * 300usize)
            .map(|k| ((k * 7919) % 1000) as f32 / 500.0 - 1.0)
            .collect();
        let w: Vec<f32> = (0..300 * 500usize)
            .map(|k| ((k * 104729) % 999) as f32 / 999.0 - 0.5)
            .collect();
        let b: Vec<f32> = (0..500).map(|k| k as f32 * 1e-3).collect();
        let dy: Vec<f32> = (0..64 * 500usize)
            .map(|k| ((k * 31) % 17) as f32 - 8.0)
            .collect();
        let run = || {
            let y = forward_values([64, 300, 500], &x, &w, &b);
            let (dx, dw, db) = backward_values([64, 300, 500], &x, &w, &dy, true);
            [y, dx, dw, db]
        };
        let one = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap()
            .install(run);
        let three = rayon::ThreadPoolBuilder::new()
            .num_threads(3)
            .build()
            .unwrap()
            .install(run);
        for (a, b) in one.iter().zip(&three) {
            assert!(a.iter().zip(b).all(|(p, q)| p.to_bits() == q.to_bits()));
        }
    }
}
