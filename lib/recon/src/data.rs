//! What the reconstruction trainer reads from shards: per object its
//! ground-truth cloud, its vision image and camera (V&T), and the predicted
//! touch chart of every (action, finger) from the touch-chart stage; and
//! the batches built from them (touch slots filled by the chosen actions).
//!
//! Objects are loaded once per run and kept in memory (per object: the
//! ground-truth points, a 256 × 256 RGB image, 50 × 4 charts — about 0.5 MB
//! for the paper's 30,000-point clouds).

use activetouch_geometry::rng::{derive_seed_path, rng, shuffle};
use activetouch_shards::Dataset;
use activetouch_shards::schema::Outcome;
use anyhow::{Context, Result, bail};
use burn::tensor::{Device, Tensor, TensorData};
use rand::RngExt;
use rayon::prelude::*;

use super::graph::{MeshGraph, SLOT_VERTICES};
use super::layers::{MASK_EMPTY, MASK_NO_TOUCH, MASK_TOUCH};
use super::model::{ReconInput, Setting, mask_classes};
use super::vision::{IMAGE, VisionCameras};

pub use activetouch_config::protocol::{ACTIONS, BUDGET};

/// One finger's chart in one grasp.
#[derive(Clone, Debug)]
pub struct SlotChart {
    pub class: i64,
    /// 25 vertices (object frame, metres), zeros for an empty slot.
    pub vertices: Vec<[f32; 3]>,
}

/// The vision camera of an object: object → camera rotation (row-major)
/// and translation, tan(fov_y / 2).
#[derive(Clone, Debug)]
pub struct CameraPose {
    pub rotation: [f32; 9],
    pub translation: [f32; 3],
    pub tan_half_fov: f32,
}

/// One object of a split, as the trainer needs it.
#[derive(Clone, Debug)]
pub struct ObjectData {
    pub id: u64,
    pub ground_truth: Vec<[f32; 3]>,
    /// CHW, values 0..1 (V&T only).
    pub image: Option<Vec<f32>>,
    pub camera: Option<CameraPose>,
    /// `charts[action][k]` for the setting's fingers.
    pub charts: Vec<Vec<SlotChart>>,
}

/// Loads object `id` for `setting`.
pub fn load_object(dataset: &Dataset, id: u64, setting: Setting) -> Result<ObjectData> {
    let object = dataset.object(id)?;
    let (image, camera) = if setting.uses_vision() {
        let v = dataset.vision(id)?;
        if v.width as usize != IMAGE || v.height as usize != IMAGE {
            bail!(
                "object {id}: vision image is {}×{}, the model needs {IMAGE}×{IMAGE}",
                v.width,
                v.height
            );
        }
        let n = IMAGE * IMAGE;
        let mut chw = vec![0.0f32; 3 * n];
        for (p, rgb) in v.rgb.chunks(3).enumerate() {
            for c in 0..3 {
                chw[c * n + p] = rgb[c] as f32 / 255.0;
            }
        }
        let pose = v
            .camera
            .camera_to_object
            .as_ref()
            .with_context(|| format!("object {id}: the vision camera has no pose"))?;
        let to_camera = pose.to_isometry().inverse();
        let r = to_camera.rotation.to_rotation_matrix();
        let m = r.matrix();
        let t = to_camera.translation.vector;
        let camera = CameraPose {
            rotation: [
                m[(0, 0)],
                m[(0, 1)],
                m[(0, 2)],
                m[(1, 0)],
                m[(1, 1)],
                m[(1, 2)],
                m[(2, 0)],
                m[(2, 1)],
                m[(2, 2)],
            ],
            translation: [t.x, t.y, t.z],
            tan_half_fov: ((v.camera.fov_y_degrees.to_radians() / 2.0).tan()) as f32,
        };
        (Some(chw), Some(camera))
    } else {
        (None, None)
    };
    let mut charts = Vec::with_capacity(ACTIONS);
    for action in 0..ACTIONS {
        let stage = dataset.touch_charts(id, action)?;
        // Read only when a finger of this action touched nothing.
        let mut grasp = None;
        let mut per_finger = Vec::with_capacity(setting.fingers().len());
        for &f in setting.fingers() {
            let chart = stage.charts.iter().find(|c| c.finger as usize == f);
            let slot = match chart {
                // A finger that touched nothing: its slot holds the flat
                // template chart at the finger's sensor pose (as the
                // authors' release does), marked "no touch". It tells the
                // model where the object is *not*: nothing lies within the
                // sensing depth in front of that sensor. (At the origin it
                // told the model nothing.)
                Some(c) if Outcome::try_from(c.outcome) == Ok(Outcome::NoTouch) => {
                    if grasp.is_none() {
                        grasp = Some(dataset.grasp(id, action)?);
                    }
                    let pose = grasp
                        .as_ref()
                        .and_then(|g| g.fingers.iter().find(|t| t.finger as usize == f))
                        .and_then(|t| t.sensor_to_object.as_ref())
                        .with_context(|| {
                            format!("object {id} action {action} finger {f}: no sensor pose")
                        })?
                        .to_isometry();
                    SlotChart {
                        class: MASK_NO_TOUCH,
                        vertices: activetouch_geometry::chart::template()
                            .iter()
                            .map(|v| {
                                let p = pose * nalgebra::Point3::new(v[0], v[1], v[2]);
                                [p.x, p.y, p.z]
                            })
                            .collect(),
                    }
                }
                Some(c) if c.vertices.len() == 3 * SLOT_VERTICES => {
                    let class = match Outcome::try_from(c.outcome) {
                        Ok(Outcome::Touch) => MASK_TOUCH,
                        _ => MASK_EMPTY,
                    };
                    let vertices = if class == MASK_EMPTY {
                        vec![[0.0; 3]; SLOT_VERTICES]
                    } else {
                        c.vertices.chunks(3).map(|v| [v[0], v[1], v[2]]).collect()
                    };
                    SlotChart { class, vertices }
                }
                _ => SlotChart {
                    class: MASK_EMPTY,
                    vertices: vec![[0.0; 3]; SLOT_VERTICES],
                },
            };
            per_finger.push(slot);
        }
        charts.push(per_finger);
    }
    Ok(ObjectData {
        id,
        ground_truth: object.ground_truth,
        image,
        camera,
        charts,
    })
}

/// Loads the objects `ids` in parallel.
pub fn load_objects(dataset: &Dataset, ids: &[u64], setting: Setting) -> Result<Vec<ObjectData>> {
    ids.par_iter()
        .map(|&id| load_object(dataset, id, setting))
        .collect()
}

/// An instance: an object and the actions taken on it.
#[derive(Clone, Debug, PartialEq)]
pub struct Instance {
    pub object: usize,
    pub actions: Vec<usize>,
}

/// The first `count` actions of object `id`'s seeded random order (so an
/// instance with n actions extends the one with n − 1).
pub fn random_actions(seed: u64, stream: u64, id: u64, count: usize) -> Vec<usize> {
    let mut order: Vec<usize> = (0..ACTIONS).collect();
    shuffle(
        &mut order,
        &mut rng(derive_seed_path(
            seed,
            &[activetouch_geometry::rng::streams::ACTIONS, stream, id],
        )),
    );
    order.truncate(count);
    order
}

/// Training instances of an epoch: every object once, with a random
/// number of actions in 0..=5 (appendix C.2).
pub fn epoch_instances(objects: &[ObjectData], seed: u64, epoch: u64) -> Vec<Instance> {
    objects
        .iter()
        .enumerate()
        .map(|(i, o)| {
            let mut r = rng(derive_seed_path(
                seed,
                &[activetouch_geometry::rng::streams::ACTIONS, epoch, o.id, 1],
            ));
            let n = r.random_range(0..=BUDGET);
            Instance {
                object: i,
                actions: random_actions(seed, epoch, o.id, n),
            }
        })
        .collect()
}

/// An epoch's training batches: [`epoch_instances`] in a seeded shuffled
/// order, `batch_size` at a time.
pub fn shuffled_batches(
    objects: &[ObjectData],
    seed: u64,
    epoch: u64,
    batch_size: usize,
) -> Vec<Result<Vec<Instance>>> {
    let mut instances = epoch_instances(objects, seed, epoch);
    shuffle(
        &mut instances,
        &mut rng(derive_seed_path(seed, &[0x73687566, epoch])),
    );
    instances
        .chunks(batch_size.max(1))
        .map(|c| Ok(c.to_vec()))
        .collect()
}

/// The validation batches: every object with its seeded random actions
/// (the same every epoch).
pub fn validation_batches(
    objects: &[ObjectData],
    seed: u64,
    batch_size: usize,
) -> Vec<Result<Vec<Instance>>> {
    epoch_instances(objects, seed, u64::MAX)
        .chunks(batch_size.max(1))
        .map(|c| Ok(c.to_vec()))
        .collect()
}

/// The model's inputs for `instances`: touch slots filled action by action
/// (fingers in order), the rest empty; images and cameras with vision.
pub fn batch_input(
    graph: &MeshGraph,
    setting: Setting,
    objects: &[ObjectData],
    instances: &[Instance],
    device: &Device,
) -> ReconInput {
    // Each object's image once (the oracle's and the environment's
    // candidates share one object): the CNNs run per image, and
    // `image_index` maps instances to their image.
    let (unique, image_of) = distinct_objects(instances);
    let mut input =
        batch_input_sharing_images(graph, setting, objects, instances, &image_of, device);
    if setting.uses_vision() {
        input.images = Some(images_of(objects, &unique, device));
        if unique.len() == instances.len() {
            input.image_index = None;
        }
    }
    input
}

/// The distinct objects of `instances` in order of appearance, and each
/// instance's position in that list.
pub fn distinct_objects(instances: &[Instance]) -> (Vec<usize>, Vec<i64>) {
    let mut unique: Vec<usize> = Vec::new();
    let mut index = Vec::with_capacity(instances.len());
    for inst in instances {
        let u = match unique.iter().position(|&o| o == inst.object) {
            Some(u) => u,
            None => {
                unique.push(inst.object);
                unique.len() - 1
            }
        };
        index.push(u as i64);
    }
    (unique, index)
}

/// The vision images of `objects[o]` for `o` in `which`: [U, 3, H, W].
pub fn images_of(objects: &[ObjectData], which: &[usize], device: &Device) -> Tensor<4> {
    let mut images = Vec::with_capacity(which.len() * 3 * IMAGE * IMAGE);
    for &o in which {
        images.extend_from_slice(objects[o].image.as_ref().expect("vision data loaded"));
    }
    Tensor::<4>::from_data(
        TensorData::new(images, [which.len(), 3, IMAGE, IMAGE]),
        device,
    )
}

/// The vision cameras of `objects[o]` for `o` in `which`: [U].
pub fn cameras_of(objects: &[ObjectData], which: &[usize], device: &Device) -> VisionCameras {
    let u = which.len();
    let mut rotation = Vec::with_capacity(u * 9);
    let mut translation = Vec::with_capacity(u * 3);
    let mut tan_half_fov = 0.0;
    for &o in which {
        let c = objects[o].camera.as_ref().expect("vision data loaded");
        rotation.extend_from_slice(&c.rotation);
        translation.extend_from_slice(&c.translation);
        tan_half_fov = c.tan_half_fov;
    }
    VisionCameras {
        rotation: Tensor::<3>::from_data(TensorData::new(rotation, [u, 3, 3]), device),
        translation: Tensor::<2>::from_data(TensorData::new(translation, [u, 3]), device),
        tan_half_fov,
    }
}

/// The inputs of `instances` without their images, for a model run with
/// image maps computed elsewhere ([`ReconModel::forward_with_maps`]):
/// with vision, instance i shows image `image_of[i]` of those maps.
///
/// [`ReconModel::forward_with_maps`]: super::model::ReconModel::forward_with_maps
pub fn batch_input_sharing_images(
    graph: &MeshGraph,
    setting: Setting,
    objects: &[ObjectData],
    instances: &[Instance],
    image_of: &[i64],
    device: &Device,
) -> ReconInput {
    let b = instances.len();
    let k = graph.slots;
    let mut slot_vertices = vec![0.0f32; b * k * SLOT_VERTICES * 3];
    let mut slot_classes = vec![vec![MASK_EMPTY; k]; b];
    for (i, inst) in instances.iter().enumerate() {
        let object = &objects[inst.object];
        let mut slot = 0;
        for &a in &inst.actions {
            for chart in &object.charts[a] {
                slot_classes[i][slot] = chart.class;
                let at = (i * k + slot) * SLOT_VERTICES * 3;
                for (v, p) in chart.vertices.iter().enumerate() {
                    slot_vertices[at + 3 * v..at + 3 * v + 3].copy_from_slice(p);
                }
                slot += 1;
            }
        }
    }
    let filled = slot_classes
        .iter()
        .map(|s| s.iter().map(|&c| c != MASK_EMPTY).collect())
        .collect();
    let (image_index, cameras) = if setting.uses_vision() {
        assert_eq!(image_of.len(), b, "one image per instance");
        let which: Vec<usize> = instances.iter().map(|inst| inst.object).collect();
        (
            Some(image_of.to_vec()),
            Some(cameras_of(objects, &which, device)),
        )
    } else {
        (None, None)
    };
    ReconInput {
        slot_vertices: Tensor::<3>::from_data(
            TensorData::new(slot_vertices, [b, k * SLOT_VERTICES, 3]),
            device,
        ),
        classes: mask_classes(graph, &slot_classes, device),
        filled,
        images: None,
        image_index,
        cameras,
    }
}

/// The faces of an instance's predicted surface: the vision charts and the
/// slots holding a touch (not the no-touch charts, which mark free space).
pub fn surface_faces(graph: &MeshGraph, classes: &[i64]) -> Vec<[u32; 3]> {
    let mut faces = graph.faces[..graph.vision_faces].to_vec();
    let per_slot = (graph.faces.len() - graph.vision_faces) / graph.slots.max(1);
    for (s, &c) in classes.iter().enumerate() {
        if c == MASK_TOUCH {
            let start = graph.vision_faces + s * per_slot;
            faces.extend_from_slice(&graph.faces[start..start + per_slot]);
        }
    }
    faces
}

/// Slot classes of an instance (as [`batch_input`] fills them).
pub fn slot_classes(graph: &MeshGraph, object: &ObjectData, actions: &[usize]) -> Vec<i64> {
    let mut classes = vec![MASK_EMPTY; graph.slots];
    let mut slot = 0;
    for &a in actions {
        for chart in &object.charts[a] {
            classes[slot] = chart.class;
            slot += 1;
        }
    }
    classes
}
