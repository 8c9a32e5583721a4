//! Inference: network → stable points → mean-shift on their embeddings → a RANSAC plane per
//! cluster → scored planes → (optionally) each rested on the cloud's hull → the rotation that puts
//! the best one on the table.

pub mod calibrate;
pub mod completion;
pub mod meanshift;
pub mod params;
pub mod plane;
pub mod settle;
pub mod upright;

use std::path::Path;

use burn::prelude::*;
use burn::tensor::activation::softmax;
use glam::{DQuat, DVec3};
use serde::Serialize;

use crate::data::normalise::{resample, Normalisation};
use crate::model::UopNet;
use crate::{CpuBackend, TrainerError};
pub use params::{InferParams, ThresholdCalibration, ThresholdScore};

/// Why a cloud cannot be predicted on.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum InferError {
    /// No points at all.
    #[error("the point cloud is empty")]
    EmptyCloud,
    /// Fewer points than the network's neighbourhood needs.
    #[error("the point cloud has {got} points; at least {min} are needed")]
    TooFewPoints {
        /// Points in the cloud.
        got: usize,
        /// Points needed.
        min: usize,
    },
    /// A coordinate is NaN or infinite.
    #[error("point {index} has a NaN or infinite coordinate")]
    NonFinite {
        /// The first such point.
        index: usize,
    },
}

/// One candidate support plane found in a cloud.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PredictedPlane {
    /// Unit, outward from the object, input frame: the object rests on this plane when this
    /// normal points down. With the resting step on, the normal of the hull facet it rocks onto
    /// from `fitted_normal`; otherwise `fitted_normal` itself.
    pub normal: [f64; 3],
    /// Unit, outward: the normal of the plane RANSAC fitted to the cluster.
    pub fitted_normal: [f64; 3],
    /// A point on the fitted plane, input frame.
    pub point: [f64; 3],
    /// Semantic confidence × cluster membership × inlier count.
    pub score: f64,
    /// Points within the RANSAC threshold of the plane.
    pub inliers: usize,
    /// Points of the mean-shift cluster the plane was fitted to.
    pub members: usize,
}

/// What `uop predict` says about one cloud: the planes, best first, and how to turn it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Prediction {
    /// Best first; empty means no plane was found.
    pub planes: Vec<PredictedPlane>,
    /// Quaternion `[x, y, z, w]` turning the best plane's outward normal onto gravity (0, 0, −1).
    pub rotation: Option<[f64; 4]>,
}

impl Prediction {
    /// A prediction from planes already sorted best first; the rotation follows the first.
    pub fn from_planes(planes: Vec<PredictedPlane>) -> Self {
        let rotation = planes.first().map(|p| {
            let q = rotation_onto_gravity(DVec3::from_array(p.normal));
            [q.x, q.y, q.z, q.w]
        });
        Prediction { planes, rotation }
    }
}

/// The shortest rotation taking `normal` onto (0, 0, −1).
pub fn rotation_onto_gravity(normal: DVec3) -> DQuat {
    DQuat::from_rotation_arc(normal.normalize(), DVec3::NEG_Z)
}

/// What the network (or a test) says about each point of a cloud.
#[derive(Debug)]
pub struct PointEvidence<'a> {
    /// Input frame.
    pub points: &'a [DVec3],
    /// Probability that each point is stable.
    pub stable_prob: &'a [f64],
    /// `points.len()` embeddings of `dim` values, row after row.
    pub embeddings: &'a [f32],
    /// Values per embedding.
    pub dim: usize,
}

/// Mean-shift on the stable points' embeddings, a RANSAC plane per cluster, scored and sorted.
pub fn extract_planes(e: &PointEvidence<'_>, params: &InferParams) -> Vec<PredictedPlane> {
    let n = e.points.len();
    if n == 0 {
        return vec![];
    }
    let centroid = e.points.iter().copied().sum::<DVec3>() / n as f64;
    let radius = e
        .points
        .iter()
        .map(|p| p.distance(centroid))
        .fold(0.0, f64::max);
    let stable: Vec<usize> = (0..n)
        .filter(|&i| e.stable_prob[i] > params.stable_threshold)
        .collect();
    if stable.len() < params.min_cluster_points.max(3) || radius <= 0.0 {
        return vec![];
    }
    let emb: Vec<&[f32]> = stable
        .iter()
        .map(|&i| &e.embeddings[i * e.dim..(i + 1) * e.dim])
        .collect();
    let emb = meanshift::Embeddings::new(&emb);
    let bw = meanshift::estimate_bandwidth(&emb, params.bandwidth_quantile);
    // Identical embeddings give a zero estimate: they are one cluster.
    let bw = if bw > 0.0 { bw } else { 1e-6 };
    let clusters = meanshift::mean_shift(&emb, bw);
    let mut planes = Vec::new();
    for c in 0..clusters.modes.len() {
        let members: Vec<usize> = stable
            .iter()
            .zip(&clusters.labels)
            .filter(|(_, l)| **l == c)
            .map(|(i, _)| *i)
            .collect();
        if members.len() < params.min_cluster_points.max(3) {
            continue;
        }
        let pts: Vec<DVec3> = members.iter().map(|&i| e.points[i]).collect();
        let Some(fit) = plane::ransac_plane(
            &pts,
            params.ransac_threshold * radius,
            params.ransac_iterations,
            params.seed.wrapping_add(c as u64),
        ) else {
            continue;
        };
        // Outward: the object lies on the side of its centroid.
        let normal = if fit.normal.dot(centroid - fit.point) > 0.0 {
            -fit.normal
        } else {
            fit.normal
        };
        let confidence =
            members.iter().map(|&i| e.stable_prob[i]).sum::<f64>() / members.len() as f64;
        let membership = members.len() as f64 / stable.len() as f64;
        planes.push(PredictedPlane {
            normal: normal.to_array(),
            fitted_normal: normal.to_array(),
            point: fit.point.to_array(),
            score: confidence * membership * fit.inliers as f64,
            inliers: fit.inliers,
            members: members.len(),
        });
    }
    planes.sort_by(|a, b| b.score.total_cmp(&a.score));
    planes
}

/// [`extract_planes`] at the parameters' threshold and, with `fallback` and no plane found
/// there, [`fallback_planes`].
pub fn planes_of(e: &PointEvidence<'_>, params: &InferParams) -> Vec<PredictedPlane> {
    let planes = extract_planes(e, params);
    if planes.is_empty() && params.fallback {
        fallback_planes(e, params)
    } else {
        planes
    }
}

/// The fallback alone: [`extract_planes`] at half the parameters' threshold, then a quarter, an
/// eighth and a sixteenth; the first that finds a plane.
pub fn fallback_planes(e: &PointEvidence<'_>, params: &InferParams) -> Vec<PredictedPlane> {
    (1..=4)
        .map(|i| params.stable_threshold / f64::from(1u32 << i))
        .find_map(|stable_threshold| {
            let planes = extract_planes(
                e,
                &InferParams {
                    stable_threshold,
                    ..params.clone()
                },
            );
            (!planes.is_empty()).then_some(planes)
        })
        .unwrap_or_default()
}

/// `planes` with each normal replaced by where the object comes to rest from it on `hull`
/// ([`settle::RestingHull::rest`]); a plane from which the roll does not come to rest keeps its
/// fitted normal. The order (by score) is kept.
pub fn rest_planes(
    mut planes: Vec<PredictedPlane>,
    hull: Option<&settle::RestingHull>,
) -> Vec<PredictedPlane> {
    if hull.is_some() {
        for p in &mut planes {
            p.normal =
                settle::placement_normal(hull, DVec3::from_array(p.fitted_normal)).to_array();
        }
    }
    planes
}

/// The cloud as `DVec3`s, the frame the resting hull is built in.
pub fn cloud_points(points: &[[f32; 3]]) -> Vec<DVec3> {
    points
        .iter()
        .map(|p| DVec3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2])))
        .collect()
}

/// A trained UOP-Net on the CPU backend with its post-processing parameters.
pub struct Predictor {
    model: UopNet<CpuBackend>,
    /// Post-processing parameters; the checkpoint's unless the caller overrides them.
    pub params: InferParams,
    device: burn::backend::flex::FlexDevice,
}

// The network's weights are not worth printing; its parameters are.
impl std::fmt::Debug for Predictor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Predictor")
            .field("params", &self.params)
            .finish_non_exhaustive()
    }
}

impl Predictor {
    /// Loads a checkpoint written by training, on CPU, whatever device trained it.
    pub fn load(model: &Path) -> Result<Predictor, TrainerError> {
        let device = Default::default();
        let (net, meta) = crate::checkpoint::load_model::<CpuBackend>(model, &device)?;
        Ok(Predictor {
            model: net,
            params: meta.infer,
            device,
        })
    }

    /// Loads checkpoint bytes (the model shipped in the binary, see [`crate::shipped`]) on CPU;
    /// `label` names them in errors.
    pub fn from_bytes(bytes: Vec<u8>, label: &Path) -> Result<Predictor, TrainerError> {
        let device = Default::default();
        let (net, meta) = crate::checkpoint::load_model_bytes::<CpuBackend>(bytes, label, &device)?;
        Ok(Predictor {
            model: net,
            params: meta.infer,
            device,
        })
    }

    /// A predictor for a model already in memory (tests, benchmarks, evaluation after training).
    pub fn from_model(model: UopNet<CpuBackend>, params: InferParams) -> Self {
        Predictor {
            model,
            params,
            device: Default::default(),
        }
    }

    /// Fewest points accepted: the network's neighbourhoods need `k` of them.
    pub fn min_points(&self) -> usize {
        self.model.k.max(3)
    }

    /// Points in any frame; the result is in the same frame.
    pub fn predict(&self, points: &[[f32; 3]]) -> Result<Prediction, InferError> {
        let evidence = self.evidence(points)?;
        let planes = planes_of(&evidence.as_point_evidence(), &self.params);
        // The hull of every input point, not only of the resampled ones: it is cheap and exact.
        let planes = if self.params.settle && !planes.is_empty() {
            rest_planes(
                planes,
                settle::RestingHull::of(&cloud_points(points)).as_ref(),
            )
        } else {
            planes
        };
        Ok(Prediction::from_planes(planes))
    }

    /// The network's verdict on each point of the resampled cloud, before any post-processing
    /// (so that post-processing parameters can be tried without running the network again).
    pub fn evidence(&self, points: &[[f32; 3]]) -> Result<CloudEvidence, InferError> {
        self.evidence_at(points, self.params.points)
    }

    /// [`Predictor::evidence`] with the cloud resampled to `resample_to` points instead of the
    /// parameters' count (calibration tries several).
    pub fn evidence_at(
        &self,
        points: &[[f32; 3]],
        resample_to: usize,
    ) -> Result<CloudEvidence, InferError> {
        check_cloud(points, self.min_points())?;
        let chosen = resample(points.len(), resample_to, self.params.seed);
        let sample: Vec<[f32; 3]> = chosen.iter().map(|&i| points[i]).collect();
        let norm = Normalisation::of(&sample);
        let flat: Vec<f32> = sample.iter().flat_map(|p| norm.apply(*p)).collect();
        let n = sample.len();
        let input =
            Tensor::<CpuBackend, 3>::from_data(TensorData::new(flat, [1, n, 3]), &self.device);
        let out = self.model.forward(input);
        let prob: Vec<f32> = softmax(out.semantic_logits, 2)
            .slice([0..1, 0..n, 1..2])
            .into_data()
            .to_vec()
            .unwrap_or_default();
        let dim = out.embeddings.dims()[2];
        let embeddings: Vec<f32> = out.embeddings.into_data().to_vec().unwrap_or_default();
        Ok(CloudEvidence {
            points: cloud_points(&sample),
            stable_prob: prob.into_iter().map(f64::from).collect(),
            embeddings,
            dim,
        })
    }
}

/// Refuses an empty cloud, a non-finite coordinate, or fewer than `min` points.
pub(crate) fn check_cloud(points: &[[f32; 3]], min: usize) -> Result<(), InferError> {
    if points.is_empty() {
        return Err(InferError::EmptyCloud);
    }
    if let Some(index) = points.iter().position(|p| p.iter().any(|c| !c.is_finite())) {
        return Err(InferError::NonFinite { index });
    }
    if points.len() < min {
        return Err(InferError::TooFewPoints {
            got: points.len(),
            min,
        });
    }
    Ok(())
}

/// [`PointEvidence`] that owns its arrays: what [`Predictor::evidence`] returns.
#[derive(Debug)]
pub struct CloudEvidence {
    /// The resampled points, input frame.
    pub points: Vec<DVec3>,
    /// Probability that each point is stable.
    pub stable_prob: Vec<f64>,
    /// `points.len()` embeddings of `dim` values, row after row.
    pub embeddings: Vec<f32>,
    /// Values per embedding.
    pub dim: usize,
}

impl CloudEvidence {
    /// The borrowed form [`extract_planes`] takes.
    pub fn as_point_evidence(&self) -> PointEvidence<'_> {
        PointEvidence {
            points: &self.points,
            stable_prob: &self.stable_prob,
            embeddings: &self.embeddings,
            dim: self.dim,
        }
    }
}
