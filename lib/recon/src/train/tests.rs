use super::*;
use crate::data::{CameraPose, SlotChart};
use crate::data::{Instance, ObjectData, batch_input};
use crate::layers::GcnShape;
use crate::layers::{MASK_NO_TOUCH, MASK_TOUCH};
use crate::model::{ReconModel, Setting, setting_graph};
use crate::vision::IMAGE;
use activetouch_geometry::rng::rng;
use burn::tensor::Device;
use rand::RngExt;

/// An object with a random image, a camera 0.6 m away and a random
/// chart (touch or no-touch) for every action and finger.
fn object(id: u64, setting: Setting) -> ObjectData {
    let mut r = rng(id);
    let charts = (0..super::super::data::ACTIONS)
        .map(|_| {
            setting
                .fingers()
                .iter()
                .map(|_| SlotChart {
                    class: if r.random_bool(0.7) {
                        MASK_TOUCH
                    } else {
                        MASK_NO_TOUCH
                    },
                    vertices: (0..25)
                        .map(|_| {
                            [
                                r.random_range(-0.1..0.1),
                                r.random_range(-0.1..0.1),
                                r.random_range(-0.1..0.1),
                            ]
                        })
                        .collect(),
                })
                .collect()
        })
        .collect();
    ObjectData {
        id,
        ground_truth: vec![[0.0; 3]],
        image: setting
            .uses_vision()
            .then(|| (0..3 * IMAGE * IMAGE).map(|_| r.random::<f32>()).collect()),
        camera: setting.uses_vision().then(|| CameraPose {
            rotation: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            translation: [0.0, 0.0, -0.6],
            tan_half_fov: 0.577,
        }),
        charts,
    }
}

fn max_abs_difference(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0f32, f32::max)
}

/// Inference in parallel chunks with the image CNNs run once per
/// object gives what the model gives each instance alone.
#[test]
fn chunked_inference_equals_one_instance_at_a_time() {
    let device = Device::flex();
    device.seed(11);
    let gcn = GcnShape {
        layers: 2,
        hidden: 16,
        shared: 0.33,
    };
    for setting in [Setting::TG, Setting::VtP] {
        let graph = setting_graph(setting);
        let model = ReconModel::new(setting, gcn, &device);
        let objects = vec![object(1, setting), object(2, setting)];
        // 23 instances: the objects interleaved, so that chunks of 10
        // hold both and the last chunk is short.
        let instances: Vec<Instance> = (0..23)
            .map(|i| Instance {
                object: (i * 7 / 3) % 2,
                actions: (0..i % 6).map(|a| (3 * a + i) % 50).collect(),
            })
            .collect();
        let predictor = Predictor::new(&model, &graph, setting, &device);
        let together = predictor.vertices(&objects, &instances);
        let alone: Vec<f32> = instances
            .iter()
            .flat_map(|inst| {
                let input = batch_input(
                    &graph,
                    setting,
                    &objects,
                    std::slice::from_ref(inst),
                    &device,
                );
                model
                    .forward(&graph, &input)
                    .into_data()
                    .try_to_vec::<f32>()
                    .unwrap()
            })
            .collect();
        let worst = max_abs_difference(&together, &alone);
        assert!(worst < 1e-5, "{setting:?}: differs by {worst}");
        // One object's predictions with its vision stage kept (as the
        // policy environment runs them).
        let maps = predictor.object_image_maps(&objects[1]);
        let of_1: Vec<Instance> = instances
            .iter()
            .filter(|i| i.object == 1)
            .map(|i| Instance {
                object: 0,
                actions: i.actions.clone(),
            })
            .collect();
        let kept = predictor.object_vertices(&objects[1], maps.as_ref(), &of_1);
        let v3 = graph.vertices() * 3;
        let alone_of_1: Vec<f32> = instances
            .iter()
            .enumerate()
            .filter(|(_, i)| i.object == 1)
            .flat_map(|(n, _)| alone[n * v3..(n + 1) * v3].to_vec())
            .collect();
        let worst = max_abs_difference(&kept, &alone_of_1);
        assert!(worst < 1e-5, "{setting:?}, one object: differs by {worst}");
    }
}

/// The paper's loss by default; `training_loss = "log_chamfer"` parses, and
/// an unknown loss is refused by name.
#[test]
fn training_loss_defaults_to_the_papers_chamfer() {
    assert_eq!(ReconConfig::default().training_loss, TrainingLoss::Chamfer);
    let config: ReconConfig = toml::from_str("training_loss = \"log_chamfer\"").unwrap();
    assert_eq!(config.training_loss, TrainingLoss::LogChamfer);
    let error = toml::from_str::<ReconConfig>("training_loss = \"l2\"").unwrap_err();
    assert!(error.to_string().contains("log_chamfer"), "{error}");
}

/// The log loss minimises each instance's ln CD, and its epoch mean reads
/// back as the instances' geometric-mean CD (m²); the paper's loss is the
/// CD itself.
#[test]
fn the_log_loss_is_the_ln_cd_shown_as_a_geometric_mean() {
    let device = Device::flex();
    let cd = || Tensor::<1>::from_data(TensorData::new(vec![1e-3f32, 4e-3], [2]), &device);
    let log: Vec<f32> = TrainingLoss::LogChamfer
        .objective(cd())
        .into_data()
        .try_to_vec()
        .unwrap();
    assert!((log[0] - 1e-3f32.ln()).abs() < 1e-6 && (log[1] - 4e-3f32.ln()).abs() < 1e-6);
    let mean = (log[0] as f64 + log[1] as f64) / 2.0;
    let shown = TrainingLoss::LogChamfer.shown()(mean);
    assert!((shown - 2e-3).abs() < 1e-8, "geometric mean {shown}");
    let plain: Vec<f32> = TrainingLoss::Chamfer
        .objective(cd())
        .into_data()
        .try_to_vec()
        .unwrap();
    assert_eq!(plain, vec![1e-3, 4e-3]);
    assert_eq!(TrainingLoss::Chamfer.shown()(2.5e-3), 2.5e-3);
}

/// With `[ablation] fixed_actions` = n every instance of an object, in
/// every epoch's training batches and in validation, takes the same n
/// actions; without it, the epochs draw their own.
#[test]
fn fixed_actions_give_every_instance_the_same_actions() {
    let objects: Vec<ObjectData> = (0..6).map(|id| object(id, Setting::TG)).collect();
    let mut config = ReconConfig::default();
    let of = |config: &ReconConfig, epoch: u64| -> Vec<(u64, Vec<usize>)> {
        let batches = shuffled_batches(&objects, config.seed, epoch, 4);
        let mut seen: Vec<(u64, Vec<usize>)> = as_configured(config, &objects, batches)
            .into_iter()
            .flat_map(|b| b.unwrap())
            .map(|i| (objects[i.object].id, i.actions))
            .collect();
        seen.sort();
        seen
    };
    assert_ne!(
        of(&config, 0),
        of(&config, 1),
        "the paper's draws differ by epoch"
    );
    config.ablation.fixed_actions = 5;
    let first = of(&config, 0);
    assert_eq!(first, of(&config, 1));
    assert_eq!(first.len(), objects.len());
    for (_, actions) in &first {
        assert_eq!(actions.len(), 5);
    }
    let validation: Vec<(u64, Vec<usize>)> = as_configured(
        &config,
        &objects,
        validation_batches(&objects, config.seed, 4),
    )
    .into_iter()
    .flat_map(|b| b.unwrap())
    .map(|i| (objects[i.object].id, i.actions))
    .collect();
    assert_eq!(validation, first);
}
