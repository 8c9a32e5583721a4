//! Upright-Net (Pang et al., CVPR 2022), on the trainer's layers: per point, whether it is on
//! the object's natural base.
//!
//! Its paper gives the layers, not every width; the choices here, kept in the checkpoint's
//! `ModelConfig`:
//! - three EdgeConv layers as UOP-Net's (64, 64, 64 channels; no input transform, which
//!   Upright-Net does not have);
//! - their 192 features projected to `attention_dims` (128), then four stacked single-head
//!   scaled-dot-product self-attention layers over the cloud's points, each added to its input
//!   (the residual connection);
//! - the four layers' outputs concatenated, an MLP to `shared_dims` and a max over the points:
//!   the global feature, joined back to every point's local features (EdgeConv and attention);
//! - a per-point head 256 → 128 → 2 logits (class 1: base).

use burn::nn::{Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::softmax;

use super::{edge_blocks, ConvBn, ModelConfig, UopBackend};

/// Stacked self-attention layers of Upright-Net.
pub const ATTENTION_LAYERS: usize = 4;

/// One scaled-dot-product self-attention layer over a cloud's points, with its residual.
#[derive(Module, Debug)]
pub struct SelfAttention<B: Backend> {
    /// Queries.
    pub query: Linear<B>,
    /// Keys.
    pub key: Linear<B>,
    /// Values.
    pub value: Linear<B>,
}

impl<B: Backend> SelfAttention<B> {
    fn new(d: usize, device: &B::Device) -> Self {
        let lin = || LinearConfig::new(d, d).with_bias(false).init(device);
        SelfAttention {
            query: lin(),
            key: lin(),
            value: lin(),
        }
    }

    /// `x` `[b, n, d]` → `x + softmax(Q Kᵀ / √d) V`.
    fn forward(&self, x: Tensor<B, 3>) -> Tensor<B, 3> {
        let d = x.dims()[2];
        let q = self.query.forward(x.clone());
        let k = self.key.forward(x.clone());
        let v = self.value.forward(x.clone());
        let weights = softmax(q.matmul(k.swap_dims(1, 2)).div_scalar((d as f64).sqrt()), 2);
        x + weights.matmul(v)
    }
}

/// Upright-Net; the field names are the checkpoint's tensor names.
#[derive(Module, Debug)]
pub struct UprightNet<B: Backend> {
    /// EdgeConv 1, first layer (edge features of the points → 64).
    pub edge1a: ConvBn<B>,
    /// EdgeConv 1, second layer (64 → 64).
    pub edge1b: ConvBn<B>,
    /// EdgeConv 2, first layer (edge features of EdgeConv 1's output → 64).
    pub edge2a: ConvBn<B>,
    /// EdgeConv 2, second layer (64 → 64).
    pub edge2b: ConvBn<B>,
    /// EdgeConv 3 (edge features of EdgeConv 2's output → 64).
    pub edge3: ConvBn<B>,
    /// The 192 EdgeConv features → the attention's width.
    pub project: ConvBn<B>,
    /// The stacked self-attention layers.
    pub attention: Vec<SelfAttention<B>>,
    /// The attention layers' concatenated outputs → `shared_dims`, max-pooled over the cloud.
    pub shared: ConvBn<B>,
    /// `[global, local]` → 256.
    pub head1: ConvBn<B>,
    /// 256 → 128.
    pub head2: ConvBn<B>,
    /// 128 → 2 logits (class 1: on the base).
    pub out: Linear<B>,
    /// Neighbours per point.
    pub k: usize,
}

impl ModelConfig {
    /// A freshly initialised Upright-Net of this configuration.
    pub fn init_upright<B: Backend>(&self, device: &B::Device) -> UprightNet<B> {
        let m = self.bn_momentum;
        let d = self.attention_dims;
        let local = 192 + ATTENTION_LAYERS * d;
        UprightNet {
            edge1a: ConvBn::new(m, 6, 64, device),
            edge1b: ConvBn::new(m, 64, 64, device),
            edge2a: ConvBn::new(m, 128, 64, device),
            edge2b: ConvBn::new(m, 64, 64, device),
            edge3: ConvBn::new(m, 128, 64, device),
            project: ConvBn::new(m, 192, d, device),
            attention: (0..ATTENTION_LAYERS)
                .map(|_| SelfAttention::new(d, device))
                .collect(),
            shared: ConvBn::new(m, ATTENTION_LAYERS * d, self.shared_dims, device),
            head1: ConvBn::new(m, self.shared_dims + local, 256, device),
            head2: ConvBn::new(m, 256, 128, device),
            out: LinearConfig::new(128, 2).init(device),
            k: self.k,
        }
    }
}

impl<B: UopBackend> UprightNet<B> {
    /// `points` `[b, n, 3]` with `n > k` → base logits `[b, n, 2]`.
    pub fn forward(&self, points: Tensor<B, 3>) -> Tensor<B, 3> {
        let [b, n, _] = points.dims();
        let rows = b * n;
        let k = self.k.min(n);
        let edges = edge_blocks(
            points.reshape([rows, 3]),
            [b, n, k],
            [
                &self.edge1a,
                &self.edge1b,
                &self.edge2a,
                &self.edge2b,
                &self.edge3,
            ],
        );

        let mut h = self.project.forward(edges.clone());
        let d = h.dims()[1];
        let mut stacked = Vec::with_capacity(self.attention.len());
        for layer in &self.attention {
            h = layer.forward(h.reshape([b, n, d])).reshape([rows, d]);
            stacked.push(h.clone());
        }
        let attended = Tensor::cat(stacked, 1);
        let shared = self.shared.forward(attended.clone());
        let global = super::max_over_rows(shared, b, n);
        let local = Tensor::cat(vec![edges, attended], 1);
        let x = self
            .head2
            .forward(self.head1.forward_global_local(global, local));
        self.out.forward(x).reshape([b, n, 2])
    }
}
