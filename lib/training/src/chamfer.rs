//! The differentiable Chamfer distance of assets/paper.md §7 between batches of point
//! sets: mean over a of the squared distance to the nearest b, plus the
//! reverse. Pairwise squared distances come from one batched matmul
//! (|a|² + |b|² − 2 a·bᵀ, clamped at 0), reduced by min along each side;
//! batches are split so the distance matrix stays under a memory bound.

use burn::tensor::Tensor;

/// Most pairwise distances held at once (floats): 64 M = 256 MB.
const MAX_PAIRS: usize = 64 << 20;

/// Chamfer distance per batch element: `a` is [B, N, 3], `b` is [B, M, 3];
/// the result is [B].
pub fn chamfer(a: Tensor<3>, b: Tensor<3>) -> Tensor<1> {
    let [batch, n, _] = a.dims();
    let [_, m, _] = b.dims();
    let per_chunk = (MAX_PAIRS / (n * m).max(1)).clamp(1, batch);
    let mut parts = Vec::new();
    let mut start = 0;
    while start < batch {
        let len = per_chunk.min(batch - start);
        parts.push(chamfer_chunk(
            a.clone().narrow(0, start, len),
            b.clone().narrow(0, start, len),
        ));
        start += len;
    }
    Tensor::cat(parts, 0)
}

fn chamfer_chunk(a: Tensor<3>, b: Tensor<3>) -> Tensor<1> {
    let [batch, _, _] = a.dims();
    let a2 = a.clone().powf_scalar(2.0).sum_dim(2); // [B, N, 1]
    let b2 = b.clone().powf_scalar(2.0).sum_dim(2).swap_dims(1, 2); // [B, 1, M]
    let ab = a.matmul(b.swap_dims(1, 2)); // [B, N, M]
    let d = (a2 + b2 - ab.mul_scalar(2.0)).clamp_min(0.0);
    let a_to_b = d.clone().min_dim(2).mean_dim(1); // [B, 1, 1]
    let b_to_a = d.min_dim(1).mean_dim(2); // [B, 1, 1]
    (a_to_b + b_to_a).reshape([batch])
}
