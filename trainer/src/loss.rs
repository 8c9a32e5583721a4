//! Training loss: 10 × semantic cross-entropy + 1 × discriminative loss on the embeddings
//! (De Brabandere et al. 2017, as used by the UOP reference code).

use burn::prelude::*;
use burn::tensor::activation::log_softmax;
use serde::{Deserialize, Serialize};

pub mod chamfer;
pub mod upright;
pub use chamfer::{chamfer, chamfer_per_cloud};
pub use upright::{upright_loss, BaseTargets, UprightLossConfig};

/// Weights and margins; defaults are the paper's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LossConfig {
    /// Weight of the semantic (stable / not stable) cross-entropy.
    pub semantic_weight: f64,
    /// Weight of the discriminative instance loss.
    pub instance_weight: f64,
    /// Pull margin δ_v.
    pub delta_v: f64,
    /// Push margin δ_d (cluster centres are pushed 2·δ_d apart).
    pub delta_d: f64,
    /// Weight of the pull (variance) term.
    pub var_weight: f64,
    /// Weight of the push (distance) term.
    pub dist_weight: f64,
    /// Weight of the regulariser that keeps cluster centres near the origin.
    pub reg_weight: f64,
    /// Upright-Net's weights (that architecture uses these instead of the ones above).
    #[serde(default)]
    pub upright: UprightLossConfig,
}

impl Default for LossConfig {
    fn default() -> Self {
        LossConfig {
            semantic_weight: 10.0,
            instance_weight: 1.0,
            delta_v: 0.5,
            delta_d: 1.5,
            var_weight: 1.0,
            dist_weight: 1.0,
            reg_weight: 0.001,
            upright: UprightLossConfig::default(),
        }
    }
}

/// Keeps the gradient of a Euclidean norm finite where the vector is zero (a one-point instance
/// sits exactly on its mean).
const NORM_EPS: f64 = 1e-12;

/// Per-cloud instance bookkeeping, built on the host from the labels: padded to the largest
/// instance count `c` of the batch.
#[derive(Debug, Clone)]
pub struct InstanceTargets<B: Backend> {
    /// `[b, n, c]` one-hot membership (rows of unlabelled points are zero).
    pub membership: Tensor<B, 3>,
    /// `[b, c, 1]`: 1 / points of the instance (0 for padding).
    pub inv_counts: Tensor<B, 3>,
    /// `[b, n]`: 1 / (points of the point's instance × instances of its cloud), 0 if none.
    pub var_weights: Tensor<B, 2>,
    /// `[b, c, c]`: 1 / (C (C − 1)) for distinct real pairs.
    pub pair_weights: Tensor<B, 3>,
    /// `[b, c]`: 1 / C for real instances.
    pub reg_weights: Tensor<B, 2>,
}

impl<B: Backend> InstanceTargets<B> {
    /// `instances[cloud][point]`: instance index ≥ 0, or negative for points in no instance
    /// (they take no part in the discriminative loss). Indices need not be contiguous.
    pub fn new(instances: &[Vec<i32>], device: &B::Device) -> Self {
        let b = instances.len();
        let n = instances.first().map_or(0, Vec::len);
        // Map each cloud's labels to 0..C in order of first appearance.
        let mut dense: Vec<Vec<Option<usize>>> = Vec::with_capacity(b);
        let mut counts: Vec<Vec<usize>> = Vec::with_capacity(b);
        for cloud in instances {
            let mut ids: Vec<i32> = Vec::new();
            let mut cnt: Vec<usize> = Vec::new();
            let d = cloud
                .iter()
                .map(|&l| {
                    (l >= 0).then(|| {
                        let j = ids.iter().position(|&x| x == l).unwrap_or_else(|| {
                            ids.push(l);
                            cnt.push(0);
                            ids.len() - 1
                        });
                        cnt[j] += 1;
                        j
                    })
                })
                .collect();
            dense.push(d);
            counts.push(cnt);
        }
        let c = counts.iter().map(Vec::len).max().unwrap_or(0).max(1);
        let mut membership = vec![0f32; b * n * c];
        let mut inv_counts = vec![0f32; b * c];
        let mut var_weights = vec![0f32; b * n];
        let mut pair_weights = vec![0f32; b * c * c];
        let mut reg_weights = vec![0f32; b * c];
        for (bi, (d, cnt)) in dense.iter().zip(&counts).enumerate() {
            let cc = cnt.len();
            for (j, &m) in cnt.iter().enumerate() {
                inv_counts[bi * c + j] = 1.0 / m as f32;
                reg_weights[bi * c + j] = 1.0 / cc as f32;
                for j2 in 0..cc {
                    if j2 != j {
                        pair_weights[(bi * c + j) * c + j2] = 1.0 / (cc * (cc - 1)) as f32;
                    }
                }
            }
            for (i, slot) in d.iter().enumerate() {
                if let Some(j) = *slot {
                    membership[(bi * n + i) * c + j] = 1.0;
                    var_weights[bi * n + i] = 1.0 / (cnt[j] * cc) as f32;
                }
            }
        }
        let t3 =
            |v: Vec<f32>, s: [usize; 3]| Tensor::<B, 3>::from_data(TensorData::new(v, s), device);
        let t2 =
            |v: Vec<f32>, s: [usize; 2]| Tensor::<B, 2>::from_data(TensorData::new(v, s), device);
        InstanceTargets {
            membership: t3(membership, [b, n, c]),
            inv_counts: t3(inv_counts, [b, c, 1]),
            var_weights: t2(var_weights, [b, n]),
            pair_weights: t3(pair_weights, [b, c, c]),
            reg_weights: t2(reg_weights, [b, c]),
        }
    }
}

fn norm_last<B: Backend, const D: usize, const D2: usize>(x: Tensor<B, D>) -> Tensor<B, D2> {
    let dims = x.dims();
    let mut out = [0usize; D2];
    out.copy_from_slice(&dims[..D2]);
    x.square()
        .sum_dim(D - 1)
        .add_scalar(NORM_EPS)
        .sqrt()
        .reshape(out)
}

/// The three terms of the discriminative loss, each averaged over the batch's clouds.
#[derive(Debug, Clone)]
pub struct DiscriminativeTerms<B: Backend> {
    /// Pull term: members farther than δ_v from their instance's mean.
    pub var: Tensor<B, 1>,
    /// Push term: instance means closer than 2·δ_d.
    pub dist: Tensor<B, 1>,
    /// Regulariser: the norms of the instance means.
    pub reg: Tensor<B, 1>,
}

/// `embeddings` `[b, n, e]`.
pub fn discriminative_terms<B: Backend>(
    embeddings: Tensor<B, 3>,
    t: &InstanceTargets<B>,
    cfg: &LossConfig,
) -> DiscriminativeTerms<B> {
    let [b, n, e] = embeddings.dims();
    let c = t.inv_counts.dims()[1];
    let batch = b as f64;
    // Instance means [b, c, e].
    let means = t
        .membership
        .clone()
        .swap_dims(1, 2)
        .matmul(embeddings.clone())
        .mul(t.inv_counts.clone());
    // Each point's own instance mean [b, n, e] (zero for unlabelled points, whose weight is 0).
    let own = t.membership.clone().matmul(means.clone());
    let pull: Tensor<B, 2> = norm_last(embeddings - own);
    let var = (pull.sub_scalar(cfg.delta_v).clamp_min(0.0).square() * t.var_weights.clone())
        .sum()
        .div_scalar(batch);

    let diff = means.clone().unsqueeze_dim::<4>(2).expand([b, c, c, e])
        - means.clone().unsqueeze_dim::<4>(1).expand([b, c, c, e]);
    let apart: Tensor<B, 3> = norm_last(diff);
    let dist = ((apart.neg().add_scalar(2.0 * cfg.delta_d))
        .clamp_min(0.0)
        .square()
        * t.pair_weights.clone())
    .sum()
    .div_scalar(batch);

    let size: Tensor<B, 2> = norm_last(means);
    let reg = (size * t.reg_weights.clone()).sum().div_scalar(batch);
    let _ = n;
    DiscriminativeTerms { var, dist, reg }
}

/// The weighted sum of the three discriminative terms.
pub fn discriminative_loss<B: Backend>(
    embeddings: Tensor<B, 3>,
    t: &InstanceTargets<B>,
    cfg: &LossConfig,
) -> Tensor<B, 1> {
    let d = discriminative_terms(embeddings, t, cfg);
    d.var.mul_scalar(cfg.var_weight)
        + d.dist.mul_scalar(cfg.dist_weight)
        + d.reg.mul_scalar(cfg.reg_weight)
}

/// Mean cross-entropy; `targets` `[b, n, 2]` one-hot.
pub fn semantic_cross_entropy<B: Backend>(
    logits: Tensor<B, 3>,
    targets: Tensor<B, 3>,
) -> Tensor<B, 1> {
    let [b, n, _] = logits.dims();
    (log_softmax(logits, 2) * targets)
        .sum()
        .neg()
        .div_scalar((b * n) as f64)
}

/// One-hot `[b, n, 2]` of the stable labels.
pub fn one_hot_stable<B: Backend>(stable: &[Vec<bool>], device: &B::Device) -> Tensor<B, 3> {
    let b = stable.len();
    let n = stable.first().map_or(0, Vec::len);
    let mut v = vec![0f32; b * n * 2];
    for (bi, cloud) in stable.iter().enumerate() {
        for (i, &s) in cloud.iter().enumerate() {
            v[(bi * n + i) * 2 + usize::from(s)] = 1.0;
        }
    }
    Tensor::from_data(TensorData::new(v, [b, n, 2]), device)
}

/// The losses of one batch.
#[derive(Debug, Clone)]
pub struct Losses<B: Backend> {
    /// `semantic_weight` × semantic + `instance_weight` × instance.
    pub total: Tensor<B, 1>,
    /// The semantic cross-entropy, unweighted.
    pub semantic: Tensor<B, 1>,
    /// The discriminative loss, unweighted.
    pub instance: Tensor<B, 1>,
}

/// Both losses of a batch from the network's two heads and the host-built targets.
pub fn total_loss<B: Backend>(
    logits: Tensor<B, 3>,
    embeddings: Tensor<B, 3>,
    semantic_targets: Tensor<B, 3>,
    instances: &InstanceTargets<B>,
    cfg: &LossConfig,
) -> Losses<B> {
    let semantic = semantic_cross_entropy(logits, semantic_targets);
    let instance = discriminative_loss(embeddings, instances, cfg);
    Losses {
        total: semantic.clone().mul_scalar(cfg.semantic_weight)
            + instance.clone().mul_scalar(cfg.instance_weight),
        semantic,
        instance,
    }
}
