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
        }
    }
}
