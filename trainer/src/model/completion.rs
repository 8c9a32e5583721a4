//! Point-cloud completion for CHSA on a completed cloud (the paper's Table III used PoinTr; the
//! issue allows any network of that family trained here). This is PCN (Yuan et al., 3DV 2018):
//! its two-stage PointNet encoder and its fully connected coarse decoder, without the folding
//! stage that refines the coarse cloud. The hull CHSA takes does not need the fine detail
//! folding adds, and the coarse decoder alone is a fraction of the cost.
//!
//! Encoder: a shared MLP 3 → 128 → 256 per point, max over the cloud, that global feature
//! joined back to each point, a shared MLP 512 → 512 → `shared_dims`, max over the cloud.
//! Decoder: `shared_dims` → 1024 → `completion_points` × 3 coordinates, in the input cloud's
//! normalised frame.

use burn::nn::{Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::relu;

use super::{ConvBn, ModelConfig, UopBackend};

/// Width of the decoder's hidden layer.
const DECODER_HIDDEN: usize = 1024;

/// The completion network; the field names are the checkpoint's tensor names.
#[derive(Module, Debug)]
pub struct CompletionNet<B: Backend> {
    /// Per point, 3 → 128.
    pub point1: ConvBn<B>,
    /// Per point, 128 → 256, then max over the cloud.
    pub point2: ConvBn<B>,
    /// `[global 256, local 256]` → 512.
    pub joined1: ConvBn<B>,
    /// 512 → `shared_dims`, then max over the cloud: the shape's code.
    pub joined2: ConvBn<B>,
    /// The code → the decoder's hidden layer.
    pub decode1: Linear<B>,
    /// The hidden layer → `points` × 3 coordinates.
    pub decode2: Linear<B>,
    /// Points of the completed cloud.
    pub points: usize,
}

impl ModelConfig {
    /// A freshly initialised completion network of this configuration.
    pub fn init_completion<B: Backend>(&self, device: &B::Device) -> CompletionNet<B> {
        let m = self.bn_momentum;
        CompletionNet {
            point1: ConvBn::new(m, 3, 128, device),
            point2: ConvBn::new(m, 128, 256, device),
            joined1: ConvBn::new(m, 512, 512, device),
            joined2: ConvBn::new(m, 512, self.shared_dims, device),
            decode1: LinearConfig::new(self.shared_dims, DECODER_HIDDEN).init(device),
            decode2: LinearConfig::new(DECODER_HIDDEN, 3 * self.completion_points).init(device),
            points: self.completion_points,
        }
    }
}

/// The maximum of `x` `[b · n, c]` over each cloud's `n` rows: `[b, c]`.
fn max_over_cloud<B: Backend>(x: Tensor<B, 2>, b: usize) -> Tensor<B, 2> {
    let [rows, c] = x.dims();
    x.reshape([b, rows / b.max(1), c])
        .max_dim(1)
        .reshape([b, c])
}

impl<B: UopBackend> CompletionNet<B> {
    /// `points` `[b, n, 3]` → the completed clouds `[b, points, 3]`, same frame.
    pub fn forward(&self, points: Tensor<B, 3>) -> Tensor<B, 3> {
        let [b, n, _] = points.dims();
        let local = self
            .point2
            .forward(self.point1.forward(points.reshape([b * n, 3])));
        let global = max_over_cloud(local.clone(), b);
        let joined = self
            .joined2
            .forward(self.joined1.forward_global_local(global, local));
        let code = max_over_cloud(joined, b);
        let hidden = relu(self.decode1.forward(code));
        self.decode2.forward(hidden).reshape([b, self.points, 3])
    }
}
