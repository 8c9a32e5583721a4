//! RANSAC plane fitting with a least-squares refinement on the inliers.

use glam::{DMat3, DVec3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A fitted plane.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plane {
    /// Unit; its sign is the caller's business.
    pub normal: DVec3,
    /// A point on the plane (the inliers' centroid).
    pub point: DVec3,
    /// Points within the RANSAC threshold of it.
    pub inliers: usize,
}

/// Eigenvector of the smallest eigenvalue of a symmetric 3×3 matrix (cyclic Jacobi).
pub fn smallest_eigenvector(m: DMat3) -> DVec3 {
    let mut a = m.to_cols_array_2d();
    let mut v = DMat3::IDENTITY.to_cols_array_2d();
    for _ in 0..50 {
        let off = a[0][1].abs() + a[0][2].abs() + a[1][2].abs();
        if off < 1e-300 {
            break;
        }
        for (p, q) in [(0usize, 1usize), (0, 2), (1, 2)] {
            if a[p][q].abs() < 1e-300 {
                continue;
            }
            let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
            let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
            let t = if theta == 0.0 { 1.0 } else { t };
            let c = 1.0 / (t * t + 1.0).sqrt();
            let s = t * c;
            // A ← Jᵀ A J, V ← V J with the Givens rotation J in the (p, q) plane.
            for row in a.iter_mut() {
                let (arp, arq) = (row[p], row[q]);
                row[p] = c * arp - s * arq;
                row[q] = s * arp + c * arq;
            }
            let (rp, rq) = (a[p], a[q]);
            a[p] = [0, 1, 2].map(|r| c * rp[r] - s * rq[r]);
            a[q] = [0, 1, 2].map(|r| s * rp[r] + c * rq[r]);
            for row in v.iter_mut() {
                let (vp, vq) = (row[p], row[q]);
                row[p] = c * vp - s * vq;
                row[q] = s * vp + c * vq;
            }
        }
    }
    let k = (0..3)
        .min_by(|&i, &j| a[i][i].total_cmp(&a[j][j]))
        .unwrap_or(0);
    // Column k of V, stored row-major here as v[row][col].
    DVec3::new(v[0][k], v[1][k], v[2][k]).normalize_or_zero()
}

/// Least-squares plane (centroid, smallest principal axis) of `points`.
pub fn fit_plane(points: &[DVec3]) -> Option<(DVec3, DVec3)> {
    if points.len() < 3 {
        return None;
    }
    let c = points.iter().copied().sum::<DVec3>() / points.len() as f64;
    let mut cov = DMat3::ZERO;
    for p in points {
        let d = *p - c;
        cov += DMat3::from_cols(d * d.x, d * d.y, d * d.z);
    }
    let n = smallest_eigenvector(cov);
    (n.length_squared() > 0.5).then_some((n, c))
}

/// Best plane of `points` by inlier count (distance ≤ `threshold`) over `iterations` random
/// triples, refined by least squares on its inliers. `None` with fewer than 3 points or when
/// every triple is degenerate.
pub fn ransac_plane(
    points: &[DVec3],
    threshold: f64,
    iterations: usize,
    seed: u64,
) -> Option<Plane> {
    let n = points.len();
    if n < 3 {
        return None;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let count = |normal: DVec3, p0: DVec3| {
        points
            .iter()
            .filter(|p| normal.dot(**p - p0).abs() <= threshold)
            .count()
    };
    let mut best: Option<(DVec3, DVec3, usize)> = None;
    for _ in 0..iterations {
        let (i, j, k) = (
            rng.gen_range(0..n),
            rng.gen_range(0..n),
            rng.gen_range(0..n),
        );
        let normal = (points[j] - points[i]).cross(points[k] - points[i]);
        if normal.length_squared() < 1e-18 {
            continue;
        }
        let normal = normal.normalize();
        let c = count(normal, points[i]);
        if best.is_none_or(|b| c > b.2) {
            best = Some((normal, points[i], c));
        }
    }
    let (normal, p0, _) = best?;
    let inliers: Vec<DVec3> = points
        .iter()
        .copied()
        .filter(|p| normal.dot(*p - p0).abs() <= threshold)
        .collect();
    let (mut normal, point) = fit_plane(&inliers).unwrap_or((normal, p0));
    if normal.dot(best?.0) < 0.0 {
        normal = -normal;
    }
    Some(Plane {
        normal,
        point,
        inliers: count(normal, point),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eigenvector_of_a_known_matrix() {
        // Eigenvalues 5, 3, 1 with the smallest along (1, 1, 0)/√2 after a rotation.
        let r = glam::DQuat::from_rotation_z(std::f64::consts::FRAC_PI_4);
        let d = DMat3::from_diagonal(DVec3::new(1.0, 3.0, 5.0));
        let m = DMat3::from_quat(r) * d * DMat3::from_quat(r).transpose();
        let v = smallest_eigenvector(m);
        let want = DVec3::new(1.0, 1.0, 0.0).normalize();
        assert!(v.dot(want).abs() > 1.0 - 1e-9, "{v}");
    }

    #[test]
    fn ransac_finds_a_plane_among_outliers() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let normal = DVec3::new(0.3, -0.2, 0.9).normalize();
        let u = normal.any_orthonormal_vector();
        let w = normal.cross(u);
        let mut pts = Vec::new();
        for _ in 0..300 {
            let (a, b): (f64, f64) = (rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0));
            pts.push(
                DVec3::new(0.1, 0.2, 0.3) + u * a + w * b + normal * rng.gen_range(-0.002..0.002),
            );
        }
        for _ in 0..200 {
            pts.push(DVec3::new(
                rng.gen_range(-1.0..1.0),
                rng.gen_range(-1.0..1.0),
                rng.gen_range(-1.0..1.0),
            ));
        }
        let p = ransac_plane(&pts, 0.01, 200, 1).expect("a plane");
        assert!(p.normal.dot(normal).abs() > (0.5f64).to_radians().cos());
        assert!(p.inliers >= 300 && p.inliers < 330, "{}", p.inliers);
        assert!(normal.dot(p.point - DVec3::new(0.1, 0.2, 0.3)).abs() < 0.003);
    }
}
