use super::*;
use burn::module::Module;
use burn::nn::BatchNormConfig;
use burn::tensor::{Device, Distribution};

fn max_abs_diff<const D: usize>(a: Tensor<D>, b: Tensor<D>) -> f32 {
    (a - b).abs().max().into_scalar::<f32>()
}

fn scale<const D: usize>(t: &Tensor<D>) -> f32 {
    t.clone().abs().max().into_scalar::<f32>().max(1.0)
}

/// A batch norm whose scale and shift are not the initial ones (some
/// channels' shift negative, so the ReLU cuts part of them).
fn norm(channels: usize, device: &Device) -> BatchNorm {
    let mut norm = BatchNormConfig::new(channels).init(device);
    let gamma: Vec<f32> = (0..channels).map(|k| 0.5 + 0.25 * k as f32).collect();
    let beta: Vec<f32> = (0..channels).map(|k| 0.3 * k as f32 - 0.4).collect();
    norm.gamma = burn::module::Param::from_tensor(Tensor::from_floats(gamma.as_slice(), device));
    norm.beta = burn::module::Param::from_tensor(Tensor::from_floats(beta.as_slice(), device));
    norm
}

/// Training: the fused block's output, its gradients of x, γ and β and the
/// running statistics it leaves equal burn's batch norm + ReLU.
#[test]
fn the_fused_block_equals_burns_batch_norm_and_relu_in_training() {
    let device = Device::flex().autodiff();
    device.seed(5);
    for dims in [[4, 3, 7, 5], [2, 8, 1, 1], [3, 5, 16, 16]] {
        let (fused_norm, burn_norm) = (norm(dims[1], &device), norm(dims[1], &device));
        let x = Tensor::<4>::random(dims, Distribution::Uniform(-1.0, 3.0), &device).require_grad();
        let weights = Tensor::<4>::random(dims, Distribution::Uniform(-1.0, 1.0), &device);
        let fused = batch_norm_relu(&fused_norm, x.clone());
        let reference = relu(burn_norm.forward(x.clone()));
        let dy = max_abs_diff(fused.clone(), reference.clone());
        assert!(dy <= 2e-6 * scale(&reference), "{dims:?}: values {dy}");
        let g_fused = (fused * weights.clone()).sum().backward();
        let g_burn = (reference * weights).sum().backward();
        let pairs = [(x.grad(&g_fused).unwrap(), x.grad(&g_burn).unwrap(), "x")];
        for (a, b, what) in pairs {
            let d = max_abs_diff(a, b.clone());
            assert!(d <= 1e-5 * scale(&b), "{dims:?}: d{what} {d}");
        }
        for (a, b, what) in [
            (
                fused_norm.gamma.grad(&g_fused),
                burn_norm.gamma.grad(&g_burn),
                "γ",
            ),
            (
                fused_norm.beta.grad(&g_fused),
                burn_norm.beta.grad(&g_burn),
                "β",
            ),
        ] {
            let (a, b) = (a.unwrap(), b.unwrap());
            let d = max_abs_diff(a, b.clone());
            assert!(d <= 1e-5 * scale(&b), "{dims:?}: d{what} {d}");
        }
        for (a, b, what) in [
            (
                fused_norm.running_mean.value(),
                burn_norm.running_mean.value(),
                "mean",
            ),
            (
                fused_norm.running_var.value(),
                burn_norm.running_var.value(),
                "variance",
            ),
        ] {
            let d = max_abs_diff(a, b);
            assert!(d <= 1e-6, "{dims:?}: running {what} {d}");
        }
    }
}

/// Inference (no autodiff): the running statistics, as burn's.
#[test]
fn the_fused_block_equals_burns_in_inference() {
    let device = Device::flex();
    device.seed(6);
    let n = norm(4, &device);
    let n = BatchNorm {
        running_mean: burn::module::RunningState::new(Tensor::from_floats(
            [0.1, -0.2, 0.3, 0.0],
            &device,
        )),
        running_var: burn::module::RunningState::new(Tensor::from_floats(
            [0.5, 1.5, 2.0, 0.7],
            &device,
        )),
        ..n
    };
    let x = Tensor::<4>::random([3, 4, 6, 6], Distribution::Uniform(-2.0, 2.0), &device);
    let fused = batch_norm_relu(&n, x.clone());
    let reference = relu(n.forward(x));
    let d = max_abs_diff(fused, reference.clone());
    assert!(d <= 1e-6 * scale(&reference), "{d}");
}

/// A frozen (evaluation-mode) layer on an autodiff device keeps burn's path:
/// the running statistics, and they are not updated.
#[test]
fn a_layer_in_evaluation_on_an_autodiff_device_uses_its_running_statistics() {
    let device = Device::flex().autodiff();
    device.seed(7);
    let n = norm(3, &device).valid();
    let n: BatchNorm = n.train();
    let n = BatchNorm {
        training: burn::module::Param::from_bool(false),
        ..n
    };
    let x = Tensor::<4>::random([2, 3, 4, 4], Distribution::Uniform(-2.0, 2.0), &device);
    let before = n.running_mean.value();
    let fused = batch_norm_relu(&n, x.clone());
    let reference = relu(n.forward(x));
    assert!(max_abs_diff(fused, reference) == 0.0);
    assert!(max_abs_diff(before, n.running_mean.value()) == 0.0);
}

/// Same bits whatever the thread count.
#[test]
fn the_fused_block_does_not_depend_on_the_thread_count() {
    let run = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| {
                let device = Device::flex().autodiff();
                device.seed(8);
                let n = norm(6, &device);
                let x =
                    Tensor::<4>::random([5, 6, 9, 9], Distribution::Uniform(-1.0, 2.0), &device)
                        .require_grad();
                let y = batch_norm_relu(&n, x.clone());
                let g = (y.clone() * y.clone()).sum().backward();
                (y.detach(), x.grad(&g).unwrap())
            })
    };
    let (y1, g1) = run(1);
    let (y3, g3) = run(3);
    crate::testing::assert_same_bits(y1.inner(), y3.inner());
    crate::testing::assert_same_bits(g1, g3);
}
