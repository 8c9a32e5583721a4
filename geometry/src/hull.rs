//! The convex hull, its facets (coplanar triangles merged), support polygons and the analytic
//! quasi-static tilt margin.
//!
//! A rigid body on a flat table touches it only at points of its convex hull, so the hull is
//! exact for every question this crate asks about contact.

use glam::{DVec2, DVec3};
use parry3d::math::Vector as PVec;
use parry3d::transformation::try_convex_hull;
use thiserror::Error;

/// The hull of a point set could not be built (too few or degenerate points).
#[derive(Debug, Error)]
#[error("convex hull failed: {0}")]
pub struct HullError(pub String);

/// A planar face of the hull: the union of hull triangles sharing one supporting plane.
#[derive(Debug, Clone, PartialEq)]
pub struct Facet {
    /// Outward unit normal.
    pub normal: DVec3,
    /// Plane offset: `normal · x = offset` on the facet.
    pub offset: f64,
    /// Area of the facet.
    pub area: f64,
    /// One hull vertex on the facet (an index into the hull's vertices).
    pub vertex: u32,
}

/// The convex hull of an object, with its triangles merged into planar facets.
#[derive(Debug, Clone)]
pub struct ConvexHull {
    /// Hull vertices.
    pub vertices: Vec<DVec3>,
    /// Hull triangles, as indices into `vertices`, wound outward.
    pub triangles: Vec<[u32; 3]>,
    /// The planar facets, merged from `triangles`.
    pub facets: Vec<Facet>,
}

/// Two hull triangles belong to one facet when their normals differ by less than this.
const FACET_ANGLE: f64 = 1e-3;

impl ConvexHull {
    /// The hull of `points`, or an error when they span no volume.
    pub fn new(points: &[DVec3]) -> Result<Self, HullError> {
        let pts: Vec<PVec> = points.iter().map(|p| p.as_vec3()).collect();
        let (hv, ht) = try_convex_hull(&pts).map_err(|e| HullError(format!("{e:?}")))?;
        if ht.len() < 4 {
            return Err(HullError("degenerate (flat) point set".into()));
        }
        let vertices: Vec<DVec3> = hv.iter().map(|v| v.as_dvec3()).collect();
        let extent = bbox_diag(&vertices);
        let mut facets: Vec<Facet> = Vec::new();
        for t in &ht {
            let (a, b, c) = (
                vertices[t[0] as usize],
                vertices[t[1] as usize],
                vertices[t[2] as usize],
            );
            let n2 = (b - a).cross(c - a);
            let area = 0.5 * n2.length();
            if area <= extent * extent * 1e-14 {
                continue;
            }
            let n = n2.normalize();
            let off = n.dot(a);
            match facets.iter_mut().find(|f| {
                f.normal.dot(n) > (1.0 - FACET_ANGLE * FACET_ANGLE / 2.0)
                    && (f.offset - off).abs() < extent * 1e-5
            }) {
                Some(f) => {
                    let total = f.area + area;
                    f.normal = (f.normal * f.area + n * area).normalize();
                    f.offset = (f.offset * f.area + off * area) / total;
                    f.area = total;
                }
                None => facets.push(Facet {
                    normal: n,
                    offset: off,
                    area,
                    vertex: t[0],
                }),
            }
        }
        Ok(Self {
            vertices,
            triangles: ht,
            facets,
        })
    }

    /// Centre of mass of the solid the hull bounds, at uniform density; `None` when it has no
    /// volume. A cloud's hull stands in for the object where only points are known (CHSA,
    /// UOP-Net's resting step).
    pub fn solid_centroid(&self) -> Option<DVec3> {
        let r = self.vertices.iter().copied().sum::<DVec3>() / self.vertices.len().max(1) as f64;
        let mut vol = 0.0;
        let mut moment = DVec3::ZERO;
        for t in &self.triangles {
            let [a, b, c] = t.map(|i| self.vertices[i as usize]);
            let v = (a - r).dot((b - r).cross(c - r)) / 6.0;
            vol += v;
            moment += v * (r + a + b + c) / 4.0;
        }
        (vol.abs() > 0.0).then(|| moment / vol)
    }

    /// Support height: the largest `n · v` over hull vertices.
    pub fn support(&self, n: DVec3) -> f64 {
        self.vertices
            .iter()
            .map(|v| n.dot(*v))
            .fold(f64::NEG_INFINITY, f64::max)
    }

    /// Smallest `n · v`: with `support`, the extent along `n`.
    pub fn min_along(&self, n: DVec3) -> f64 {
        self.vertices
            .iter()
            .map(|v| n.dot(*v))
            .fold(f64::INFINITY, f64::min)
    }

    /// The facet whose outward normal is closest to `dir`, with the angle in radians.
    pub fn nearest_facet(&self, dir: DVec3) -> Option<(usize, f64)> {
        let d = dir.normalize();
        self.facets
            .iter()
            .enumerate()
            .map(|(i, f)| (i, f.normal.dot(d).clamp(-1.0, 1.0).acos()))
            .min_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)))
    }

    /// The support polygon for resting on the plane with outward normal `n`: the 2-D convex hull
    /// of the hull vertices within `tol` of the supporting plane, in the basis `plane_basis(n)`,
    /// counter-clockwise.
    pub fn support_polygon(&self, n: DVec3, tol: f64) -> Vec<DVec2> {
        let h = self.support(n);
        let (u, v) = plane_basis(n);
        let pts: Vec<DVec2> = self
            .vertices
            .iter()
            .filter(|p| n.dot(**p) >= h - tol)
            .map(|p| DVec2::new(u.dot(*p), v.dot(*p)))
            .collect();
        convex_hull_2d(pts)
    }

    /// Analytic quasi-static tilt margin for resting on plane `n` with centre of mass `com`:
    /// the table tilt at which the gravity line through the centre of mass leaves the support
    /// polygon, atan(d / h) with d the distance from the projected centre of mass to the nearest
    /// polygon edge and h its height above the table. Negative when it cannot stand at all.
    /// Also returns the weakest direction (unit, in the object frame, in the plane): the way the
    /// object tips first.
    pub fn tilt_margin(&self, n: DVec3, com: DVec3) -> (f64, DVec3) {
        tilt_margin_among(&self.vertices, bbox_diag(&self.vertices), n, com)
    }
}

/// [`ConvexHull::tilt_margin`] over `vertices`, a subset of a hull's vertices (`extent` the
/// hull's [`bbox_diag`]) that holds every vertex within `extent · 1e-4` of the top along `n`:
/// the same result as over the whole hull.
pub fn tilt_margin_among(vertices: &[DVec3], extent: f64, n: DVec3, com: DVec3) -> (f64, DVec3) {
    let top = vertices
        .iter()
        .map(|v| n.dot(*v))
        .fold(f64::NEG_INFINITY, f64::max);
    let (u, v) = plane_basis(n);
    let tol = extent * 1e-4;
    let poly = convex_hull_2d(
        vertices
            .iter()
            .filter(|p| n.dot(**p) >= top - tol)
            .map(|p| DVec2::new(u.dot(*p), v.dot(*p)))
            .collect(),
    );
    let height = top - n.dot(com);
    let c = DVec2::new(u.dot(com), v.dot(com));
    if poly.len() < 3 || height <= 0.0 {
        // Resting on an edge or a vertex: no area to stand on.
        let dir = poly
            .first()
            .map(|p| (*p - c).normalize_or_zero())
            .unwrap_or(DVec2::X);
        return (-90.0, u * dir.x + v * dir.y);
    }
    let (dist, nearest) = signed_distance_to_polygon(&poly, c);
    let margin = dist.atan2(height).to_degrees();
    let dir2 = if dist >= 0.0 {
        (nearest - c).normalize_or_zero()
    } else {
        (c - nearest).normalize_or_zero()
    };
    (margin, u * dir2.x + v * dir2.y)
}

/// The edge graph of a convex hull: for every vertex, its neighbours along hull edges.
#[derive(Debug, Clone, Default)]
pub struct HullGraph {
    /// `neighbours[start[v]..start[v + 1]]` are the neighbours of vertex `v`, ascending.
    start: Vec<u32>,
    neighbours: Vec<u32>,
    /// Vertices that no triangle uses: always looked at, since the graph cannot reach them.
    isolated: Vec<u32>,
}

impl HullGraph {
    /// The graph of `vertices` hull vertices joined by the edges of `triangles`.
    pub fn new(vertices: usize, triangles: &[[u32; 3]]) -> Self {
        let mut adj: Vec<Vec<u32>> = vec![Vec::new(); vertices];
        for t in triangles {
            for (a, b) in [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])] {
                if (a as usize) < vertices && (b as usize) < vertices && a != b {
                    adj[a as usize].push(b);
                    adj[b as usize].push(a);
                }
            }
        }
        let mut start = Vec::with_capacity(vertices + 1);
        let mut neighbours = Vec::new();
        let mut isolated = Vec::new();
        start.push(0);
        for (v, n) in adj.iter_mut().enumerate() {
            n.sort_unstable();
            n.dedup();
            if n.is_empty() {
                isolated.push(v as u32);
            }
            neighbours.extend_from_slice(n);
            start.push(neighbours.len() as u32);
        }
        Self {
            start,
            neighbours,
            isolated,
        }
    }

    /// Number of vertices.
    pub fn len(&self) -> usize {
        self.start.len().saturating_sub(1)
    }

    /// Whether the graph has no vertices.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Vertices that no triangle uses.
    pub fn isolated(&self) -> &[u32] {
        &self.isolated
    }

    /// The neighbours of vertex `v`.
    pub fn neighbours(&self, v: usize) -> &[u32] {
        &self.neighbours[self.start[v] as usize..self.start[v + 1] as usize]
    }
}

/// Diagonal of the axis-aligned bounding box of `v`: the length scale for tolerances.
pub fn bbox_diag(v: &[DVec3]) -> f64 {
    let lo = v.iter().fold(DVec3::splat(f64::INFINITY), |a, b| a.min(*b));
    let hi = v
        .iter()
        .fold(DVec3::splat(f64::NEG_INFINITY), |a, b| a.max(*b));
    (hi - lo).length()
}

/// A right-handed orthonormal basis (u, v) of the plane orthogonal to `n`, deterministic in `n`.
pub fn plane_basis(n: DVec3) -> (DVec3, DVec3) {
    let a = if n.x.abs() < 0.9 { DVec3::X } else { DVec3::Y };
    let u = n.cross(a).normalize();
    let v = n.cross(u);
    (u, v)
}

/// Andrew's monotone chain; returns the hull counter-clockwise without collinear points.
pub fn convex_hull_2d(mut pts: Vec<DVec2>) -> Vec<DVec2> {
    pts.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
    pts.dedup();
    if pts.len() < 3 {
        return pts;
    }
    let cross = |o: DVec2, a: DVec2, b: DVec2| (a - o).perp_dot(b - o);
    let mut hull: Vec<DVec2> = Vec::with_capacity(pts.len() + 1);
    for &p in &pts {
        while hull.len() >= 2 && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0 {
            hull.pop();
        }
        hull.push(p);
    }
    let lower = hull.len() + 1;
    for &p in pts.iter().rev().skip(1) {
        while hull.len() >= lower && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0 {
            hull.pop();
        }
        hull.push(p);
    }
    hull.pop();
    hull
}

/// Distance from `p` to the boundary of a counter-clockwise convex polygon (positive inside),
/// and the nearest boundary point.
pub fn signed_distance_to_polygon(poly: &[DVec2], p: DVec2) -> (f64, DVec2) {
    let mut best = (f64::INFINITY, p);
    let mut inside = true;
    for i in 0..poly.len() {
        let a = poly[i];
        let b = poly[(i + 1) % poly.len()];
        let ab = b - a;
        if ab.perp_dot(p - a) < 0.0 {
            inside = false;
        }
        let t = ((p - a).dot(ab) / ab.length_squared()).clamp(0.0, 1.0);
        let q = a + ab * t;
        let d = (p - q).length();
        if d < best.0 {
            best = (d, q);
        }
    }
    if inside {
        best
    } else {
        (-best.0, best.1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn box_points(sx: f64, sy: f64, sz: f64) -> Vec<DVec3> {
        let mut v = Vec::new();
        for &x in &[-sx / 2.0, sx / 2.0] {
            for &y in &[-sy / 2.0, sy / 2.0] {
                for &z in &[-sz / 2.0, sz / 2.0] {
                    v.push(DVec3::new(x, y, z));
                }
            }
        }
        v
    }

    #[test]
    fn box_has_six_facets_and_textbook_margins() {
        let h = ConvexHull::new(&box_points(0.1, 0.2, 0.3)).unwrap();
        assert_eq!(h.facets.len(), 6);
        // Standing on -z: half-width 0.05 over height 0.15 → atan(1/3).
        let (m, dir) = h.tilt_margin(-DVec3::Z, DVec3::ZERO);
        assert!(
            (m - (0.05f64 / 0.15).atan().to_degrees()).abs() < 1e-3,
            "{m}"
        );
        assert!(
            dir.x.abs() > 0.999,
            "weakest direction is along the short side: {dir:?}"
        );
        // Off-centre mass beyond the edge cannot stand.
        let (m, _) = h.tilt_margin(-DVec3::Z, DVec3::new(0.07, 0.0, 0.0));
        assert!(m < 0.0);
    }

    #[test]
    fn polygon_distance() {
        let sq = convex_hull_2d(vec![
            DVec2::new(0.0, 0.0),
            DVec2::new(2.0, 0.0),
            DVec2::new(2.0, 2.0),
            DVec2::new(0.0, 2.0),
            DVec2::new(1.0, 1.0),
        ]);
        assert_eq!(sq.len(), 4);
        let (d, _) = signed_distance_to_polygon(&sq, DVec2::new(1.0, 0.5));
        assert!((d - 0.5).abs() < 1e-12);
        let (d, _) = signed_distance_to_polygon(&sq, DVec2::new(3.0, 1.0));
        assert!((d + 1.0).abs() < 1e-12);
    }
}
