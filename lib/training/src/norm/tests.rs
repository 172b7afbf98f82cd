use super::*;
use burn::nn::BatchNormConfig;
use burn::tensor::{Device, Distribution, TensorData};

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
    let n = BatchNorm {
        training: burn::module::Param::from_bool(false),
        ..norm(3, &device)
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

/// The batch norm + ReLU of `x [B, C, n]` and its input gradient for `dy`,
/// in f64 on the host: the reference.
fn reference_f64(
    x: &[f32],
    dy: &[f32],
    [b, c, n]: [usize; 3],
    gamma: &[f32],
    beta: &[f32],
) -> Vec<f64> {
    let m = (b * n) as f64;
    let mut dx = vec![0.0f64; x.len()];
    for k in 0..c {
        let at = |i: usize, j: usize| (i * c + k) * n + j;
        let idx: Vec<usize> = (0..b).flat_map(|i| (0..n).map(move |j| at(i, j))).collect();
        let mean = idx.iter().map(|&i| x[i] as f64).sum::<f64>() / m;
        let var = idx
            .iter()
            .map(|&i| (x[i] as f64 - mean).powi(2))
            .sum::<f64>()
            / m;
        let r = 1.0 / (var + 1e-5).sqrt();
        let (g0, b0) = (gamma[k] as f64, beta[k] as f64);
        let xh = |i: usize| (x[i] as f64 - mean) * r;
        let g = |i: usize| {
            if g0 * xh(i) + b0 > 0.0 {
                dy[i] as f64
            } else {
                0.0
            }
        };
        let sg = idx.iter().map(|&i| g(i)).sum::<f64>() / m;
        let sgx = idx.iter().map(|&i| g(i) * xh(i)).sum::<f64>() / m;
        for &i in &idx {
            dx[i] = g0 * r * (g(i) - sg - xh(i) * sgx);
        }
    }
    dx
}

/// A gradient like the image pooling's (large values at a few pixels of a
/// large map, zero elsewhere): the fused block's input gradient against
/// an f64 reference, and burn's for comparison; the fused one is at least
/// as close.
#[test]
fn a_sparse_gradient_over_a_large_map_against_an_f64_reference() {
    let device = Device::flex().autodiff();
    device.seed(9);
    let dims = [2, 6, 256, 256];
    let (b, c, n) = (dims[0], dims[1], dims[2] * dims[3]);
    let (fused_norm, burn_norm) = (norm(c, &device), norm(c, &device));
    let x = Tensor::<4>::random(dims, Distribution::Uniform(-1.0, 3.0), &device).require_grad();
    let mut weights = vec![0.0f32; b * c * n];
    for i in (0..weights.len()).step_by(97) {
        weights[i] = 40.0 * (((i / 97) % 7) as f32 - 3.0);
    }
    let w = Tensor::<4>::from_data(TensorData::new(weights.clone(), dims), &device);
    let g_fused = (batch_norm_relu(&fused_norm, x.clone()) * w.clone())
        .sum()
        .backward();
    let g_burn = (relu(burn_norm.forward(x.clone())) * w).sum().backward();
    let values = |t: Tensor<4>| t.into_data().try_to_vec::<f32>().unwrap();
    let xs = values(x.clone().detach());
    let host =
        |p: &burn::module::Param<Tensor<1>>| p.val().into_data().try_to_vec::<f32>().unwrap();
    let (gamma, beta) = (host(&fused_norm.gamma), host(&fused_norm.beta));
    let truth = reference_f64(&xs, &weights, [b, c, n], &gamma, &beta);
    let scale = truth.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let error = |g: Vec<f32>| {
        g.iter()
            .zip(&truth)
            .fold(0.0f64, |m, (&a, &t)| m.max((a as f64 - t).abs()))
            / scale
    };
    let fused = error(values(x.grad(&g_fused).unwrap()));
    let burn = error(values(x.grad(&g_burn).unwrap()));
    eprintln!("dx error relative to the f64 reference: fused {fused:.1e}, burn {burn:.1e}");
    assert!(
        fused <= 1e-5 && fused <= burn.max(1e-6),
        "fused {fused:e}, burn {burn:e}"
    );
}

/// The batch norm's backward loops in AVX2 registers give the portable
/// loops' digits: the sums of `g` and `g·x̂` (lanes, tails, flushes) and
/// the input gradient, with ReLU-masked values, a NaN and a zero input;
/// the statistics' shifted sums.
#[test]
fn vector_and_portable_backward_loops_agree_to_the_bit() {
    let n = 2 * FLUSH + 13;
    let x: Vec<f32> = (0..n)
        .map(|i| match i {
            5 => f32::NAN,
            9 => 0.0,
            _ => ((i as f32) * 0.731).sin() * 2.0,
        })
        .collect();
    let dy: Vec<f32> = (0..n).map(|i| ((i as f32) * 0.377).cos()).collect();
    let coefficients = [1.3f32, -0.2, 0.8, 0.1];
    let [scale, shift, r, mean] = coefficients;
    let portable = lane_sums(&x, &dy, |x, d| {
        let g = if scale * x + shift > 0.0 { d } else { 0.0 };
        (g, g * ((x - mean) * r))
    });
    let ours = gradient_sums(&x, &dy, coefficients);
    let statistics = lane_sums(&dy, &dy, |v, _| {
        let v = v - 0.3;
        (v, v * v)
    });
    let vector = shifted_sums(&dy, 0.3);
    assert_eq!(vector.0.to_bits(), statistics.0.to_bits());
    assert_eq!(vector.1.to_bits(), statistics.1.to_bits());
    assert_eq!(ours.0.to_bits(), portable.0.to_bits());
    assert_eq!(ours.1.to_bits(), portable.1.to_bits());
    let means = [0.7f32, 0.05, -0.3];
    let mut dx = vec![std::mem::MaybeUninit::new(0.0f32); n];
    plane_gradient(&mut dx, &x, &dy, coefficients, means);
    for (i, (dx, (&x, &d))) in dx.iter().zip(x.iter().zip(&dy)).enumerate() {
        let g = if scale * x + shift > 0.0 { d } else { 0.0 };
        let want = means[0] * (g - means[1] - ((x - mean) * r) * means[2]);
        // SAFETY: every value was written.
        let got = unsafe { dx.assume_init() };
        assert_eq!(got.to_bits(), want.to_bits(), "value {i}");
    }
}
