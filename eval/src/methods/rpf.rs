//! RPF: statistical outlier removal, then repeated RANSAC plane segmentation; the plane with the
//! most inliers goes down.

use super::{
    centroid, checked, placement, principal_axes, MethodError, Placement, PlacementMethod,
};
use glam::DVec3;
use ndarray::Array2;
use petal_neighbors::BallTree;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sha2::{Digest, Sha256};

/// Settings, after Open3D's `remove_statistical_outlier` and `segment_plane` as the reference
/// code calls them.
#[derive(Debug, Clone)]
pub struct Rpf {
    /// Neighbours of the outlier statistic.
    pub neighbours: usize,
    /// A point whose mean neighbour distance exceeds mean + `std_ratio` σ is an outlier.
    pub std_ratio: f64,
    /// Inlier distance of a plane, metres (objects are normalised to 0.2 m).
    pub distance: f64,
    /// RANSAC rounds per plane.
    pub iterations: usize,
    /// Planes segmented at most.
    pub max_planes: usize,
    /// Segmentation stops when fewer points than this fraction of the cloud remain.
    pub min_remaining: f64,
    /// Mixed with a hash of the cloud, so an answer depends only on the seed and the cloud.
    pub seed: u64,
}

impl Default for Rpf {
    fn default() -> Self {
        Rpf {
            neighbours: 20,
            std_ratio: 2.0,
            distance: 0.005,
            iterations: 1000,
            max_planes: 5,
            min_remaining: 0.1,
            seed: 0,
        }
    }
}

/// A segmented plane.
#[derive(Debug, Clone, PartialEq)]
pub struct SegmentedPlane {
    /// Unit normal pointing away from the cloud's centroid.
    pub normal: DVec3,
    /// A point on the plane.
    pub point: DVec3,
    /// Points within the inlier distance.
    pub inliers: usize,
}

impl Rpf {
    /// The default settings with `seed`.
    pub fn with_seed(seed: u64) -> Self {
        Rpf {
            seed,
            ..Rpf::default()
        }
    }

    /// Points left after statistical outlier removal.
    pub fn remove_outliers(&self, points: &[DVec3]) -> Vec<DVec3> {
        let k = self.neighbours.min(points.len().saturating_sub(1));
        if k == 0 {
            return points.to_vec();
        }
        let flat: Vec<f64> = points.iter().flat_map(|p| p.to_array()).collect();
        let Ok(arr) = Array2::from_shape_vec((points.len(), 3), flat) else {
            return points.to_vec();
        };
        let Ok(tree) = BallTree::euclidean(arr.view()) else {
            return points.to_vec();
        };
        let mean_d: Vec<f64> = (0..points.len())
            .map(|i| {
                // The nearest neighbour of a point is itself.
                let (_, d) = tree.query(&arr.row(i), k + 1);
                d.iter().skip(1).sum::<f64>() / k as f64
            })
            .collect();
        let mu = mean_d.iter().sum::<f64>() / mean_d.len() as f64;
        let var = mean_d.iter().map(|d| (d - mu) * (d - mu)).sum::<f64>() / mean_d.len() as f64;
        let limit = mu + self.std_ratio * var.sqrt();
        points
            .iter()
            .zip(&mean_d)
            .filter(|(_, d)| **d <= limit)
            .map(|(p, _)| *p)
            .collect()
    }

    /// Planes by repeated RANSAC, each fitted to what the previous ones left, most inliers first.
    pub fn segment(&self, points: &[DVec3], rng: &mut ChaCha8Rng) -> Vec<SegmentedPlane> {
        let c = centroid(points);
        let mut rest: Vec<DVec3> = points.to_vec();
        let min_left = ((points.len() as f64 * self.min_remaining) as usize).max(3);
        let mut planes = Vec::new();
        while planes.len() < self.max_planes && rest.len() >= min_left {
            let Some((n, p)) = self.ransac(&rest, rng) else {
                break;
            };
            let (inl, out): (Vec<DVec3>, Vec<DVec3>) = rest
                .iter()
                .partition(|q| (n.dot(**q - p)).abs() <= self.distance);
            if inl.len() < 3 {
                break;
            }
            // Least-squares refit on the inliers: the normal is their least-variance axis.
            let pc = centroid(&inl);
            let mut normal = principal_axes(&inl, pc)[0].1;
            if normal.dot(pc - c) < 0.0 {
                normal = -normal;
            }
            planes.push(SegmentedPlane {
                normal,
                point: pc,
                inliers: inl.len(),
            });
            rest = out;
        }
        planes.sort_by_key(|p| std::cmp::Reverse(p.inliers));
        planes
    }

    fn ransac(&self, pts: &[DVec3], rng: &mut ChaCha8Rng) -> Option<(DVec3, DVec3)> {
        let mut best: Option<(usize, DVec3, DVec3)> = None;
        for _ in 0..self.iterations {
            let a = pts[rng.gen_range(0..pts.len())];
            let b = pts[rng.gen_range(0..pts.len())];
            let c = pts[rng.gen_range(0..pts.len())];
            let n = (b - a).cross(c - a);
            if n.length_squared() < 1e-18 {
                continue;
            }
            let n = n.normalize();
            let count = pts
                .iter()
                .filter(|q| n.dot(**q - a).abs() <= self.distance)
                .count();
            if best.as_ref().is_none_or(|b| count > b.0) {
                best = Some((count, n, a));
            }
        }
        best.map(|(_, n, p)| (n, p))
    }

    fn rng_for(&self, cloud: &[[f32; 3]]) -> ChaCha8Rng {
        let mut h = Sha256::new();
        h.update(self.seed.to_le_bytes());
        for p in cloud {
            for c in p {
                h.update(c.to_le_bytes());
            }
        }
        let d = h.finalize();
        let mut s = [0u8; 32];
        s.copy_from_slice(&d);
        ChaCha8Rng::from_seed(s)
    }
}

impl PlacementMethod for Rpf {
    fn name(&self) -> &str {
        "rpf"
    }

    fn place(&self, cloud: &[[f32; 3]]) -> Result<Option<Placement>, MethodError> {
        let pts = checked(cloud, 3)?;
        let kept = self.remove_outliers(&pts);
        let mut rng = self.rng_for(cloud);
        Ok(self
            .segment(&kept, &mut rng)
            .first()
            .and_then(|p| placement(p.normal)))
    }

    fn protocol(&self) -> String {
        format!(
            "seed {} (mixed with a hash of each cloud); outlier removal {} neighbours, {}σ; \
             RANSAC {} iterations, {} m inlier distance, up to {} planes",
            self.seed,
            self.neighbours,
            self.std_ratio,
            self.iterations,
            self.distance,
            self.max_planes
        )
    }
}
