//! Clustering resting "down" directions into candidate planes.

use crate::hull::ConvexHull;
use glam::DVec3;
use ndarray::Array2;
use petal_clustering::{Dbscan, Fit};
use petal_neighbors::distance::Euclidean;

/// A candidate plane before tilt verification.
#[derive(Debug, Clone, PartialEq)]
pub struct Candidate {
    /// Outward normal of the face it rests on, object frame.
    pub normal: DVec3,
    /// Drops (of all requested) that came to rest on it.
    pub drops: usize,
    /// Whether the normal was snapped to a hull facet.
    pub refined: bool,
    /// Hull facet index, when refined.
    pub facet: Option<usize>,
}

/// Chord length on the unit sphere for an arc of `deg` degrees: DBSCAN with Euclidean distance
/// on unit vectors is DBSCAN on the sphere with this radius.
fn chord(deg: f64) -> f64 {
    2.0 * (deg.to_radians() / 2.0).sin()
}

/// Clusters `downs` (unit vectors, one per drop, repeated for drops simulated once for several
/// yaws), refines each cluster's normal to the hull facet it rests on, and merges clusters whose
/// normals end up closer than `merge_deg`. Output is sorted by drops, then by normal.
pub fn candidates(
    downs: &[DVec3],
    hull: &ConvexHull,
    eps_deg: f64,
    min_drops: usize,
    refine_max_deg: f64,
    merge_deg: f64,
) -> Vec<Candidate> {
    if downs.is_empty() {
        return Vec::new();
    }
    let mut data = Array2::<f64>::zeros((downs.len(), 3));
    for (i, d) in downs.iter().enumerate() {
        data[[i, 0]] = d.x;
        data[[i, 1]] = d.y;
        data[[i, 2]] = d.z;
    }
    let (clusters, _noise) =
        Dbscan::new(chord(eps_deg), min_drops, Euclidean::default()).fit(&data, None);
    let mut ids: Vec<usize> = clusters.keys().copied().collect();
    ids.sort_unstable();

    let mut out: Vec<Candidate> = Vec::new();
    for id in ids {
        let members = &clusters[&id];
        let mean = members
            .iter()
            .fold(DVec3::ZERO, |a, &m| a + downs[m])
            .normalize_or_zero();
        if mean == DVec3::ZERO {
            continue;
        }
        let (normal, refined, facet) = match hull.nearest_facet(mean) {
            Some((f, angle)) if angle.to_degrees() <= refine_max_deg => {
                (hull.facets[f].normal, true, Some(f))
            }
            _ => (mean, false, None),
        };
        let c = Candidate {
            normal,
            drops: members.len(),
            refined,
            facet,
        };
        match out.iter_mut().find(|o| {
            (o.facet.is_some() && o.facet == c.facet)
                || o.normal.dot(c.normal).clamp(-1.0, 1.0).acos().to_degrees() < merge_deg
        }) {
            Some(o) => {
                if c.drops > o.drops {
                    o.normal = c.normal;
                    o.refined = c.refined;
                    o.facet = c.facet;
                }
                o.drops += c.drops;
            }
            None => out.push(c),
        }
    }
    out.sort_by(|a, b| {
        b.drops.cmp(&a.drops).then_with(|| {
            a.normal
                .to_array()
                .partial_cmp(&b.normal.to_array())
                .unwrap_or(std::cmp::Ordering::Equal)
        })
    });
    out
}
