//! Training with the fused host operations of the CPU backend (batch norm +
//! ReLU, the graph aggregation, the positional code, the bilinear sampling
//! of the image features, Adam's update) follows training with
//! burn's tensor operations: the same models from the same seeds, the same
//! batches, a few Adam steps each, losses within 1e-5 relative at every
//! step for the touch CNN and T_G. The loss is smooth (mean squared
//! outputs), so that what is compared is the operations, not a Chamfer
//! distance's nearest neighbours switching under a last-bit difference.
//!
//! V&T_G is compared on its first step only: its gradients pass through
//! the bilinear sampling of the image features at the deformed vertices,
//! whose derivative in the positions jumps at pixel borders, and through
//! millions of ReLU kinks at 256 × 256; a last-bit difference there moves
//! the gradients of the first image CNN and the first GCN by about 1e-2
//! relative, even with the fused positional code alone (bit-identical
//! forward, backward sums in another order), while each operation agrees
//! with burn's to about 1e-7 (its unit tests; the batch norm against an
//! f64 reference too).
//!
//! One test in its own binary: the switches are process-wide.

use activetouch_recon::layers::GcnShape;
use activetouch_recon::locality::ReconArchitecture;
use activetouch_recon::model::{ReconModel, Setting, setting_graph};
use activetouch_recon::testing::{set_fused_operations, synthetic_input};
use activetouch_touch_cnn::model::TouchCnn;
use activetouch_training::burn;
use activetouch_training::device::seeded;
use burn::optim::GradientsParams;
use burn::tensor::{Device, Distribution, Tensor};

const STEPS: usize = 4;
const TOLERANCE: f64 = 1e-5;

/// The losses of `STEPS` Adam steps of a fresh touch CNN on fixed batches.
fn touch_losses(fused: bool) -> Vec<f64> {
    set_fused_operations(fused);
    let device = Device::flex().autodiff();
    let mut model = seeded(&device, 3, || TouchCnn::new(&device));
    let mut optimizer = activetouch_training::run::adam(1e-8);
    device.seed(4);
    let batches: Vec<Tensor<4>> = (0..STEPS)
        .map(|_| Tensor::random([4, 3, 121, 121], Distribution::Uniform(0.0, 1.0), &device))
        .collect();
    let mut losses = Vec::new();
    for images in batches {
        let loss = model.forward(images).powf_scalar(2.0).mean();
        losses.push(loss.clone().into_scalar::<f32>() as f64);
        let grads = GradientsParams::from_grads(loss.backward(), &model);
        model = optimizer.step(1e-3, model, grads);
    }
    losses
}

/// The losses of `STEPS` Adam steps of a fresh reconstruction model in
/// `setting` (the touch locality with its planes, as the mid presets).
fn recon_losses(setting: Setting, fused: bool, steps: usize) -> Vec<f64> {
    set_fused_operations(fused);
    let device = Device::flex().autodiff();
    let gcn = GcnShape {
        layers: 3,
        hidden: 16,
        shared: 0.33,
    };
    let architecture = ReconArchitecture {
        touch_locality_m: 0.05,
        touch_planes: true,
        touch_edges: activetouch_recon::locality::TouchEdges::HiddenLayers,
        ..ReconArchitecture::default()
    };
    let mut model = seeded(&device, 5, || {
        ReconModel::with(setting, gcn, architecture, &device)
    });
    let graph = setting_graph(setting);
    let batch = 2;
    let k = graph.slots;
    device.seed(6);
    let mut filled = vec![vec![false; k]; batch];
    for (b, f) in filled.iter_mut().enumerate() {
        f.iter_mut().take(4 + 4 * b).for_each(|s| *s = true);
    }
    let input = synthetic_input(&graph, setting, filled, &device);
    let mut optimizer = activetouch_training::run::adam(1e-8);
    let mut losses = Vec::new();
    for _ in 0..steps {
        let loss = model.forward(&graph, &input).powf_scalar(2.0).mean();
        losses.push(loss.clone().into_scalar::<f32>() as f64);
        let grads = GradientsParams::from_grads(loss.backward(), &model);
        model = optimizer.step(1e-3, model, grads);
    }
    losses
}

fn assert_close(what: &str, fused: &[f64], tensors: &[f64]) {
    for (step, (a, b)) in fused.iter().zip(tensors).enumerate() {
        let relative = (a - b).abs() / b.abs().max(f64::MIN_POSITIVE);
        assert!(
            relative <= TOLERANCE,
            "{what}, step {step}: loss {a:e} fused, {b:e} with tensor operations ({relative:.1e} relative)"
        );
    }
    // The steps moved the model: the comparison is of training.
    if fused.len() > 1 {
        assert!(
            fused[0] != fused[fused.len() - 1],
            "{what}: the loss never moved"
        );
    }
}

#[test]
fn training_with_the_fused_operations_follows_burns_tensor_operations() {
    assert_close("touch CNN", &touch_losses(true), &touch_losses(false));
    assert_close(
        "reconstruction t_g",
        &recon_losses(Setting::TG, true, STEPS),
        &recon_losses(Setting::TG, false, STEPS),
    );
    assert_close(
        "reconstruction vt_g",
        &recon_losses(Setting::VtG, true, 1),
        &recon_losses(Setting::VtG, false, 1),
    );
    set_fused_operations(true);
}
