//! UOP-Net: a DGCNN backbone with a semantic head (stable / unstable per point) and an
//! instance-embedding head, as in the UOP reference code.
//!
//! Layout is channels-last, and every layer runs on 2-D `[rows, features]` tensors (rows are
//! points, or point × neighbour edges), so each 1×1 convolution of the reference is one plain
//! matrix product.
//!
//! The forward pass computes what the reference's does, arranged to cost less:
//! - The first layer of each EdgeConv, on edge features `[x_j − x_i, x_i]`, is
//!   `x_j·W_a + x_i·(W_b − W_a)` with `W = [W_a; W_b]`: two products per point and a gather
//!   instead of a `[b, n, k, 2c]` tensor (the same parameters, so the same checkpoints).
//! - `seg1` on `[global, local]` is `global·W_g + local·W_l`, where `global·W_g` is one row per
//!   cloud instead of one per point.
//! - BatchNorm + LeakyReLU is one fused operation ([`ops::UopBackend`]); in inference
//!   BatchNorm's running statistics fold into a per-channel scale and shift.
//! - kNN picks each point's `k` nearest a block of rows at a time, by a selection, not a sort
//!   (on the CPU, `flex_ops`); the max over neighbours keeps where each maximum came from for
//!   its backward step.

mod autodiff_ops;
pub mod completion;
mod flex_ops;
mod norm;
pub mod ops;
pub mod upright;

use burn::nn::{Linear, LinearConfig};
use burn::prelude::*;
use serde::{Deserialize, Serialize};

pub use completion::CompletionNet;
pub use norm::BatchNormLast;
pub use ops::UopBackend;
pub use upright::UprightNet;

/// The slope of every LeakyReLU in the reference DGCNN.
const LEAKY_SLOPE: f64 = 0.2;

/// Which network a configuration builds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Arch {
    /// UOP-Net: stable points and their plane instances (every checkpoint before this field).
    #[default]
    UopNet,
    /// Upright-Net: the points of the object's natural base ([`upright`]).
    UprightNet,
    /// Point-cloud completion (PCN, [`completion`]): the whole surface from a partial view.
    Completion,
}

impl Arch {
    /// The name `uop train --arch` takes and errors print.
    pub fn name(self) -> &'static str {
        match self {
            Arch::UopNet => "uop-net",
            Arch::UprightNet => "upright-net",
            Arch::Completion => "completion",
        }
    }
}

/// Architecture hyper-parameters; stored in every checkpoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelConfig {
    /// The network; UOP-Net in checkpoints written before other architectures existed.
    #[serde(default)]
    pub arch: Arch,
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
    /// Upright-Net only: the width of its self-attention layers (its paper does not state it).
    #[serde(default = "default_attention_dims")]
    pub attention_dims: usize,
    /// Completion only: points of the completed cloud.
    #[serde(default = "default_completion_points")]
    pub completion_points: usize,
}

fn default_completion_points() -> usize {
    512
}

fn default_bn_momentum() -> f64 {
    0.1
}

fn default_attention_dims() -> usize {
    128
}

impl Default for ModelConfig {
    fn default() -> Self {
        ModelConfig {
            arch: Arch::UopNet,
            k: 40,
            shared_dims: 1024,
            embedding_dims: 32,
            bn_momentum: default_bn_momentum(),
            attention_dims: default_attention_dims(),
            completion_points: default_completion_points(),
        }
    }
}

impl ModelConfig {
    /// A freshly initialised UOP-Net of this configuration (see `train::init_model` for a
    /// seeded one).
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
    /// `[d_in, d_out]` weights, no bias.
    pub linear: Linear<B>,
    /// Normalisation of the `d_out` outputs.
    pub norm: BatchNormLast<B>,
}

impl<B: Backend> ConvBn<B> {
    /// A layer from `d_in` to `d_out` features; `momentum` of BatchNorm's running statistics.
    pub fn new(momentum: f64, d_in: usize, d_out: usize, device: &B::Device) -> Self {
        ConvBn {
            linear: LinearConfig::new(d_in, d_out).with_bias(false).init(device),
            norm: BatchNormLast::new(d_out, momentum, device),
        }
    }
}

impl<B: UopBackend> ConvBn<B> {
    /// `[rows, d_in]` → `[rows, d_out]`.
    pub fn forward(&self, x: Tensor<B, 2>) -> Tensor<B, 2> {
        self.norm.forward_act(x.matmul(self.linear.weight.val()))
    }

    /// The first layer of an EdgeConv: on the edge features `[x_j − x_i, x_i]` of every point
    /// `i` and each of its neighbours `j` (`idx`, `k` per point, point after point), from
    /// per-point features `x` `[points, c]` (`d_in = 2c`); `[points · k, d_out]`.
    pub fn forward_edges(&self, x: Tensor<B, 2>, idx: Tensor<B, 1, Int>, k: usize) -> Tensor<B, 2> {
        let c = x.dims()[1];
        let w = self.linear.weight.val();
        let [d_in, d_out] = w.dims();
        assert_eq!(d_in, 2 * c, "edge features are twice the point features");
        let w_a = w.clone().slice([0..c, 0..d_out]);
        let w_b = w.slice([c..2 * c, 0..d_out]);
        let neighbour = x.clone().matmul(w_a.clone());
        let centre = x.matmul(w_b - w_a);
        self.norm.forward_edges_act(neighbour, centre, idx, k)
    }

    /// `[global, local]` through this layer, where `global` `[b, g]` is one row per cloud
    /// shared by its `local.dims()[0] / b` points `[b · n, l]`, and `d_in = g + l`; the
    /// global half of the product is taken once per cloud.
    pub fn forward_global_local(&self, global: Tensor<B, 2>, local: Tensor<B, 2>) -> Tensor<B, 2> {
        let [b, g] = global.dims();
        let [rows, l] = local.dims();
        let w = self.linear.weight.val();
        let [d_in, d_out] = w.dims();
        assert_eq!(d_in, g + l, "global and local features make the input");
        let w_g = w.clone().slice([0..g, 0..d_out]);
        let w_l = w.slice([g..g + l, 0..d_out]);
        let per_cloud = global.matmul(w_g);
        let per_point = local.matmul(w_l);
        // The fused edge operation with each "edge" a point of the cloud and its "centre" the
        // cloud's row: point r gathers its own row, cloud r / n adds its global term.
        let device = per_point.device();
        let own = Tensor::<B, 1, Int>::arange(0..rows as i64, &device);
        self.norm
            .forward_edges_act(per_point, per_cloud, own, rows / b.max(1))
    }
}

/// DGCNN's input transform: a 3×3 matrix predicted from the cloud's edge features, initialised
/// to the identity.
#[derive(Module, Debug)]
pub struct TransformNet<B: Backend> {
    /// Edge features (6) → 64.
    pub conv1: ConvBn<B>,
    /// 64 → 128, then max over neighbours.
    pub conv2: ConvBn<B>,
    /// 128 → 1024, then max over points.
    pub conv3: ConvBn<B>,
    /// 1024 → 512.
    pub fc1: ConvBn<B>,
    /// 512 → 256.
    pub fc2: ConvBn<B>,
    /// 256 → 9, the matrix row by row.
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
}

impl<B: UopBackend> TransformNet<B> {
    /// `points` `[b·n, 3]` of `b` clouds and their kNN `idx` → `[b, 3, 3]`.
    fn forward(
        &self,
        points: Tensor<B, 2>,
        idx: Tensor<B, 1, Int>,
        b: usize,
        k: usize,
    ) -> Tensor<B, 3> {
        let rows = points.dims()[0];
        let x = self.conv2.forward(self.conv1.forward_edges(points, idx, k));
        let x = max_over_rows(x, rows, k);
        let x = max_over_rows(self.conv3.forward(x), b, rows / b);
        let x = self.fc2.forward(self.fc1.forward(x));
        self.out.forward(x).reshape([b, 3, 3])
    }
}

/// UOP-Net; the field names are the checkpoint's tensor names.
#[derive(Module, Debug)]
pub struct UopNet<B: Backend> {
    /// The input transform.
    pub transform: TransformNet<B>,
    /// EdgeConv 1, first layer (edge features of the transformed points → 64).
    pub edge1a: ConvBn<B>,
    /// EdgeConv 1, second layer (64 → 64).
    pub edge1b: ConvBn<B>,
    /// EdgeConv 2, first layer (edge features of EdgeConv 1's output → 64).
    pub edge2a: ConvBn<B>,
    /// EdgeConv 2, second layer (64 → 64).
    pub edge2b: ConvBn<B>,
    /// EdgeConv 3 (edge features of EdgeConv 2's output → 64).
    pub edge3: ConvBn<B>,
    /// The shared layer (192 local features → `shared_dims`), max-pooled over the cloud.
    pub shared: ConvBn<B>,
    /// `[global, local]` → 512.
    pub seg1: ConvBn<B>,
    /// 512 → 256.
    pub seg2: ConvBn<B>,
    /// Semantic head, hidden layer (256 → 128).
    pub semantic_hidden: ConvBn<B>,
    /// Semantic head, logits (128 → 2).
    pub semantic_out: Linear<B>,
    /// Instance head, hidden layer (256 → 128).
    pub instance_hidden: ConvBn<B>,
    /// Instance head, embedding (128 → `embedding_dims`).
    pub instance_out: Linear<B>,
    /// Neighbours per point.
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

impl<B: UopBackend> UopNet<B> {
    /// `points` `[b, n, 3]` with `n > k`.
    pub fn forward(&self, points: Tensor<B, 3>) -> NetOutput<B> {
        let [b, n, _] = points.dims();
        let rows = b * n;
        let k = self.k.min(n);
        let t = self.transform.forward(
            points.clone().reshape([rows, 3]),
            knn(points.clone(), k),
            b,
            k,
        );
        let x = points.matmul(t);

        let local = edge_blocks(
            x.reshape([rows, 3]),
            [b, n, k],
            [
                &self.edge1a,
                &self.edge1b,
                &self.edge2a,
                &self.edge2b,
                &self.edge3,
            ],
        );

        let shared = self.shared.forward(local.clone());
        let global = max_over_rows(shared, b, n);
        let x = self
            .seg2
            .forward(self.seg1.forward_global_local(global, local));
        let head = |hidden: &ConvBn<B>, out: &Linear<B>, x: Tensor<B, 2>| {
            let y = out.forward(hidden.forward(x));
            let d = y.dims()[1];
            y.reshape([b, n, d])
        };
        NetOutput {
            semantic_logits: head(&self.semantic_hidden, &self.semantic_out, x.clone()),
            embeddings: head(&self.instance_hidden, &self.instance_out, x),
        }
    }
}

/// A network the trainer builds from a [`ModelConfig`] and stores in checkpoints.
pub trait Network<B: Backend>: Module<B> {
    /// The architecture this type is.
    const ARCH: Arch;
    /// A freshly initialised network of `cfg`.
    fn fresh(cfg: &ModelConfig, device: &B::Device) -> Self;
}

impl<B: Backend> Network<B> for UopNet<B> {
    const ARCH: Arch = Arch::UopNet;
    fn fresh(cfg: &ModelConfig, device: &B::Device) -> Self {
        cfg.init(device)
    }
}

impl<B: Backend> Network<B> for UprightNet<B> {
    const ARCH: Arch = Arch::UprightNet;
    fn fresh(cfg: &ModelConfig, device: &B::Device) -> Self {
        cfg.init_upright(device)
    }
}

impl<B: Backend> Network<B> for CompletionNet<B> {
    const ARCH: Arch = Arch::Completion;
    fn fresh(cfg: &ModelConfig, device: &B::Device) -> Self {
        cfg.init_completion(device)
    }
}

/// The three EdgeConv blocks UOP-Net and Upright-Net both start with, on `x` `[b · n, 3]`
/// (`layers`: the first block's two layers, the second's two, the third's one); the three
/// blocks' outputs side by side, `[b · n, 192]`.
pub(crate) fn edge_blocks<B: UopBackend>(
    x: Tensor<B, 2>,
    bnk: [usize; 3],
    [e1a, e1b, e2a, e2b, e3]: [&ConvBn<B>; 5],
) -> Tensor<B, 2> {
    let x1 = edge_conv(x, bnk, e1a, Some(e1b));
    let x2 = edge_conv(x1.clone(), bnk, e2a, Some(e2b));
    let x3 = edge_conv(x2.clone(), bnk, e3, None);
    Tensor::cat(vec![x1, x2, x3], 1)
}

/// One EdgeConv block on `x` `[b · n, c]` (`bnk`: clouds, points, neighbours): the kNN graph
/// in feature space, the edge layer `first`, optionally a second layer, the max over each
/// point's neighbours; `[b · n, d_out]`.
fn edge_conv<B: UopBackend>(
    x: Tensor<B, 2>,
    [b, n, k]: [usize; 3],
    first: &ConvBn<B>,
    second: Option<&ConvBn<B>>,
) -> Tensor<B, 2> {
    let c = x.dims()[1];
    let idx = knn(x.clone().reshape([b, n, c]), k);
    let e = first.forward_edges(x, idx, k);
    let e = match second {
        Some(layer) => layer.forward(e),
        None => e,
    };
    max_over_rows(e, b * n, k)
}

/// `[groups · k, c]` rows → `[groups, c]`, the maximum over each group of `k` (a point's
/// edges, a cloud's points).
pub(crate) fn max_over_rows<B: UopBackend>(
    x: Tensor<B, 2>,
    groups: usize,
    k: usize,
) -> Tensor<B, 2> {
    debug_assert_eq!(x.dims()[0], groups * k);
    Tensor::from_primitive(burn::tensor::TensorPrimitive::Float(B::max_over_rows(
        x.into_primitive().tensor(),
        k,
    )))
}

/// Indices (into the flattened `[b·n]` points) of each point's `k` nearest neighbours in
/// feature space, itself included, as the reference's `knn`; `[b·n·k]`, point after point, in
/// no particular order within a point. No gradient flows through them.
pub fn knn<B: UopBackend>(x: Tensor<B, 3>, k: usize) -> Tensor<B, 1, Int> {
    Tensor::from_primitive(B::knn(x.into_primitive().tensor(), k))
}
