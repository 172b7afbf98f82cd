//! The touch CNN against Table 5 and the Chamfer loss against finite
//! differences (training on shards: tests/train_touch.rs).

use activetouch_touch_cnn::model::{PARAMETERS, RUNNING_STATISTICS, TouchCnn};
use activetouch_training::chamfer::chamfer;
use burn::module::Module;
use burn::tensor::{Device, Tensor, TensorData};

#[test]
fn layer_shapes_and_parameter_count_follow_table_5() {
    let device = Device::flex();
    let model = TouchCnn::new(&device);
    let shapes = model.conv_shapes(Tensor::zeros([2, 3, 121, 121], &device));
    let expected: Vec<[usize; 4]> = [
        (8, 61),
        (8, 61),
        (8, 61),
        (8, 61),
        (16, 31),
        (16, 31),
        (16, 31),
        (16, 31),
        (32, 16),
        (32, 16),
        (32, 16),
        (32, 16),
        (64, 8),
        (64, 8),
        (64, 8),
        (64, 8),
        (128, 4),
        (128, 4),
        (128, 4),
        (128, 4),
    ]
    .iter()
    .map(|&(c, s)| [2, c, s, s])
    .collect();
    assert_eq!(shapes, expected);
    let out = model.forward(Tensor::zeros([2, 3, 121, 121], &device));
    assert_eq!(out.dims(), [2, 25, 3]);
    assert_eq!(
        model.num_params(),
        PARAMETERS + RUNNING_STATISTICS,
        "8,911,303 trainable by hand from Table 5, plus 1,984 running statistics"
    );
}

#[test]
fn the_chamfer_gradient_matches_finite_differences() {
    let device = Device::flex().autodiff();
    let a0: Vec<f32> = (0..12)
        .map(|i| ((i * 7 % 11) as f32 - 5.0) * 0.13)
        .collect();
    let b0: Vec<f32> = (0..15)
        .map(|i| ((i * 5 % 13) as f32 - 6.0) * 0.11)
        .collect();
    let loss = |a: &[f32]| -> f64 {
        let plain = Device::flex();
        let a = Tensor::<3>::from_data(TensorData::new(a.to_vec(), [1, 4, 3]), &plain);
        let b = Tensor::<3>::from_data(TensorData::new(b0.clone(), [1, 5, 3]), &plain);
        chamfer(a, b).into_scalar::<f32>() as f64
    };
    let a = Tensor::<3>::from_data(TensorData::new(a0.clone(), [1, 4, 3]), &device).require_grad();
    let b = Tensor::<3>::from_data(TensorData::new(b0.clone(), [1, 5, 3]), &device);
    let grads = chamfer(a.clone(), b).sum().backward();
    let analytic: Vec<f32> = a
        .grad(&grads)
        .unwrap()
        .into_data()
        .try_to_vec::<f32>()
        .unwrap();
    // Hand check of the value: the mean nearest squared distances both ways.
    let value = loss(&a0);
    let nearest = |p: &[f32], set: &[f32]| {
        set.chunks(3)
            .map(|q| (0..3).map(|k| ((p[k] - q[k]) as f64).powi(2)).sum::<f64>())
            .fold(f64::INFINITY, f64::min)
    };
    let direct = a0.chunks(3).map(|p| nearest(p, &b0)).sum::<f64>() / 4.0
        + b0.chunks(3).map(|q| nearest(q, &a0)).sum::<f64>() / 5.0;
    assert!((value - direct).abs() < 1e-5, "{value} vs {direct}");
    let eps = 1e-3f32;
    for i in 0..12 {
        let (mut up, mut down) = (a0.clone(), a0.clone());
        up[i] += eps;
        down[i] -= eps;
        let numeric = (loss(&up) - loss(&down)) / (2.0 * eps as f64);
        assert!(
            (numeric - analytic[i] as f64).abs() < 2e-3 + 0.02 * numeric.abs(),
            "coordinate {i}: finite difference {numeric}, autodiff {}",
            analytic[i]
        );
    }
}
