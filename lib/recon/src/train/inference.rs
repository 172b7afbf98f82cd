//! Inference for the other crates: a trained run loaded, and the meshes it
//! predicts for objects and their touches, in chunks.

use crate::data::{
    Instance, ObjectData, batch_input_sharing_images, cameras_of, distinct_objects, images_of,
    slot_classes, surface_faces,
};
use crate::graph::MeshGraph;
use crate::model::{ImageMaps, ReconModel, Setting};
use crate::train::ReconConfig;
use activetouch_geometry::TriMesh;
use activetouch_training::run;
use anyhow::Result;
use burn::tensor::Device;
use rayon::prelude::*;
use std::path::Path;

use activetouch_training::run::TrainerConfig;

/// The predicted meshes (vision charts + touch charts) of `instances`.
pub fn predict_meshes(
    model: &ReconModel,
    graph: &MeshGraph,
    setting: Setting,
    objects: &[ObjectData],
    instances: &[Instance],
    device: &Device,
) -> Vec<TriMesh> {
    let values = predict_vertices(model, graph, setting, objects, instances, device);
    meshes_of(graph, objects, instances, &values)
}

/// Instances per forward pass at inference. A batch is cut into chunks of
/// this size that run in parallel (burn's CPU kernels of this model's
/// sizes mostly run on one thread); the size is fixed, so predictions do
/// not depend on the thread count.
pub const INFERENCE_CHUNK: usize = 10;

/// The predicted vertices of `instances`: [B·V·3] (object frame, metres).
/// With vision, the image CNNs run once per distinct object.
pub fn predict_vertices(
    model: &ReconModel,
    graph: &MeshGraph,
    setting: Setting,
    objects: &[ObjectData],
    instances: &[Instance],
    device: &Device,
) -> Vec<f32> {
    let (unique, image_of) = distinct_objects(instances);
    let maps = if setting.uses_vision() {
        model.vision_stage(
            graph,
            images_of(objects, &unique, device),
            &cameras_of(objects, &unique, device),
        )
    } else {
        None
    };
    predict_chunks(
        model,
        graph,
        setting,
        objects,
        instances,
        &image_of,
        maps.as_ref(),
        device,
    )
}

/// The vision stage of one object (image maps and first deformation;
/// `None` without vision), to be
/// reused by [`predict_object_vertices`] for every prediction of it.
pub fn object_image_maps(
    model: &ReconModel,
    graph: &MeshGraph,
    setting: Setting,
    object: &ObjectData,
    device: &Device,
) -> Option<ImageMaps> {
    if setting.uses_vision() {
        let objects = std::slice::from_ref(object);
        model.vision_stage(
            graph,
            images_of(objects, &[0], device),
            &cameras_of(objects, &[0], device),
        )
    } else {
        None
    }
}

/// [`predict_vertices`] of instances of one object (`Instance::object`
/// 0), with its image maps from [`object_image_maps`].
pub fn predict_object_vertices(
    model: &ReconModel,
    graph: &MeshGraph,
    setting: Setting,
    object: &ObjectData,
    maps: Option<&ImageMaps>,
    instances: &[Instance],
    device: &Device,
) -> Vec<f32> {
    assert!(
        instances.iter().all(|i| i.object == 0),
        "instances of the one object given"
    );
    predict_chunks(
        model,
        graph,
        setting,
        std::slice::from_ref(object),
        instances,
        &vec![0i64; instances.len()],
        maps,
        device,
    )
}

/// The forward passes of [`predict_vertices`], `INFERENCE_CHUNK`
/// instances at a time in parallel; instance i shows image `image_of[i]`
/// of `maps`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn predict_chunks(
    model: &ReconModel,
    graph: &MeshGraph,
    setting: Setting,
    objects: &[ObjectData],
    instances: &[Instance],
    image_of: &[i64],
    maps: Option<&ImageMaps>,
    device: &Device,
) -> Vec<f32> {
    let chunks: Vec<Vec<f32>> = instances
        .par_chunks(INFERENCE_CHUNK)
        .zip(image_of.par_chunks(INFERENCE_CHUNK))
        .map(|(chunk, image_of)| {
            let input =
                batch_input_sharing_images(graph, setting, objects, chunk, image_of, device);
            model
                .forward_with_maps(graph, &input, maps)
                .into_data()
                .try_to_vec::<f32>()
                .expect("f32 vertices")
        })
        .collect();
    chunks.concat()
}

/// The meshes (vision charts + touch charts) of predicted vertices.
pub fn meshes_of(
    graph: &MeshGraph,
    objects: &[ObjectData],
    instances: &[Instance],
    values: &[f32],
) -> Vec<TriMesh> {
    let v = graph.vertices();
    instances
        .iter()
        .enumerate()
        .map(|(i, inst)| {
            let positions = values[i * v * 3..(i + 1) * v * 3]
                .chunks(3)
                .map(|p| [p[0], p[1], p[2]])
                .collect();
            let faces = surface_faces(
                graph,
                &slot_classes(graph, &objects[inst.object], &inst.actions),
            );
            TriMesh::new(positions, faces).without_unused_vertices()
        })
        .collect()
}

/// Loads a trained model from a run folder (its config and best weights).
pub fn load_run(run_dir: &Path, device: &Device) -> Result<(ReconConfig, ReconModel)> {
    let config = ReconConfig::from_run(run_dir)?;
    let model = run::load_weights(
        ReconModel::with(config.setting, config.gcn, config.architecture, device),
        &run_dir.join("best.safetensors"),
        &format!("reconstruction model ({})", config.setting.name()),
    )?;
    Ok((config, model))
}
