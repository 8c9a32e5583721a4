//! Placement methods: a point cloud in, the outward normal of the face to put down out.

pub mod bbf;
pub mod chsa;
pub mod rpf;

use glam::DVec3;
use thiserror::Error;

/// What a method answers: put the object down on the face with this outward normal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Placement {
    /// Unit, outward from the object, in the cloud's frame: the object rests on this face when
    /// the normal points straight down.
    pub normal: [f64; 3],
}

/// Why a method could not work on a cloud (the trial then fails).
#[derive(Debug, Error, Clone, PartialEq)]
pub enum MethodError {
    /// The cloud has no points.
    #[error("the point cloud is empty")]
    EmptyCloud,
    /// The cloud has fewer points than the method needs.
    #[error("the point cloud has {got} points; at least {min} are needed")]
    TooFewPoints {
        /// Points in the cloud.
        got: usize,
        /// Points the method needs.
        min: usize,
    },
    /// A coordinate is NaN or infinite.
    #[error("point {index} of the cloud is not finite")]
    NonFinite {
        /// Index of the first such point.
        index: usize,
    },
    /// Any other reason, in words.
    #[error("{0}")]
    Failed(String),
}

/// A way of choosing how to put an object down from a point cloud alone.
pub trait PlacementMethod {
    /// Short name used in tables and plots (`chsa`, `bbf`, `rpf`, `uop`).
    fn name(&self) -> &str;
    /// `Ok(None)`: the method found no plane, which counts as a failed placement.
    fn place(&self, cloud: &[[f32; 3]]) -> Result<Option<Placement>, MethodError>;
    /// What fixes the method's answers besides the cloud (its seed, its parameters, the hash of
    /// its model checkpoint), in words, for the protocol the tables state.
    fn protocol(&self) -> String {
        "deterministic, no seed".to_string()
    }
}

/// The cloud as `DVec3`s after checking it is usable.
pub(crate) fn checked(cloud: &[[f32; 3]], min: usize) -> Result<Vec<DVec3>, MethodError> {
    if cloud.is_empty() {
        return Err(MethodError::EmptyCloud);
    }
    if let Some(index) = cloud.iter().position(|p| p.iter().any(|c| !c.is_finite())) {
        return Err(MethodError::NonFinite { index });
    }
    if cloud.len() < min {
        return Err(MethodError::TooFewPoints {
            got: cloud.len(),
            min,
        });
    }
    Ok(cloud
        .iter()
        .map(|p| DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64))
        .collect())
}

pub(crate) fn centroid(points: &[DVec3]) -> DVec3 {
    points.iter().copied().sum::<DVec3>() / points.len().max(1) as f64
}

pub(crate) fn placement(n: DVec3) -> Option<Placement> {
    let n = n.normalize_or_zero();
    (n != DVec3::ZERO && n.is_finite()).then(|| Placement {
        normal: n.to_array(),
    })
}

/// Eigen-decomposition of the covariance of `points` about `centre`: eigenvalues ascending with
/// their unit eigenvectors.
pub(crate) fn principal_axes(points: &[DVec3], centre: DVec3) -> [(f64, DVec3); 3] {
    let mut c = nalgebra::Matrix3::<f64>::zeros();
    for p in points {
        let d = *p - centre;
        let v = nalgebra::Vector3::new(d.x, d.y, d.z);
        c += v * v.transpose();
    }
    c /= points.len().max(1) as f64;
    let e = nalgebra::SymmetricEigen::new(c);
    let mut axes: Vec<(f64, DVec3)> = (0..3)
        .map(|i| {
            let v = e.eigenvectors.column(i);
            (e.eigenvalues[i], DVec3::new(v[0], v[1], v[2]).normalize())
        })
        .collect();
    axes.sort_by(|a, b| a.0.total_cmp(&b.0));
    [axes[0], axes[1], axes[2]]
}
