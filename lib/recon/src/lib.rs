//! The chart-based reconstruction model (appendix C.2) and its trainer:
//! the chart sphere (`sphere`), the graph over vision charts and touch
//! slots (`graph`), the layers of Table 7 and the embeddings (`layers`),
//! the image CNN of Table 6 with perceptual pooling (`vision`), the four
//! settings (`setting`), the model in each of them (`model`), an optional touch locality that is not
//! the paper's (`locality`), an optional global code of all the touches,
//! not the paper's either (`touch_code`), batches from shards (`data`), training
//! and evaluation (`train`).

pub mod ablation;
pub mod baselines;
pub mod data;
pub mod graph;
mod host;
pub mod layers;
pub mod locality;
pub mod model;
pub mod setting;
pub mod sphere;
pub mod touch_code;
pub mod train;
pub mod vision;

/// What the benches and the tests outside this crate share: a synthetic
/// input and one switch for every fused host operation of CPU training.
pub mod testing {
    use burn::tensor::{Device, Distribution, Tensor};

    use crate::graph::{MeshGraph, SLOT_VERTICES};
    use crate::layers::{MASK_EMPTY, MASK_TOUCH};
    use crate::model::{ReconInput, Setting, mask_classes};
    use crate::vision::VisionCameras;

    /// A batch on `graph` with random touch charts in the `filled` slots
    /// (vertices within ±0.25 m, object frame) and, in the vision
    /// settings, random images seen from 0.42 m along +z.
    pub fn synthetic_input(
        graph: &MeshGraph,
        setting: Setting,
        filled: Vec<Vec<bool>>,
        device: &Device,
    ) -> ReconInput {
        let batch = filled.len();
        let classes = slot_classes(&filled);
        let (images, cameras) = if setting.uses_vision() {
            let rotation = Tensor::<3>::from_floats(
                [[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]],
                device,
            )
            .repeat_dim(0, batch);
            (
                Some(Tensor::<4>::random(
                    [batch, 3, 256, 256],
                    Distribution::Uniform(0.0, 1.0),
                    device,
                )),
                Some(VisionCameras {
                    rotation,
                    translation: Tensor::<2>::from_floats([[0.0, 0.0, -0.42]], device)
                        .repeat_dim(0, batch),
                    tan_half_fov: 0.577,
                }),
            )
        } else {
            (None, None)
        };
        ReconInput {
            slot_vertices: Tensor::<3>::random(
                [batch, graph.slots * SLOT_VERTICES, 3],
                Distribution::Uniform(-0.25, 0.25),
                device,
            ),
            classes: mask_classes(graph, &classes, device),
            filled,
            images,
            image_index: None,
            cameras,
        }
    }

    /// The mask class of every slot of each instance: a touch where
    /// `filled`, empty elsewhere.
    pub fn slot_classes(filled: &[Vec<bool>]) -> Vec<Vec<i64>> {
        filled
            .iter()
            .map(|f| {
                f.iter()
                    .map(|&on| if on { MASK_TOUCH } else { MASK_EMPTY })
                    .collect()
            })
            .collect()
    }

    /// The fused host operations of training on flex on (the default) or
    /// off (the tensor operations they replace): the graph aggregation, the
    /// positional code, the bilinear sampling of the image features, Adam's
    /// update, the batch norm + ReLU blocks of the CNNs, the fully
    /// connected layers.
    pub fn set_fused_operations(on: bool) {
        activetouch_training::linear::set_fast_path(on);
        crate::graph::set_fused_aggregation(on);
        crate::layers::set_fused_positional(on);
        crate::vision::set_fused_pooling(on);
        activetouch_training::adam::set_fused_adam(on);
        activetouch_training::norm::set_fused_norm(on);
    }
}
