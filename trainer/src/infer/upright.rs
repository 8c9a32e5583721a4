//! Upright-Net's inference, as its paper places an object: a RANSAC plane through the points the
//! network calls base; with fewer than 3 of them, the direction from their centroid (or from
//! the likeliest base point, when none clears the threshold) away from the cloud's centroid.

use std::path::Path;

use burn::prelude::*;
use burn::tensor::activation::softmax;
use glam::DVec3;

use super::{cloud_points, plane, InferError, InferParams};
use crate::data::normalise::{resample, to_principal_frame, Normalisation};
use crate::model::UprightNet;
use crate::{CpuBackend, TrainerError};

/// The outward normal of the face to put down, from each point's base probability; `None` for
/// an empty or degenerate cloud. The threshold, RANSAC tolerance (a fraction of the cloud's
/// radius), iterations and seed are `params`'.
pub fn upright_placement(points: &[DVec3], prob: &[f64], params: &InferParams) -> Option<DVec3> {
    let n = points.len().min(prob.len());
    if n == 0 {
        return None;
    }
    let centroid = points[..n].iter().copied().sum::<DVec3>() / n as f64;
    let radius = points[..n]
        .iter()
        .map(|p| p.distance(centroid))
        .fold(0.0, f64::max);
    let base: Vec<DVec3> = (0..n)
        .filter(|&i| prob[i] > params.stable_threshold)
        .map(|i| points[i])
        .collect();
    let fitted = (base.len() >= 3)
        .then(|| {
            plane::ransac_plane(
                &base,
                params.ransac_threshold * radius,
                params.ransac_iterations,
                params.seed,
            )
        })
        .flatten();
    let normal = match fitted {
        // Outward: the object lies on the side of its centroid.
        Some(fit) if fit.normal.dot(centroid - fit.point) > 0.0 => -fit.normal,
        Some(fit) => fit.normal,
        None => {
            let from = if base.is_empty() {
                let best = (0..n).max_by(|&a, &b| prob[a].total_cmp(&prob[b]))?;
                points[best]
            } else {
                base.iter().copied().sum::<DVec3>() / base.len() as f64
            };
            from - centroid
        }
    };
    let normal = normal.normalize_or_zero();
    (normal != DVec3::ZERO && normal.is_finite()).then_some(normal)
}

/// A trained Upright-Net on the CPU backend with its parameters (`stable_threshold` is the base
/// threshold).
pub struct UprightPredictor {
    model: UprightNet<CpuBackend>,
    /// The checkpoint's parameters.
    pub params: InferParams,
    device: burn::backend::flex::FlexDevice,
}

impl std::fmt::Debug for UprightPredictor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("UprightPredictor")
            .field("params", &self.params)
            .finish_non_exhaustive()
    }
}

impl UprightPredictor {
    /// Loads an Upright-Net checkpoint written by `uop train --arch upright-net`.
    pub fn load(path: &Path) -> Result<Self, TrainerError> {
        let bytes = std::fs::read(path).map_err(|e| TrainerError::io(path, e))?;
        Self::from_bytes(bytes, path)
    }

    /// Loads checkpoint bytes; `label` names them in errors.
    pub fn from_bytes(bytes: Vec<u8>, label: &Path) -> Result<Self, TrainerError> {
        let device = Default::default();
        let (model, meta) = crate::checkpoint::load_network::<CpuBackend, UprightNet<CpuBackend>>(
            bytes, label, &device,
        )?;
        Ok(UprightPredictor {
            model,
            params: meta.infer,
            device,
        })
    }

    /// A predictor for a network in memory.
    pub fn from_model(model: UprightNet<CpuBackend>, params: InferParams) -> Self {
        UprightPredictor {
            model,
            params,
            device: Default::default(),
        }
    }

    /// Each point's base probability on the cloud resampled to the checkpoint's point count,
    /// with the resampled points (input frame).
    pub fn base_probabilities(
        &self,
        points: &[[f32; 3]],
    ) -> Result<(Vec<DVec3>, Vec<f64>), InferError> {
        super::check_cloud(points, self.model.k.max(3))?;
        let chosen = resample(points.len(), self.params.points, self.params.seed);
        let sample: Vec<[f32; 3]> = chosen.iter().map(|&i| points[i]).collect();
        let norm = Normalisation::of(&sample);
        let mut input: Vec<[f32; 3]> = sample.iter().map(|p| norm.apply(*p)).collect();
        if self.params.pca_frame {
            to_principal_frame(&mut input);
        }
        let flat: Vec<f32> = input.into_iter().flatten().collect();
        let n = sample.len();
        let input =
            Tensor::<CpuBackend, 3>::from_data(TensorData::new(flat, [1, n, 3]), &self.device);
        let prob: Vec<f32> = softmax(self.model.forward(input), 2)
            .slice([0..1, 0..n, 1..2])
            .into_data()
            .to_vec()
            .unwrap_or_default();
        Ok((
            cloud_points(&sample),
            prob.into_iter().map(f64::from).collect(),
        ))
    }

    /// The outward normal of the face to put down (input frame); `None`: no placement.
    pub fn place(&self, points: &[[f32; 3]]) -> Result<Option<DVec3>, InferError> {
        let (pts, prob) = self.base_probabilities(points)?;
        Ok(upright_placement(&pts, &prob, &self.params))
    }
}
