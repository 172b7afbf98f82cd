//! The autoencoder of appendix C.3: a predicted mesh as a graph, each
//! vertex's positional embedding plus its mask embedding (width 50, as the
//! release's `reconstruction/autoencoder/model.py`, so touch and vision
//! charts differ) → the GCN of Table 7 → max over vertices → 4 fully
//! connected layers (ReLU between) → a latent of 200; a FoldingNet decoder
//! (two foldings of a 44 × 46 grid) → 2,024 points.

use burn::module::Module;
use burn::nn::Linear;
use burn::tensor::{Device, Int, Tensor, TensorData};

use activetouch_recon::graph::BatchGraph;
use activetouch_recon::layers::{GcnShape, MaskEmbedding, PositionalEmbedding, ZnGcn};
use activetouch_training::mlp::{forward_mlp, mlp};

/// Width of the vertex features the encoder's GCN reads (the release's).
pub const EMBEDDING: usize = 50;

/// Latent size.
pub const LATENT: usize = 200;
/// The folding grid: 44 × 46 = 2,024 points.
pub const GRID: [usize; 2] = [44, 46];
pub const POINTS: usize = GRID[0] * GRID[1];
/// Width of the folding MLPs' hidden layers (FoldingNet's; the
/// autoencoder config's `fold_hidden` default).
pub const FOLD_HIDDEN: usize = 512;

#[derive(Module, Debug)]
pub struct Autoencoder {
    positional: PositionalEmbedding,
    mask: MaskEmbedding,
    gcn: ZnGcn,
    encoder: Vec<Linear>,
    first_fold: Vec<Linear>,
    second_fold: Vec<Linear>,
}

impl Autoencoder {
    /// `fold_hidden`: width of the folding MLPs' hidden layers.
    pub fn new(gcn: GcnShape, fold_hidden: usize, device: &Device) -> Self {
        let h = gcn.hidden;
        Autoencoder {
            positional: PositionalEmbedding::new(EMBEDDING, device),
            mask: MaskEmbedding::new(EMBEDDING, device),
            gcn: ZnGcn::new(EMBEDDING, h, gcn, device),
            encoder: mlp(&[h, h, h, h, LATENT], device),
            first_fold: mlp(&[LATENT + 2, fold_hidden, fold_hidden, 3], device),
            second_fold: mlp(&[LATENT + 3, fold_hidden, fold_hidden, 3], device),
        }
    }

    /// Latents [B, 200] of meshes with vertices [B, V, 3] and mask classes
    /// [B, V] on `graph`; `present` [B, V, 1] is 1 for vertices of the mesh
    /// (0 for empty touch slots, left out of the max).
    pub fn encode(
        &self,
        vertices: Tensor<3>,
        classes: Tensor<2, Int>,
        present: Tensor<3>,
        graph: &BatchGraph,
    ) -> Tensor<2> {
        let [b, _, _] = vertices.dims();
        let features = self.positional.forward(vertices) + self.mask.forward(classes);
        let h = self.gcn.forward(features, graph);
        let masked = h + (present - 1.0).mul_scalar(1e6);
        let pooled: Tensor<3> = masked.max_dim(1); // [B, 1, H]
        let [_, _, width] = pooled.dims();
        forward_mlp(&self.encoder, pooled.reshape([b, width]))
    }

    /// Points [B, 2024, 3] of latents [B, 200].
    pub fn decode(&self, latent: Tensor<2>) -> Tensor<3> {
        let [b, _] = latent.dims();
        let device = latent.device();
        let mut grid = Vec::with_capacity(POINTS * 2);
        for r in 0..GRID[0] {
            for c in 0..GRID[1] {
                grid.push(r as f32 / (GRID[0] - 1) as f32 - 0.5);
                grid.push(c as f32 / (GRID[1] - 1) as f32 - 0.5);
            }
        }
        let grid =
            Tensor::<3>::from_data(TensorData::new(grid, [1, POINTS, 2]), &device).repeat_dim(0, b);
        let z: Tensor<3> = latent.unsqueeze_dim::<3>(1).repeat_dim(1, POINTS);
        let folded = forward_mlp(&self.first_fold, Tensor::cat(vec![z.clone(), grid], 2));
        forward_mlp(&self.second_fold, Tensor::cat(vec![z, folded], 2))
    }
}

/// Indices of the `k` latents nearest (L2) to latent `query`, nearest
/// first (the query itself, at distance 0, comes first).
pub fn nearest(latents: &[Vec<f32>], query: usize, k: usize) -> Vec<usize> {
    let q = &latents[query];
    let mut order: Vec<(f32, usize)> = latents
        .iter()
        .enumerate()
        .map(|(i, l)| {
            (
                l.iter().zip(q).map(|(a, b)| (a - b) * (a - b)).sum::<f32>(),
                i,
            )
        })
        .collect();
    // The query first even when another latent is identical to it.
    order.sort_by(|a, b| {
        a.0.total_cmp(&b.0)
            .then((a.1 != query).cmp(&(b.1 != query)))
            .then(a.1.cmp(&b.1))
    });
    order.into_iter().take(k).map(|(_, i)| i).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use activetouch_recon::graph::MeshGraph;
    use activetouch_recon::sphere::ChartSphere;
    use burn::tensor::Distribution;

    /// The small autoencoder both tests train or run.
    fn tiny_autoencoder(device: &Device) -> Autoencoder {
        Autoencoder::new(
            GcnShape {
                layers: 3,
                hidden: 32,
                shared: 0.15,
            },
            FOLD_HIDDEN,
            device,
        )
    }

    #[test]
    fn the_latent_has_200_dimensions_and_foldingnet_2024_points() {
        let device = Device::flex();
        let graph = MeshGraph::new(&ChartSphere::new(), 5);
        let filled = vec![vec![true, false, false, false, false]; 2];
        let batch = BatchGraph::new(&graph, &filled, false, &device);
        let ae = tiny_autoencoder(&device);
        let v = graph.vertices();
        let vertices = Tensor::<3>::random([2, v, 3], Distribution::Uniform(-0.2, 0.2), &device);
        let classes = Tensor::<2, burn::tensor::Int>::zeros([2, v], &device);
        let latent = ae.encode(
            vertices,
            classes,
            Tensor::<3>::ones([2, v, 1], &device),
            &batch,
        );
        assert_eq!(latent.dims(), [2, LATENT]);
        assert_eq!(ae.decode(latent).dims(), [2, 2024, 3]);
    }

    /// A few Adam steps on two fixed shapes (a 12-chart sphere squashed two
    /// ways) lower the CD between the decoded points and the shapes (to
    /// 0.58–0.65 of the first step's for seeds 0–7 here; 0.8 required).
    #[test]
    fn a_tiny_autoencoder_run_lowers_its_chamfer_distance() {
        use burn::optim::GradientsParams;
        let device = Device::flex().autodiff();
        let graph = MeshGraph::new(&ChartSphere::with(12, 0.25), 0);
        let filled = vec![Vec::new(); 2];
        let batch = BatchGraph::new(&graph, &filled, false, &device);
        let v = graph.vertices();
        let shapes: Vec<f32> = [[1.0f32, 0.4, 1.0], [0.5, 1.0, 0.5]]
            .iter()
            .flat_map(|s| {
                graph
                    .initial
                    .iter()
                    .flat_map(move |p| [p[0] * s[0], p[1] * s[1], p[2] * s[2]])
            })
            .collect();
        let vertices = Tensor::<3>::from_data(TensorData::new(shapes, [2, v, 3]), &device);
        let present = Tensor::<3>::ones([2, v, 1], &device);
        // Seeded under the process-wide lock: parallel tests draw from the
        // same global generator, and an unlocked init made this run depend
        // on which other tests ran beside it.
        let mut ae = activetouch_training::device::seeded(&device, 9, || tiny_autoencoder(&device));
        let mut optimizer =
            activetouch_training::run::adam(activetouch_training::run::ADAM_EPSILON);
        let mut losses = Vec::new();
        for _ in 0..20 {
            let classes = Tensor::<2, burn::tensor::Int>::zeros([2, v], &device);
            let decoded = ae.decode(ae.encode(vertices.clone(), classes, present.clone(), &batch));
            let loss = activetouch_training::chamfer::chamfer(decoded, vertices.clone()).mean();
            losses.push(loss.clone().into_scalar::<f32>());
            let grads = GradientsParams::from_grads(loss.backward(), &ae);
            ae = optimizer.step(1e-3, ae, grads);
        }
        assert!(
            losses[19] < 0.8 * losses[0],
            "CD {} → {}",
            losses[0],
            losses[19]
        );
    }

    #[test]
    fn an_objects_nearest_neighbour_is_itself() {
        let latents = vec![
            vec![0.0, 1.0],
            vec![0.1, 0.9],
            vec![5.0, 5.0],
            vec![0.05, 1.0],
        ];
        assert_eq!(nearest(&latents, 0, 3), vec![0, 3, 1]);
        assert_eq!(nearest(&latents, 2, 1), vec![2]);
        // Ties: the query comes first.
        let same = vec![vec![1.0], vec![1.0], vec![1.0]];
        assert_eq!(nearest(&same, 2, 3), vec![2, 0, 1]);
    }
}
