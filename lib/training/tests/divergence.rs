//! A training whose loss or weights stop being finite stops with an error
//! naming the epoch, the step and the value, writes nothing of that epoch,
//! and keeps the last good checkpoint and best weights.

use activetouch_training::run::{
    FitConfig, FitSettings, OpenedRun, RunFolder, RunOptions, fit, non_finite_weights,
};
use burn::module::{Module, Param};
use burn::tensor::{Device, Tensor, TensorData};

#[derive(Module, Debug)]
struct Weights {
    w: Param<Tensor<1>>,
}

fn weights(values: &[f32], device: &Device) -> Weights {
    Weights {
        w: Param::from_tensor(Tensor::from_data(
            TensorData::new(values.to_vec(), [values.len()]),
            device,
        )),
    }
}

/// Trains `w` on L = Σ (w − 1)² with `poison(epoch, step)` multiplying the
/// loss (NaN to break it), 3 epochs of 2 steps, into a fresh run folder,
/// and expects it to fail: the folder (with the temporary directory that
/// holds it) and the error.
fn diverged(
    poison: impl Fn(u64, usize) -> f32,
    validation: impl Fn(u64) -> f64,
) -> (tempfile::TempDir, std::path::PathBuf, String) {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("run");
    let device = Device::flex().autodiff();
    let fields = FitConfig {
        learning_rate: 0.1,
        adam_epsilon: 1e-8,
        epochs: 3,
        batch_size: 1,
        patience: 10,
        device: activetouch_training::device::DeviceKind::Cpu,
        warmup_steps: 0,
        decay: activetouch_training::run::LearningRateDecay::None,
        final_learning_rate_fraction: 0.01,
    };
    let job = RunOptions::new(&dir, false, &|_| {});
    let (folder, resumed) = RunFolder::open(&dir, "x = 1\n", false).unwrap();
    let opened = OpenedRun { folder, resumed };
    let settings = FitSettings::new(fields, "toy", "toy", &job);
    let epoch = std::cell::Cell::new(0);
    let e = fit(
        &opened,
        weights(&[0.5, 2.0], &device),
        &settings,
        |e| {
            epoch.set(e);
            Ok((0..2usize).map(Ok))
        },
        |m: &Weights, &step: &usize, e| {
            let d = m.w.val() - 1.0;
            (d.clone() * d).sum().reshape([1]) * poison(e, step)
        },
        |_| Ok(validation(epoch.get())),
    )
    .map(drop)
    .unwrap_err()
    .to_string();
    (tmp, dir, e)
}

#[test]
fn a_nan_loss_stops_the_training_and_keeps_the_last_good_epoch() {
    let poison = |epoch, step| {
        if epoch == 1 && step == 1 {
            f32::NAN
        } else {
            1.0
        }
    };
    let (_tmp, dir, e) = diverged(poison, |epoch| 1.0 / (epoch + 1) as f64);
    assert!(
        e.contains("the toy diverged at epoch 1, step 1: the training loss is NaN")
            && e.contains("lower the learning rate"),
        "{e}"
    );
    // Epoch 0 is all that was written, and it is finite.
    let metrics = std::fs::read_to_string(dir.join("metrics.jsonl")).unwrap();
    assert_eq!(metrics.lines().count(), 1, "{metrics}");
    assert!(!metrics.contains("null"), "{metrics}");
    let state = std::fs::read_to_string(dir.join("checkpoint/state.json")).unwrap();
    assert!(state.contains("\"epochs_done\": 1"), "{state}");
    assert!(dir.join("best.safetensors").exists());
}

#[test]
fn a_non_finite_validation_loss_stops_the_training() {
    let validation = |epoch| if epoch == 2 { f64::INFINITY } else { 1.0 };
    let (_tmp, dir, e) = diverged(|_, _| 1.0, validation);
    assert!(
        e.contains("diverged at epoch 2, step 2: the validation loss is inf"),
        "{e}"
    );
    let metrics = std::fs::read_to_string(dir.join("metrics.jsonl")).unwrap();
    assert_eq!(metrics.lines().count(), 2, "{metrics}");
}

#[test]
fn non_finite_weights_are_counted() {
    let device = Device::flex();
    assert_eq!(non_finite_weights(&weights(&[1.0, 2.0], &device)), (0, 2));
    assert_eq!(
        non_finite_weights(&weights(&[f32::NAN, 2.0, f32::INFINITY], &device)),
        (2, 3)
    );
}
