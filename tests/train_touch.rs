//! train-touch on generated shards: the loss falls, a resumed run equals an
//! uninterrupted one, bad checkpoints are refused; then the touch-charts
//! stage adds the predicted chart of every touch to the dataset, and the
//! reconstruction model trains on them.

#[path = "support/cli.rs"]
mod cli;
use cli::*;

use std::path::Path;

use activetouch_dataset::recipe::load_recipe;
use activetouch_dataset::stages::generate::{GenerateOptions, generate};
use activetouch_labels::oracle::{best_action, greedy_curve, greedy_table, greedy_table_with};
use activetouch_recon::data::load_objects;
use activetouch_recon::layers::GcnShape;
use activetouch_recon::locality::ReconArchitecture;
use activetouch_recon::model::{ReconModel, Setting, setting_graph};
use activetouch_recon::train::{
    Predictor, ReconConfig, evaluate, load_run, mesh_chamfer, object_chamfer_seed,
    train as recon_train,
};
use activetouch_shards::Stage;
use activetouch_touch_cnn::model::TouchCnn;
use activetouch_touch_cnn::train::{TouchConfig, load_weights, train};
use activetouch_training::burn::tensor::{Device, Tensor, TensorData};
use activetouch_training::run::{FitConfig, RunOptions};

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
        &GenerateOptions::everything(out.clone()),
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
        fit: FitConfig {
            learning_rate: 1e-3,
            epochs: 3,
            batch_size: 8,
            patience: 3,
            ..TouchConfig::default().fit
        },
        chart_points: 200,
        ground_truth_points: 200,
        max_train_touches: 16,
        max_validation_touches: 8,
        seed: 1,
        ..Default::default()
    };
    let quiet = |_: &str| {};
    let whole = tmp.path().join("whole");
    let report = train(&config, &RunOptions::new(&whole, false, &quiet)).unwrap();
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
    train(
        &config,
        &RunOptions::new(&resumed, false, &quiet).stopping_after(1),
    )
    .unwrap();
    let logged_before = std::fs::read_to_string(resumed.join("metrics.jsonl")).unwrap();
    let refused = train(&config, &RunOptions::new(&resumed, false, &quiet))
        .unwrap_err()
        .to_string();
    assert!(refused.contains("--resume"), "{refused}");
    train(&config, &RunOptions::new(&resumed, true, &quiet)).unwrap();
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
    // The resumed run kept the lines it had, byte for byte, and its best
    // weights are the uninterrupted run's, byte for byte.
    let logged_after = std::fs::read_to_string(resumed.join("metrics.jsonl")).unwrap();
    assert!(logged_after.starts_with(&logged_before));
    assert_eq!(
        std::fs::read(resumed.join("best.safetensors")).unwrap(),
        std::fs::read(whole.join("best.safetensors")).unwrap()
    );
    // The run folder names its dataset relative to itself.
    let stored = std::fs::read_to_string(whole.join("config.toml")).unwrap();
    assert!(stored.contains("dataset = \"../ds\""), "{stored}");

    // A checkpoint whose state was edited is refused on --resume, naming
    // the file, and nothing is trained on it.
    let edited = tmp.path().join("edited");
    train(
        &config,
        &RunOptions::new(&edited, false, &quiet).stopping_after(0),
    )
    .unwrap();
    let state_path = edited.join("checkpoint/state.json");
    let state = std::fs::read_to_string(&state_path).unwrap();
    std::fs::write(
        &state_path,
        state.replace("\"epochs_done\": 1", "\"epochs_done\": 99"),
    )
    .unwrap();
    let e = format!(
        "{:#}",
        train(&config, &RunOptions::new(&edited, true, &quiet)).unwrap_err()
    );
    assert!(e.contains("state.json") && e.contains("digest"), "{e}");
    // Weights swapped for another run's are refused too.
    std::fs::write(&state_path, &state).unwrap();
    std::fs::copy(
        resumed.join("checkpoint/model.bpk"),
        edited.join("checkpoint/model.bpk"),
    )
    .unwrap();
    let e = format!(
        "{:#}",
        train(&config, &RunOptions::new(&edited, true, &quiet)).unwrap_err()
    );
    assert!(e.contains("model.bpk") && e.contains("SHA-256"), "{e}");
    assert_eq!(
        metrics(&edited).len(),
        1,
        "nothing trained on a refused checkpoint"
    );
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
    let linear = activetouch_training::burn::nn::LinearConfig::new(3, 4).init(&device);
    {
        use activetouch_training::burn::store::{ModuleSnapshot, SafetensorsStore};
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

    // The touch-charts stage: a chart for every touch, in the object frame,
    // next to its touch's local points; a rerun keeps the shard.
    gen_stage("touch-charts", &config.dataset, "--touch-model", &whole);
    let dataset = activetouch_shards::Dataset::open(&config.dataset).unwrap();
    assert!(dataset.manifest().stages.contains_key("touch_charts"));
    let entry = &dataset.manifest().stages["touch_charts"][0];
    // The model is named by its weights' bytes, not their path (a copied
    // run folder makes the same charts).
    let (sha, _) =
        activetouch_shards::manifest::file_sha256(&whole.join("best.safetensors")).unwrap();
    assert_eq!(
        entry.model.as_deref().unwrap(),
        format!("touch CNN sha256 {sha}")
    );
    assert_eq!(entry.messages["/touch_charts"], 150);
    let shard = dataset.shard(Stage::TouchCharts, 0).unwrap();
    let mut checked = 0;
    for object in 0..3u64 {
        for action in 0..50 {
            let c: activetouch_shards::schema::TouchCharts = shard
                .decode(
                    "/touch_charts",
                    activetouch_shards::layout::action_time_ns(object, action),
                )
                .unwrap();
            for chart in &c.charts {
                let t = dataset
                    .touch(object, action, chart.finger as usize)
                    .unwrap();
                if chart.outcome() == activetouch_shards::schema::Outcome::Touch {
                    assert_eq!(chart.vertices.len(), 75);
                    // The chart's centre lies within a few centimetres of its touch.
                    let centre = &chart.vertices[36..39];
                    let near = t
                        .local_points
                        .iter()
                        .map(|p| {
                            (0..3)
                                .map(|k| (p[k] - centre[k]).powi(2))
                                .sum::<f32>()
                                .sqrt()
                        })
                        .fold(f32::INFINITY, f32::min);
                    assert!(near < 0.05, "chart centre {near} m from its touch");
                    checked += 1;
                } else {
                    assert!(chart.vertices.is_empty());
                }
            }
        }
    }
    assert!(checked > 0);
    run_ok(gen_dataset().arg("verify").arg(&config.dataset));

    // The reconstruction model trains on those shards: a tiny overfitting
    // run lowers the training CD, and on the training objects 5 touches give
    // a lower CD than none.
    let recon = ReconConfig {
        dataset: config.dataset.clone(),
        setting: Setting::TG,
        fit: FitConfig {
            learning_rate: 1e-3,
            epochs: 40,
            batch_size: 2,
            patience: 40,
            ..ReconConfig::default().fit
        },
        gcn: GcnShape {
            layers: 3,
            hidden: 32,
            shared: 0.33,
        },
        mesh_points: 300,
        ground_truth_points: 300,
        eval_points: 300,
        eval_samplings: 1,
        seed: 2,
        // The presets' architecture (assets/configs/recon_*.toml): the
        // paper's graph alone barely uses touches at this size.
        architecture: ReconArchitecture {
            touch_locality_m: 0.05,
            ..Default::default()
        },
        ..Default::default()
    };
    let run = tmp.path().join("recon");
    let report = recon_train(&recon, &RunOptions::new(&run, false, &quiet)).unwrap();
    assert_eq!(report.epochs_done, 40);
    assert!(report.test.is_none(), "the tiny dataset has no test split");
    let m = metrics(&run);
    let early: f64 = m[..5]
        .iter()
        .map(|e| e["train_loss"].as_f64().unwrap())
        .sum::<f64>()
        / 5.0;
    let late: f64 = m[35..]
        .iter()
        .map(|e| e["train_loss"].as_f64().unwrap())
        .sum::<f64>()
        / 5.0;
    assert!(late < early, "training CD {early} → {late}");
    let dataset = std::sync::Arc::new(activetouch_shards::Dataset::open(&recon.dataset).unwrap());
    let ids = dataset
        .split(activetouch_shards::Split::ReconstructionTrain)
        .unwrap()
        .to_vec();
    let objects = load_objects(&dataset, &ids, Setting::TG).unwrap();
    let (_, model) = load_run(&run, &Device::flex()).unwrap();
    let e = evaluate(&model, &recon, &objects, &Device::flex());
    println!(
        "training objects, CD after 0..5 actions: {:?}; training CD {early} → {late}",
        e.chamfer_by_actions
    );
    assert!(
        e.chamfer_by_actions[5] < e.chamfer_by_actions[0],
        "CD by actions {:?}",
        e.chamfer_by_actions
    );
    assert!(run.join("curves.png").exists() && run.join("best.safetensors").exists());

    // The oracle stage of that model: a table for the validation object
    // (the only labelled split here), each step's choice the argmin of its
    // row, actions never repeated, and a recomputation equal to the stored
    // table.
    gen_stage("oracle", &recon.dataset, "--recon", &run);
    let dataset = activetouch_shards::Dataset::open(&recon.dataset).unwrap();
    let validation = dataset
        .split(activetouch_shards::Split::Validation)
        .unwrap()
        .to_vec();
    assert_eq!(validation.len(), 1);
    let table = dataset.oracle("t_g", validation[0]).unwrap();
    assert_eq!(table.steps.len(), 5);
    let mut taken = Vec::new();
    for step in &table.steps {
        assert_eq!(step.chamfer.len(), 50);
        for &a in &taken {
            assert!(
                step.chamfer[a as usize].is_nan(),
                "action {a} offered twice"
            );
        }
        assert_eq!(step.chosen_action as usize, best_action(&step.chamfer));
        let min = step
            .chamfer
            .iter()
            .copied()
            .filter(|v| !v.is_nan())
            .fold(f64::INFINITY, f64::min);
        assert_eq!(step.chamfer[step.chosen_action as usize], min);
        taken.push(step.chosen_action);
    }
    println!("oracle greedy curve: {:?}", greedy_curve(&table));
    let recomputed = greedy_table(
        &model,
        &activetouch_recon::model::setting_graph(Setting::TG),
        &recon,
        &load_objects(&std::sync::Arc::new(dataset), &validation, Setting::TG).unwrap()[0],
        &Device::flex(),
    );
    // (NaN ≠ NaN, so compare the printed tables: every digit of every CD.)
    assert_eq!(format!("{recomputed:?}"), format!("{table:?}"));
    // The oracle's shortcuts (the vision stage once per object, the truth's
    // draws and trees once per object) change no digit: the same greedy
    // search with every candidate through `Predictor::meshes` and
    // `mesh_chamfer`, in T_G with the trained model and in V&T_G with an
    // untrained one with the touch locality (its vision stage is reused).
    let plain = |model: &ReconModel, config: &ReconConfig, setting: Setting| {
        let object = load_objects(
            &std::sync::Arc::new(activetouch_shards::Dataset::open(&config.dataset).unwrap()),
            &validation,
            setting,
        )
        .unwrap()
        .remove(0);
        let graph = setting_graph(setting);
        let fast = greedy_table(model, &graph, config, &object, &Device::flex());
        let seed = object_chamfer_seed(config, object.id);
        let objects = std::slice::from_ref(&object);
        let reference = greedy_table_with(object.id, config, |instances| {
            Predictor::new(model, &graph, setting, &Device::flex())
                .meshes(objects, instances)
                .iter()
                .map(|mesh| mesh_chamfer(mesh, &object.ground_truth, config, seed))
                .collect()
        });
        assert_eq!(
            format!("{fast:?}"),
            format!("{reference:?}"),
            "{}",
            setting.name()
        );
    };
    plain(&model, &recon, Setting::TG);
    let vt = ReconConfig {
        setting: Setting::VtG,
        eval_samplings: 2,
        architecture: ReconArchitecture {
            touch_locality_m: 0.05,
            ..Default::default()
        },
        ..recon.clone()
    };
    let untrained = ReconModel::with(vt.setting, vt.gcn, vt.architecture, &Device::flex());
    plain(&untrained, &vt, Setting::VtG);

    // A run folder moved together with its dataset still works: its paths
    // are relative to it.
    let moved = tmp.path().join("moved");
    std::fs::create_dir_all(&moved).unwrap();
    std::fs::rename(&recon.dataset, moved.join("ds")).unwrap();
    std::fs::rename(&run, moved.join("recon")).unwrap();
    let (config_moved, _) = load_run(&moved.join("recon"), &Device::flex()).unwrap();
    assert!(
        activetouch_shards::Dataset::open(&config_moved.dataset).is_ok(),
        "{}",
        config_moved.dataset.display()
    );
    assert!(
        ReconEnvironment::open(&config_moved.dataset, &moved.join("recon"), &Device::flex())
            .is_ok()
    );
    std::fs::rename(moved.join("ds"), &recon.dataset).unwrap();
    std::fs::rename(moved.join("recon"), &run).unwrap();

    // The policies' environment scores a set of actions as the oracle did
    // (one sampling seed per object: common random numbers), so the
    // oracle's numbers and the environment's rewards are one measurement.
    use activetouch_policies::environment::{ChamferSource, ReconEnvironment};
    let mut env = ReconEnvironment::open(&recon.dataset, &run, &Device::flex()).unwrap();
    let curve = greedy_curve(&table);
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-6 * b.abs();
    let initial = env.chamfer(validation[0], &[]).unwrap();
    assert!(close(initial, curve[0]), "{initial} vs {}", curve[0]);
    // The oracle predicts all its candidates in one batch and the
    // environment one instance at a time: their matrix products round
    // differently in the last bits, and the sampled CD is not continuous
    // in the vertices (faces are drawn by area), so a last-bit difference
    // can move a sample to another face (measured: one step of five at
    // 9.4e-4, the others below 2e-6; with the model trained through the
    // fused fully connected layers, one step at 2.9e-3, the others below
    // 1e-6). Every step agrees to 5e-3, most to 1e-5.
    let mut prefix = Vec::new();
    let mut differences = Vec::new();
    for (step, expected) in table.steps.iter().zip(&curve[1..]) {
        prefix.push(step.chosen_action as usize);
        let cd = env.chamfer(validation[0], &prefix).unwrap();
        let relative = (cd - expected).abs() / expected.abs();
        assert!(relative <= 5e-3, "after {prefix:?}: {cd} vs {expected}");
        differences.push(relative);
    }
    differences.sort_by(f64::total_cmp);
    let median = differences[differences.len() / 2];
    assert!(
        median <= 1e-5,
        "the steps' relative differences: {differences:?}"
    );
}
