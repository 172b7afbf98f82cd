//! The touch CNN against Table 5, the Chamfer loss against finite
//! differences, and train-touch on generated shards: the loss falls, a
//! resumed run equals an uninterrupted one, bad checkpoints are refused.

use std::path::Path;

use activetouch_dataset::recipe::load_recipe;
use activetouch_dataset::stages::generate::{GenerateOptions, ShardSelection, generate};
use activetouch_learning::chamfer::chamfer;
use activetouch_learning::touch_cnn::{PARAMETERS, RUNNING_STATISTICS, TouchCnn};
use activetouch_learning::touch_train::{TouchConfig, load_weights, train_until};
use activetouch_shards::Stage;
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

fn tiny_dataset(dir: &Path) -> std::path::PathBuf {
    let recipe = dir.join("tiny.toml");
    std::fs::write(
        &recipe,
        "name = \"tiny\"\nseed = 4\n[objects]\ncount = 3\nground_truth_points = 300\n[shards]\nobjects_per_shard = 3\n[splits]\nreconstruction_train = 2\nautoencoder_train = 0\npolicy_train = 0\nvalidation = 1\ntest = 0\n",
    )
    .unwrap();
    let out = dir.join("ds");
    generate(
        &load_recipe(&recipe).unwrap(),
        &GenerateOptions {
            out: out.clone(),
            stages: Stage::ALL.to_vec(),
            selection: ShardSelection::All,
            allow_gpu: true,
            progress: false,
        },
    )
    .unwrap();
    out
}

fn metrics(run: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(run.join("metrics.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

#[test]
fn training_lowers_the_loss_and_a_resumed_run_equals_an_uninterrupted_one() {
    let tmp = tempfile::tempdir().unwrap();
    let config = TouchConfig {
        dataset: tiny_dataset(tmp.path()),
        learning_rate: 1e-3,
        epochs: 3,
        batch_size: 8,
        patience: 3,
        chart_points: 200,
        ground_truth_points: 200,
        max_train_touches: 16,
        max_validation_touches: 8,
        seed: 1,
        ..Default::default()
    };
    let quiet = |_: &str| {};
    let whole = tmp.path().join("whole");
    let report = train_until(&config, &whole, false, &quiet, None).unwrap();
    assert_eq!(report.epochs_done, 3);
    let m = metrics(&whole);
    let first = m[0]["validation_loss"].as_f64().unwrap();
    let last = m[2]["validation_loss"].as_f64().unwrap();
    assert!(last < first, "validation loss {first} → {last}");
    for f in [
        "config.toml",
        "metrics.jsonl",
        "curves.png",
        "best.safetensors",
        "checkpoint/model.bpk",
        "report.json",
    ] {
        assert!(whole.join(f).exists(), "{f}");
    }

    // Stopped after epoch 1 (as a kill after its checkpoint), then resumed.
    let resumed = tmp.path().join("resumed");
    train_until(&config, &resumed, false, &quiet, Some(1)).unwrap();
    let refused = train_until(&config, &resumed, false, &quiet, None)
        .unwrap_err()
        .to_string();
    assert!(refused.contains("--resume"), "{refused}");
    train_until(&config, &resumed, true, &quiet, None).unwrap();
    let strip = |m: Vec<serde_json::Value>| -> Vec<(f64, f64)> {
        m.iter()
            .map(|e| {
                (
                    e["train_loss"].as_f64().unwrap(),
                    e["validation_loss"].as_f64().unwrap(),
                )
            })
            .collect()
    };
    assert_eq!(strip(metrics(&resumed)), strip(metrics(&whole)));
    // The best weights are the same: equal outputs on the same input.
    let device = Device::flex();
    let input: Tensor<4> = Tensor::from_data(
        TensorData::new(
            (0..3 * 121 * 121)
                .map(|i| (i % 97) as f32 / 97.0)
                .collect::<Vec<_>>(),
            [1, 3, 121, 121],
        ),
        &device,
    );
    let out = |run: &Path| -> Vec<f32> {
        load_weights(TouchCnn::new(&device), &run.join("best.safetensors"))
            .unwrap()
            .forward(input.clone())
            .into_data()
            .try_to_vec::<f32>()
            .unwrap()
    };
    assert_eq!(out(&resumed), out(&whole));

    // A checkpoint of another shape is refused, naming the file.
    let other = tmp.path().join("other.safetensors");
    let linear = burn::nn::LinearConfig::new(3, 4).init(&device);
    {
        use burn::store::{ModuleSnapshot, SafetensorsStore};
        let mut store = SafetensorsStore::from_file(&other);
        linear.save_into(&mut store).unwrap();
    }
    let e = load_weights(TouchCnn::new(&device), &other)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("other.safetensors") && e.contains("not a touch CNN checkpoint"),
        "{e}"
    );
    let e = load_weights(TouchCnn::new(&device), &tmp.path().join("none.safetensors"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("no such checkpoint"), "{e}");
}
