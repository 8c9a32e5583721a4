//! CHSA: convex-hull stability analysis of the observed cloud, as trimesh's
//! `compute_stable_poses` does it for a mesh.
//!
//! The hull of the cloud stands in for the object and its solid for the mass (uniform density).
//! Dropped at random, the object first touches the table with the hull facet that the downward
//! ray from the centre of mass crosses, so a facet's chance is its solid angle seen from the
//! centre of mass over 4π. A facet whose support polygon holds the projected centre of mass is
//! a resting pose; any other tips over the polygon edge (or vertex) nearest to that projection
//! onto the neighbouring facet there, and hands its chance on, until a resting facet is
//! reached.

use super::{checked, placement, MethodError, Placement, PlacementMethod};
use glam::{DVec2, DVec3};
use uop_geometry::hull::{bbox_diag, plane_basis, signed_distance_to_polygon, ConvexHull};

/// A resting pose of the hull.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StablePose {
    /// Outward unit normal of the facet it rests on.
    pub normal: DVec3,
    /// Probability of coming to rest on it.
    pub probability: f64,
}

/// The analysis of one cloud.
#[derive(Debug, Clone)]
pub struct HullAnalysis {
    /// Convex hull of the cloud.
    pub hull: ConvexHull,
    /// Centre of mass of the solid hull.
    pub center_of_mass: DVec3,
    /// Per facet of `hull.facets`: its solid angle from the centre of mass over 4π.
    pub facet_probability: Vec<f64>,
    /// Resting poses, most probable first.
    pub poses: Vec<StablePose>,
}

/// Solid angle of triangle `a b c` seen from the origin (Van Oosterom & Strackee).
fn solid_angle(a: DVec3, b: DVec3, c: DVec3) -> f64 {
    let (la, lb, lc) = (a.length(), b.length(), c.length());
    let num = a.dot(b.cross(c)).abs();
    let den = la * lb * lc + a.dot(b) * lc + a.dot(c) * lb + b.dot(c) * la;
    2.0 * num.atan2(den)
}

/// Hull, centre of mass, per-facet probabilities and resting poses of a point set.
pub fn analyse(points: &[DVec3]) -> Option<HullAnalysis> {
    let hull = ConvexHull::new(points).ok()?;
    let com = hull.solid_centroid()?;
    let nf = hull.facets.len();
    if nf == 0 {
        return None;
    }
    let mut omega = vec![0.0; nf];
    for t in &hull.triangles {
        let [a, b, c] = t.map(|i| hull.vertices[i as usize]);
        let n = (b - a).cross(c - a).normalize_or_zero();
        if n == DVec3::ZERO {
            continue;
        }
        // Triangles of one facet share its normal; facets differ by more than the merge angle.
        let f = (0..nf)
            .max_by(|&i, &j| {
                hull.facets[i]
                    .normal
                    .dot(n)
                    .total_cmp(&hull.facets[j].normal.dot(n))
            })
            .unwrap_or(0);
        omega[f] += solid_angle(a - com, b - com, c - com);
    }
    let total: f64 = omega.iter().sum();
    let facet_probability: Vec<f64> = omega.iter().map(|w| w / total.max(1e-300)).collect();

    let diag = bbox_diag(&hull.vertices);
    let tol = diag * 1e-4;
    let next: Vec<Option<usize>> = (0..nf).map(|f| tips_onto(&hull, com, f, tol)).collect();
    let mut mass = vec![0.0; nf];
    for (f, share) in facet_probability.iter().enumerate() {
        // Follow the tipping chain; a cycle (numerically balanced edges) loses its share.
        let mut cur = f;
        let mut hops = 0;
        while let Some(n) = next[cur] {
            if n == cur || hops > nf {
                break;
            }
            cur = n;
            hops += 1;
        }
        if next[cur].is_none() {
            mass[cur] += share;
        }
    }
    let mut poses: Vec<(usize, StablePose)> = (0..nf)
        .filter(|&f| next[f].is_none() && mass[f] > 0.0)
        .map(|f| {
            (
                f,
                StablePose {
                    normal: hull.facets[f].normal,
                    probability: mass[f],
                },
            )
        })
        .collect();
    poses.sort_by(|a, b| {
        b.1.probability
            .total_cmp(&a.1.probability)
            .then(a.0.cmp(&b.0))
    });
    Some(HullAnalysis {
        hull,
        center_of_mass: com,
        facet_probability,
        poses: poses.into_iter().map(|p| p.1).collect(),
    })
}

/// `None` when facet `f` holds the projected centre of mass; otherwise the facet it tips onto.
fn tips_onto(hull: &ConvexHull, com: DVec3, f: usize, tol: f64) -> Option<usize> {
    let n = hull.facets[f].normal;
    let poly = hull.support_polygon(n, tol);
    let (u, v) = plane_basis(n);
    let c = DVec2::new(u.dot(com), v.dot(com));
    if poly.len() >= 3 {
        let (d, _) = signed_distance_to_polygon(&poly, c);
        if d > 0.0 {
            return None;
        }
    }
    let q2 = match poly.len() {
        0 => return None,
        1 | 2 => poly
            .iter()
            .copied()
            .min_by(|a, b| (*a - c).length().total_cmp(&(*b - c).length()))
            .unwrap_or(c),
        _ => signed_distance_to_polygon(&poly, c).1,
    };
    let h = hull.support(n);
    let q = u * q2.x + v * q2.y + n * h;
    // Tipping direction: from the pivot towards the projected centre of mass, in the plane.
    let d2 = (c - q2).normalize_or_zero();
    let d = u * d2.x + v * d2.y;
    let through_pivot = |g: usize| {
        let fg = &hull.facets[g];
        (fg.normal.dot(q) - fg.offset).abs() < tol * 10.0
    };
    let pick = |cands: &mut dyn Iterator<Item = usize>| {
        cands.max_by(|&a, &b| {
            hull.facets[a]
                .normal
                .dot(d)
                .total_cmp(&hull.facets[b].normal.dot(d))
                .then(b.cmp(&a))
        })
    };
    let neighbours = (0..hull.facets.len()).filter(|&g| g != f && through_pivot(g));
    pick(&mut neighbours.into_iter())
        .or_else(|| pick(&mut (0..hull.facets.len()).filter(|&g| g != f)))
}

/// Convex-hull stability analysis: the most probable resting pose.
#[derive(Debug, Clone, Default)]
pub struct Chsa;

impl PlacementMethod for Chsa {
    fn name(&self) -> &str {
        "chsa"
    }

    fn place(&self, cloud: &[[f32; 3]]) -> Result<Option<Placement>, MethodError> {
        let pts = checked(cloud, 4)?;
        Ok(analyse(&pts)
            .and_then(|a| a.poses.first().copied())
            .and_then(|p| placement(p.normal)))
    }
}
