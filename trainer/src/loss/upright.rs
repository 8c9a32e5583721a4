//! Upright-Net's loss (Pang et al. 2022): binary cross-entropy on the base labels, + 0.1 × the
//! mean distance of the predicted base points to the true base plane, + 1 × the distance
//! between the centres of the projected predicted and true base points.
//!
//! Its paper takes the centres of convex hulls of hard-thresholded points, which has no
//! gradient. Here both centres are means of the points projected onto the true base plane: the
//! predicted one weighted by each point's base probability, the true one over the labelled
//! base points; the plane term is likewise probability-weighted. The two geometric terms count
//! only in clouds that show some of the base (a view from above may see none of it).

use burn::prelude::*;
use burn::tensor::activation::softmax;
use serde::{Deserialize, Serialize};

use super::{norm_last, semantic_cross_entropy, Losses};

/// Weights of Upright-Net's three terms; the defaults are its paper's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UprightLossConfig {
    /// Binary cross-entropy on the base labels.
    pub bce_weight: f64,
    /// Distance of the predicted base points to the true base plane.
    pub plane_weight: f64,
    /// Distance between the predicted and true base centres.
    pub centre_weight: f64,
}

impl Default for UprightLossConfig {
    fn default() -> Self {
        UprightLossConfig {
            bce_weight: 1.0,
            plane_weight: 0.1,
            centre_weight: 1.0,
        }
    }
}

/// Keeps the weighted means finite in a cloud whose probabilities are all near zero.
const MASS_EPS: f64 = 1e-6;

/// The true base of each cloud, built on the host from the batch.
#[derive(Debug, Clone)]
pub struct BaseTargets<B: Backend> {
    /// `[b, 1, 3]`: the base plane's outward (downward) unit normal.
    pub normal: Tensor<B, 3>,
    /// `[b, 1, 1]`: its offset `d` (the plane `n · x = d`).
    pub offset: Tensor<B, 3>,
    /// `[b, n, 1]`: 1 on labelled base points.
    pub base: Tensor<B, 3>,
    /// `[b]`: 1 / (clouds showing the base) for such a cloud, else 0.
    pub weight: Tensor<B, 1>,
}

impl<B: Backend> BaseTargets<B> {
    /// From each cloud's plane `[nx, ny, nz, d]` (`None`: no term) and base labels.
    pub fn new(planes: &[Option<[f64; 4]>], base: &[Vec<bool>], device: &B::Device) -> Self {
        let b = planes.len();
        let n = base.first().map_or(0, Vec::len);
        let shows = |i: usize| planes[i].is_some() && base[i].iter().any(|&x| x);
        let showing = (0..b).filter(|&i| shows(i)).count().max(1) as f32;
        let mut normal = Vec::with_capacity(3 * b);
        let mut offset = Vec::with_capacity(b);
        for p in planes {
            let p = p.unwrap_or([0.0, 0.0, -1.0, 0.0]);
            normal.extend(p[..3].iter().map(|&x| x as f32));
            offset.push(p[3] as f32);
        }
        let flags: Vec<f32> = base
            .iter()
            .flatten()
            .map(|&x| f32::from(u8::from(x)))
            .collect();
        let weight: Vec<f32> = (0..b)
            .map(|i| if shows(i) { 1.0 / showing } else { 0.0 })
            .collect();
        BaseTargets {
            normal: Tensor::from_data(TensorData::new(normal, [b, 1, 3]), device),
            offset: Tensor::from_data(TensorData::new(offset, [b, 1, 1]), device),
            base: Tensor::from_data(TensorData::new(flags, [b, n, 1]), device),
            weight: Tensor::from_data(TensorData::new(weight, [b]), device),
        }
    }
}

/// The probability-weighted mean of `x` `[b, n, c]` under `w` `[b, n, 1]`: `[b, 1, c]`.
fn weighted_mean<B: Backend>(x: Tensor<B, 3>, w: Tensor<B, 3>) -> Tensor<B, 3> {
    (x * w.clone())
        .sum_dim(1)
        .div(w.sum_dim(1).add_scalar(MASS_EPS))
}

/// Upright-Net's loss on `logits` `[b, n, 2]` (class 1: base) of `points` `[b, n, 3]`;
/// `semantic_targets` are the one-hot base labels. In the result, `semantic` is the
/// cross-entropy and `instance` the two geometric terms with their weights.
pub fn upright_loss<B: Backend>(
    logits: Tensor<B, 3>,
    points: Tensor<B, 3>,
    semantic_targets: Tensor<B, 3>,
    t: &BaseTargets<B>,
    cfg: &UprightLossConfig,
) -> Losses<B> {
    let [b, n, _] = logits.dims();
    let bce = semantic_cross_entropy(logits.clone(), semantic_targets);
    let prob = softmax(logits, 2).slice([0..b, 0..n, 1..2]);
    // Signed height above the base plane along its outward normal, [b, n, 1].
    let height = (points.clone() * t.normal.clone())
        .sum_dim(2)
        .sub(t.offset.clone());
    let plane: Tensor<B, 1> = weighted_mean(height.clone().abs(), prob.clone()).reshape([b]);
    let projected = points - height * t.normal.clone();
    let predicted_centre = weighted_mean(projected.clone(), prob);
    let true_centre = weighted_mean(projected, t.base.clone());
    let centre: Tensor<B, 1> = norm_last::<B, 3, 2>(predicted_centre - true_centre).reshape([b]);
    let geometric = (plane.mul_scalar(cfg.plane_weight) + centre.mul_scalar(cfg.centre_weight))
        .mul(t.weight.clone())
        .sum();
    Losses {
        total: bce.clone().mul_scalar(cfg.bce_weight) + geometric.clone(),
        semantic: bce,
        instance: geometric,
    }
}
