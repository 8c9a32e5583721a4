//! UOP-Net: a DGCNN backbone with a semantic head (stable / unstable per point) and an
//! instance-embedding head, as in the UOP reference code.
//!
//! Layout is channels-last throughout (`[batch, points, (k,) features]`), so each 1×1
//! convolution of the reference is a `Linear` on the last axis.

mod norm;

use burn::nn::{Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::leaky_relu;
use serde::{Deserialize, Serialize};

pub use norm::BatchNormLast;

/// The slope of every LeakyReLU in the reference DGCNN.
const LEAKY_SLOPE: f64 = 0.2;

/// Architecture hyper-parameters; stored in every checkpoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelConfig {
    /// Neighbours per point in each EdgeConv (reference: 40).
    pub k: usize,
    /// Width of the shared layer (reference: 1024).
    pub shared_dims: usize,
    /// Dimensions of the instance embedding (reference: 32).
    pub embedding_dims: usize,
    /// Weight of the newest batch in BatchNorm's running statistics (PyTorch's default 0.1).
    /// Short trainings want more: the statistics start at mean 0, variance 1, and a channel
    /// whose true variance is tiny stays mis-scaled in inference until `(1 − m)^steps` is small.
    #[serde(default = "default_bn_momentum")]
    pub bn_momentum: f64,
}

fn default_bn_momentum() -> f64 {
    0.1
}

impl Default for ModelConfig {
    fn default() -> Self {
        ModelConfig {
            k: 40,
            shared_dims: 1024,
            embedding_dims: 32,
            bn_momentum: default_bn_momentum(),
        }
    }
}

impl ModelConfig {
    pub fn init<B: Backend>(&self, device: &B::Device) -> UopNet<B> {
        let m = self.bn_momentum;
        UopNet {
            transform: TransformNet::new(m, device),
            edge1a: ConvBn::new(m, 6, 64, device),
            edge1b: ConvBn::new(m, 64, 64, device),
            edge2a: ConvBn::new(m, 128, 64, device),
            edge2b: ConvBn::new(m, 64, 64, device),
            edge3: ConvBn::new(m, 128, 64, device),
            shared: ConvBn::new(m, 192, self.shared_dims, device),
            seg1: ConvBn::new(m, self.shared_dims + 192, 512, device),
            seg2: ConvBn::new(m, 512, 256, device),
            semantic_hidden: ConvBn::new(m, 256, 128, device),
            semantic_out: LinearConfig::new(128, 2).init(device),
            instance_hidden: ConvBn::new(m, 256, 128, device),
            instance_out: LinearConfig::new(128, self.embedding_dims).init(device),
            k: self.k,
        }
    }
}

/// A 1×1 convolution (no bias: BatchNorm follows), BatchNorm and LeakyReLU(0.2).
#[derive(Module, Debug)]
pub struct ConvBn<B: Backend> {
    pub linear: Linear<B>,
    pub norm: BatchNormLast<B>,
}

impl<B: Backend> ConvBn<B> {
    pub fn new(momentum: f64, d_in: usize, d_out: usize, device: &B::Device) -> Self {
        ConvBn {
            linear: LinearConfig::new(d_in, d_out).with_bias(false).init(device),
            norm: BatchNormLast::new(d_out, momentum, device),
        }
    }

    pub fn forward<const D: usize>(&self, x: Tensor<B, D>) -> Tensor<B, D> {
        leaky_relu(self.norm.forward(self.linear.forward(x)), LEAKY_SLOPE)
    }
}

/// DGCNN's input transform: a 3×3 matrix predicted from the cloud's edge features, initialised
/// to the identity.
#[derive(Module, Debug)]
pub struct TransformNet<B: Backend> {
    pub conv1: ConvBn<B>,
    pub conv2: ConvBn<B>,
    pub conv3: ConvBn<B>,
    pub fc1: ConvBn<B>,
    pub fc2: ConvBn<B>,
    pub out: Linear<B>,
}

impl<B: Backend> TransformNet<B> {
    fn new(m: f64, device: &B::Device) -> Self {
        let mut out = LinearConfig::new(256, 9).init(device);
        out.weight = out.weight.map(|w| w.zeros_like());
        out.bias = out.bias.map(|b| {
            b.map(|t| {
                Tensor::from_data(
                    TensorData::new(vec![1.0f32, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0], [9]),
                    &t.device(),
                )
            })
        });
        TransformNet {
            conv1: ConvBn::new(m, 6, 64, device),
            conv2: ConvBn::new(m, 64, 128, device),
            conv3: ConvBn::new(m, 128, 1024, device),
            fc1: ConvBn::new(m, 1024, 512, device),
            fc2: ConvBn::new(m, 512, 256, device),
            out,
        }
    }

    /// `edges` `[b, n, k, 6]` → `[b, 3, 3]`.
    fn forward(&self, edges: Tensor<B, 4>) -> Tensor<B, 3> {
        let [b, n, _, _] = edges.dims();
        let x = self.conv2.forward(self.conv1.forward(edges));
        let x: Tensor<B, 3> = x.max_dim(2).reshape([b, n, 128]);
        let x = self.conv3.forward(x);
        let x: Tensor<B, 2> = x.max_dim(1).reshape([b, 1024]);
        let x = self.fc2.forward(self.fc1.forward(x));
        self.out.forward(x).reshape([b, 3, 3])
    }
}

#[derive(Module, Debug)]
pub struct UopNet<B: Backend> {
    pub transform: TransformNet<B>,
    pub edge1a: ConvBn<B>,
    pub edge1b: ConvBn<B>,
    pub edge2a: ConvBn<B>,
    pub edge2b: ConvBn<B>,
    pub edge3: ConvBn<B>,
    pub shared: ConvBn<B>,
    pub seg1: ConvBn<B>,
    pub seg2: ConvBn<B>,
    pub semantic_hidden: ConvBn<B>,
    pub semantic_out: Linear<B>,
    pub instance_hidden: ConvBn<B>,
    pub instance_out: Linear<B>,
    pub k: usize,
}

/// What the network says about each point.
#[derive(Debug, Clone)]
pub struct NetOutput<B: Backend> {
    /// `[b, n, 2]`: class 1 = stable (supports a stable plane).
    pub semantic_logits: Tensor<B, 3>,
    /// `[b, n, embedding_dims]`.
    pub embeddings: Tensor<B, 3>,
}

impl<B: Backend> UopNet<B> {
    /// `points` `[b, n, 3]` with `n > k`.
    pub fn forward(&self, points: Tensor<B, 3>) -> NetOutput<B> {
        let [b, n, _] = points.dims();
        let k = self.k.min(n);
        let t = self.transform.forward(edge_features(points.clone(), k));
        let x = points.matmul(t);

        let x1: Tensor<B, 3> = max_over_neighbours(
            self.edge1b
                .forward(self.edge1a.forward(edge_features(x, k))),
        );
        let x2 = max_over_neighbours(
            self.edge2b
                .forward(self.edge2a.forward(edge_features(x1.clone(), k))),
        );
        let x3 = max_over_neighbours(self.edge3.forward(edge_features(x2.clone(), k)));
        let local = Tensor::cat(vec![x1, x2, x3], 2);

        let global = self.shared.forward(local.clone()).max_dim(1);
        let width = global.dims()[2];
        let global = global.expand([b, n, width]);
        let x = self
            .seg2
            .forward(self.seg1.forward(Tensor::cat(vec![global, local], 2)));
        NetOutput {
            semantic_logits: self
                .semantic_out
                .forward(self.semantic_hidden.forward(x.clone())),
            embeddings: self.instance_out.forward(self.instance_hidden.forward(x)),
        }
    }
}

fn max_over_neighbours<B: Backend>(x: Tensor<B, 4>) -> Tensor<B, 3> {
    let [b, n, _, c] = x.dims();
    x.max_dim(2).reshape([b, n, c])
}

/// Indices (into the flattened `[b·n]` points) of each point's `k` nearest neighbours in
/// feature space, itself included, as the reference's `knn`. No gradient flows through them.
pub fn knn<B: Backend>(x: Tensor<B, 3>, k: usize) -> Tensor<B, 1, Int> {
    let x = x.detach();
    let [b, n, _] = x.dims();
    let device = x.device();
    let sq = x.clone().square().sum_dim(2);
    let inner = x.clone().matmul(x.swap_dims(1, 2));
    let neg_dist = inner.mul_scalar(2.0) - sq.clone() - sq.swap_dims(1, 2);
    let (_, idx) = neg_dist.topk_with_indices(k, 2);
    let offsets = Tensor::<B, 1, Int>::arange(0..b as i64, &device)
        .mul_scalar(n as i64)
        .reshape([b, 1, 1]);
    (idx + offsets).reshape([b * n * k])
}

/// DGCNN edge features `[x_j − x_i, x_i]` over the kNN graph: `[b, n, c]` → `[b, n, k, 2c]`.
pub fn edge_features<B: Backend>(x: Tensor<B, 3>, k: usize) -> Tensor<B, 4> {
    let [b, n, c] = x.dims();
    let idx = knn(x.clone(), k);
    let neighbours = x
        .clone()
        .reshape([b * n, c])
        .select(0, idx)
        .reshape([b, n, k, c]);
    let centre: Tensor<B, 4> = x.unsqueeze_dim::<4>(2).expand([b, n, k, c]);
    Tensor::cat(vec![neighbours - centre.clone(), centre], 3)
}
