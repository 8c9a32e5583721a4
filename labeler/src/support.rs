//! Surface sampling and support-point labels.

use crate::mesh::Mesh;
use glam::DVec3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Points sampled on the mesh surface, area-weighted, with the triangle each came from.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SurfaceSample {
    /// Sampled points on the surface.
    pub points: Vec<DVec3>,
    /// Outward unit normal at each point.
    pub normals: Vec<DVec3>,
    /// Index of the triangle each point lies on.
    pub triangles: Vec<u32>,
}

/// `n` area-weighted samples of the surface of `mesh`, seeded.
pub fn sample_surface(mesh: &Mesh, n: usize, seed: u64) -> SurfaceSample {
    let tris: Vec<[DVec3; 3]> = mesh
        .triangles
        .iter()
        .map(|t| mesh.tri(t).map(DVec3::from_array))
        .collect();
    let mut cdf = Vec::with_capacity(tris.len());
    let mut acc = 0.0;
    for t in &tris {
        acc += 0.5 * (t[1] - t[0]).cross(t[2] - t[0]).length();
        cdf.push(acc);
    }
    let mut out = SurfaceSample::default();
    if acc <= 0.0 || tris.is_empty() {
        return out;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5A3F_1E00_0000_0002);
    for _ in 0..n {
        let r: f64 = rng.gen_range(0.0..acc);
        let k = cdf.partition_point(|&c| c <= r).min(tris.len() - 1);
        let (mut u, mut v): (f64, f64) = (rng.gen(), rng.gen());
        if u + v > 1.0 {
            u = 1.0 - u;
            v = 1.0 - v;
        }
        let t = tris[k];
        out.points
            .push(t[0] + (t[1] - t[0]) * u + (t[2] - t[0]) * v);
        out.normals
            .push((t[1] - t[0]).cross(t[2] - t[0]).normalize_or_zero());
        out.triangles.push(k as u32);
    }
    out
}

/// Indices of the points that support plane `normal`: their height along the outward normal is
/// within `fraction` of the object's extent along it from the table (the most outward point).
/// `lo` and `hi` bound the object along `normal` (from the hull).
pub fn support_mask(points: &[DVec3], normal: DVec3, lo: f64, hi: f64, fraction: f64) -> Vec<u32> {
    let threshold = hi - fraction * (hi - lo);
    points
        .iter()
        .enumerate()
        .filter(|(_, p)| normal.dot(**p) >= threshold)
        .map(|(i, _)| i as u32)
        .collect()
}
