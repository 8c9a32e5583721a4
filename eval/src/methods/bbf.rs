//! BBF: the oriented bounding box of the cloud by PCA, its largest face down.

use super::{
    centroid, checked, placement, principal_axes, MethodError, Placement, PlacementMethod,
};
use glam::DVec3;

/// One face of the oriented box.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoxFace {
    /// Outward unit normal.
    pub normal: DVec3,
    /// Area of the face.
    pub area: f64,
}

/// The six faces of the PCA-oriented bounding box of `points`, largest first. Of two opposite
/// (equal) faces the one nearer the centroid comes first: resting on it puts the centre of mass
/// lower.
pub fn box_faces(points: &[DVec3]) -> Vec<BoxFace> {
    let c = centroid(points);
    let axes = principal_axes(points, c);
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for p in points {
        for (k, (_, a)) in axes.iter().enumerate() {
            let t = a.dot(*p - c);
            lo[k] = lo[k].min(t);
            hi[k] = hi[k].max(t);
        }
    }
    let ext: Vec<f64> = (0..3).map(|k| hi[k] - lo[k]).collect();
    let mut faces = Vec::with_capacity(6);
    for k in 0..3 {
        let area = ext[(k + 1) % 3] * ext[(k + 2) % 3];
        let a = axes[k].1;
        // The centroid is the origin of `lo`/`hi`: the nearer face has the smaller |bound|.
        let (near, far) = if hi[k] <= -lo[k] { (a, -a) } else { (-a, a) };
        faces.push((area, 0, k, near));
        faces.push((area, 1, k, far));
    }
    faces.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.2.cmp(&b.2)).then(a.1.cmp(&b.1)));
    faces
        .into_iter()
        .map(|(area, _, _, normal)| BoxFace { normal, area })
        .collect()
}

/// Bounding-box fitting.
#[derive(Debug, Clone, Default)]
pub struct Bbf;

impl PlacementMethod for Bbf {
    fn name(&self) -> &str {
        "bbf"
    }

    fn place(&self, cloud: &[[f32; 3]]) -> Result<Option<Placement>, MethodError> {
        let pts = checked(cloud, 4)?;
        Ok(box_faces(&pts).first().and_then(|f| placement(f.normal)))
    }
}
