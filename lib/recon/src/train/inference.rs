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

/// Instances per forward pass at inference. A batch is cut into chunks of
/// this size that run in parallel (burn's CPU kernels of this model's
/// sizes mostly run on one thread); the size is fixed, so predictions do
/// not depend on the thread count.
pub const INFERENCE_CHUNK: usize = 10;

/// A trained model ready to predict: the model, the mesh graph it deforms,
/// its setting and the device it runs on.
#[derive(Clone, Copy)]
pub struct Predictor<'a> {
    pub model: &'a ReconModel,
    pub graph: &'a MeshGraph,
    pub setting: Setting,
    pub device: &'a Device,
}

impl<'a> Predictor<'a> {
    pub fn new(
        model: &'a ReconModel,
        graph: &'a MeshGraph,
        setting: Setting,
        device: &'a Device,
    ) -> Self {
        Predictor {
            model,
            graph,
            setting,
            device,
        }
    }

    /// The predicted meshes (vision charts + touch charts) of `instances`.
    pub fn meshes(&self, objects: &[ObjectData], instances: &[Instance]) -> Vec<TriMesh> {
        let values = self.vertices(objects, instances);
        meshes_of(self.graph, objects, instances, &values)
    }

    /// The predicted vertices of `instances`: [B·V·3] (object frame,
    /// metres). With vision, the image CNNs run once per distinct object.
    pub fn vertices(&self, objects: &[ObjectData], instances: &[Instance]) -> Vec<f32> {
        let (unique, image_of) = distinct_objects(instances);
        let maps = self.vision_stage(objects, &unique);
        self.chunks(objects, instances, &image_of, maps.as_ref())
    }

    /// The vision stage of one object (image maps and first deformation;
    /// `None` without vision), to be reused by
    /// [`object_vertices`](Self::object_vertices) for every prediction of
    /// it.
    pub fn object_image_maps(&self, object: &ObjectData) -> Option<ImageMaps> {
        self.vision_stage(std::slice::from_ref(object), &[0])
    }

    /// [`vertices`](Self::vertices) of instances of one object
    /// (`Instance::object` 0), with its image maps from
    /// [`object_image_maps`](Self::object_image_maps).
    pub fn object_vertices(
        &self,
        object: &ObjectData,
        maps: Option<&ImageMaps>,
        instances: &[Instance],
    ) -> Vec<f32> {
        assert!(
            instances.iter().all(|i| i.object == 0),
            "instances of the one object given"
        );
        let image_of = vec![0i64; instances.len()];
        self.chunks(std::slice::from_ref(object), instances, &image_of, maps)
    }

    /// The image CNNs' stage for `objects[unique]` (`None` without vision).
    fn vision_stage(&self, objects: &[ObjectData], unique: &[usize]) -> Option<ImageMaps> {
        if !self.setting.uses_vision() {
            return None;
        }
        self.model.vision_stage(
            self.graph,
            images_of(objects, unique, self.device),
            &cameras_of(objects, unique, self.device),
        )
    }

    /// The forward passes, [`INFERENCE_CHUNK`] instances at a time in
    /// parallel; instance i shows image `image_of[i]` of `maps`.
    fn chunks(
        &self,
        objects: &[ObjectData],
        instances: &[Instance],
        image_of: &[i64],
        maps: Option<&ImageMaps>,
    ) -> Vec<f32> {
        let chunks: Vec<Vec<f32>> = instances
            .par_chunks(INFERENCE_CHUNK)
            .zip(image_of.par_chunks(INFERENCE_CHUNK))
            .map(|(chunk, image_of)| {
                let input = batch_input_sharing_images(
                    self.graph,
                    self.setting,
                    objects,
                    chunk,
                    image_of,
                    self.device,
                );
                self.model
                    .forward_with_maps(self.graph, &input, maps)
                    .into_data()
                    .try_to_vec::<f32>()
                    .expect("f32 vertices")
            })
            .collect();
        chunks.concat()
    }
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
