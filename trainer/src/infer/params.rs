//! The post-processing parameters of inference. A module of their own because checkpoints store
//! them: `checkpoint` reads this file, and `infer` (which loads checkpoints) reads `checkpoint`,
//! so neither file depends on the other in a cycle.

use serde::{Deserialize, Serialize};

/// Parameters of the post-processing; stored in the checkpoint and overridable.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InferParams {
    /// Points the network sees (the cloud is resampled to this many).
    pub points: usize,
    /// A point is stable when its stable probability exceeds this.
    pub stable_threshold: f64,
    /// Quantile of the bandwidth estimate (scikit-learn's `estimate_bandwidth`).
    pub bandwidth_quantile: f64,
    /// Clusters with fewer members are dropped.
    pub min_cluster_points: usize,
    /// RANSAC hypotheses per cluster.
    pub ransac_iterations: usize,
    /// RANSAC inlier distance as a fraction of the cloud's radius (farthest point from the
    /// centroid); 0.02 of a 0.1 m radius is 2 mm.
    pub ransac_threshold: f64,
    /// Seed of the resampling and of RANSAC.
    pub seed: u64,
    /// When no plane clears `stable_threshold`, try again at half of it, down to a sixteenth,
    /// so that a view gets the network's best plane rather than none. Off in checkpoints
    /// written before it existed; `uop calibrate` turns it on when it places more views.
    #[serde(default)]
    pub fallback: bool,
    /// Rest each plane on the cloud's convex hull ([`super::settle`]): the normal becomes that
    /// of the hull facet the object rocks onto when set down on the fitted plane. Off in
    /// checkpoints written before it existed; `uop calibrate` turns it on when it places more
    /// views.
    #[serde(default)]
    pub settle: bool,
    /// Turn each normalised cloud into its principal frame before the network
    /// ([`crate::data::normalise::principal_frame`]); the shipped Upright-Net's choice, off for
    /// UOP-Net and in checkpoints written before it existed.
    #[serde(default)]
    pub pca_frame: bool,
}

impl Default for InferParams {
    fn default() -> Self {
        InferParams {
            points: 2048,
            stable_threshold: 0.5,
            bandwidth_quantile: 0.3,
            min_cluster_points: 10,
            ransac_iterations: 200,
            ransac_threshold: 0.02,
            seed: 0,
            fallback: false,
            settle: false,
            pca_frame: false,
        }
    }
}

/// How a checkpoint's `stable_threshold` was chosen: every threshold of a grid tried on the
/// partial views of the validation split at a few resampling sizes, and the setting that placed
/// the most of them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ThresholdCalibration {
    /// The threshold chosen (the grid's best; ties go to fewer points, then to the threshold
    /// nearest 0.5, then to no fallback, then to no resting step).
    pub threshold: f64,
    /// Whether the chosen setting lowers the threshold when no plane clears it.
    #[serde(default)]
    pub fallback: bool,
    /// Whether the chosen setting rests the planes on the cloud's hull.
    #[serde(default)]
    pub settle: bool,
    /// Points the chosen setting resamples each cloud to (training's count or a multiple:
    /// the network's neighbourhoods are local, and more points show flat faces better).
    #[serde(default)]
    pub points: usize,
    /// Validation views tried: those in which some stable plane is visible.
    pub clouds: usize,
    /// A view counts as placed when its best plane is within this many degrees of a stable
    /// plane seen in it (the evaluation's success angle).
    pub success_deg: f64,
    /// Every threshold tried, in increasing order.
    pub grid: Vec<ThresholdScore>,
}

/// One threshold's result on the validation views.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ThresholdScore {
    /// Points each cloud was resampled to.
    #[serde(default)]
    pub points: usize,
    /// The stable-probability threshold.
    pub threshold: f64,
    /// Views whose best plane was within the success angle of a visible stable plane.
    pub placed: usize,
    /// Views where no plane was found at all.
    pub no_plane: usize,
    /// `placed` with the fallback on (it finds a plane in every view that has any).
    #[serde(default)]
    pub placed_with_fallback: usize,
    /// `placed` with the planes rested on the cloud's hull.
    #[serde(default)]
    pub placed_settled: usize,
    /// `placed` with the fallback and the resting step.
    #[serde(default)]
    pub placed_with_fallback_settled: usize,
}
