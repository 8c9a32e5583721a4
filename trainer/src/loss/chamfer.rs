//! The Chamfer distance between point clouds, the completion network's loss and its reported
//! error. As PCN defines it: the mean distance from each point of one cloud to the nearest of
//! the other, both ways, summed (distances, not their squares).

use burn::prelude::*;

/// Keeps the square root's gradient finite where two points coincide.
const DIST_EPS: f64 = 1e-12;

/// Squared distances `[b, m, t]` between every point of `a` `[b, m, 3]` and of `b` `[b, t, 3]`.
fn squared_distances<B: Backend>(a: Tensor<B, 3>, b: Tensor<B, 3>) -> Tensor<B, 3> {
    let aa = a.clone().square().sum_dim(2);
    let bb = b.clone().square().sum_dim(2).swap_dims(1, 2);
    (aa + bb - a.matmul(b.swap_dims(1, 2)).mul_scalar(2.0)).clamp_min(0.0)
}

/// The Chamfer distance of each pair of clouds `a[i]`, `b[i]`: `[batch]`.
pub fn chamfer_per_cloud<B: Backend>(a: Tensor<B, 3>, b: Tensor<B, 3>) -> Tensor<B, 1> {
    let batch = a.dims()[0];
    let d = squared_distances(a, b).add_scalar(DIST_EPS).sqrt();
    let forward: Tensor<B, 1> = d.clone().min_dim(2).mean_dim(1).reshape([batch]);
    let backward: Tensor<B, 1> = d.min_dim(1).mean_dim(2).reshape([batch]);
    forward + backward
}

/// The batch's mean Chamfer distance.
pub fn chamfer<B: Backend>(a: Tensor<B, 3>, b: Tensor<B, 3>) -> Tensor<B, 1> {
    chamfer_per_cloud(a, b).mean()
}
