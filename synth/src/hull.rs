//! Convex hulls of point sets (incremental algorithm) and random convex polytopes.
//!
//! This is not `uop_geometry::hull` (parry's builder, in f32): generated polytopes are meshes
//! whose bytes are the dataset's, so they keep this exact f64 builder, which emits a closed,
//! outward-wound part with only the hull vertices, in order of first use. Building them with
//! parry would change every generated polytope's vertices (f32 rounding) and triangulation.

use super::catalog::unit;
use super::check::check_closed;
use super::primitives::box_mesh;
use rand::RngCore;
use std::collections::HashMap;
use uop_geometry::mesh::{cross, dot, norm, sub, Mesh};

struct Face {
    v: [usize; 3],
    /// Unit outward normal and plane offset: the face's plane is `n·x = d`.
    n: [f64; 3],
    d: f64,
    alive: bool,
}

struct Hull<'a> {
    points: &'a [[f64; 3]],
    faces: Vec<Face>,
    /// Directed edge → the live face that has it. Used only for look-ups, never iterated,
    /// so the output does not depend on hash order.
    edges: HashMap<(usize, usize), usize>,
    min_normal: f64,
}

impl Hull<'_> {
    /// `None` if the face is degenerate or an edge is already taken (the surface would stop
    /// being a manifold: only possible for near-degenerate input).
    fn add(&mut self, a: usize, b: usize, c: usize) -> Option<()> {
        let p = self.points;
        let nrm = cross(sub(p[b], p[a]), sub(p[c], p[a]));
        let len = norm(nrm);
        if len.is_nan() || len <= self.min_normal {
            return None;
        }
        let n = [nrm[0] / len, nrm[1] / len, nrm[2] / len];
        let id = self.faces.len();
        for e in [(a, b), (b, c), (c, a)] {
            if self.edges.insert(e, id).is_some() {
                return None;
            }
        }
        self.faces.push(Face {
            v: [a, b, c],
            n,
            d: dot(n, p[a]),
            alive: true,
        });
        Some(())
    }

    fn remove(&mut self, f: usize) {
        self.faces[f].alive = false;
        let [a, b, c] = self.faces[f].v;
        for e in [(a, b), (b, c), (c, a)] {
            self.edges.remove(&e);
        }
    }
}

/// Index of the first maximum of `key` over `0..n`.
fn argmax(n: usize, key: impl Fn(usize) -> f64) -> usize {
    let mut best = 0;
    let mut best_key = key(0);
    for i in 1..n {
        let k = key(i);
        if k > best_key {
            best = i;
            best_key = k;
        }
    }
    best
}

/// Convex hull of `points` as one closed, outward-wound part containing only the hull
/// vertices (in order of first use).
///
/// `None` when the points are (nearly) coplanar or so degenerate that the hull cannot be
/// built reliably; callers with random input simply draw new points. Points within a
/// relative 1e-10 of a face count as inside, so exactly coplanar hull points (a cube's
/// corners) are handled: their faces are split into coplanar triangles.
pub fn convex_hull(points: &[[f64; 3]]) -> Option<Mesh> {
    let n = points.len();
    if n < 4 || points.iter().any(|p| p.iter().any(|c| !c.is_finite())) {
        return None;
    }
    let mut lo = points[0];
    let mut hi = points[0];
    for p in points {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    let scale = norm(sub(hi, lo));
    if scale.is_nan() || scale <= 0.0 {
        return None;
    }
    let eps = scale * 1e-10;

    // Initial tetrahedron from extreme points, so its volume is far from degenerate.
    let i0 = argmax(n, |i| -points[i][0]);
    let p0 = points[i0];
    let i1 = argmax(n, |i| norm(sub(points[i], p0)));
    let axis = sub(points[i1], p0);
    let i2 = argmax(n, |i| norm(cross(axis, sub(points[i], p0))));
    let base = cross(axis, sub(points[i2], p0));
    if norm(base) <= eps * scale {
        return None;
    }
    let i3 = argmax(n, |i| dot(base, sub(points[i], p0)).abs());
    let height = dot(base, sub(points[i3], p0)) / norm(base);
    if height.abs() <= eps * 1e3 {
        return None;
    }

    let mut hull = Hull {
        points,
        faces: Vec::with_capacity(4 * n),
        edges: HashMap::new(),
        min_normal: (scale * 1e-12).powi(2),
    };
    let seed = if height > 0.0 {
        // i3 lies on the side `base` points to, so (i0, i1, i2) faces inward: flip it.
        [[i0, i2, i1], [i2, i0, i3], [i1, i2, i3], [i0, i1, i3]]
    } else {
        [[i0, i1, i2], [i1, i0, i3], [i2, i1, i3], [i0, i2, i3]]
    };
    for [a, b, c] in seed {
        hull.add(a, b, c)?;
    }

    let mut visible = Vec::new();
    let mut is_visible = Vec::new();
    let mut horizon = Vec::new();
    for (p, &pt) in points.iter().enumerate() {
        if [i0, i1, i2, i3].contains(&p) {
            continue;
        }
        visible.clear();
        visible.extend(
            (0..hull.faces.len()).filter(|&f| {
                hull.faces[f].alive && dot(hull.faces[f].n, pt) - hull.faces[f].d > eps
            }),
        );
        if visible.is_empty() {
            continue;
        }
        is_visible.clear();
        is_visible.resize(hull.faces.len(), false);
        for &f in &visible {
            is_visible[f] = true;
        }
        horizon.clear();
        for &f in &visible {
            let [a, b, c] = hull.faces[f].v;
            for (x, y) in [(a, b), (b, c), (c, a)] {
                let twin = *hull.edges.get(&(y, x))?;
                if !is_visible[twin] {
                    horizon.push((x, y));
                }
            }
        }
        for &f in &visible {
            hull.remove(f);
        }
        for &(x, y) in &horizon {
            hull.add(x, y, p)?;
        }
    }

    let mut remap = vec![u32::MAX; n];
    let mut vertices = Vec::new();
    let mut triangles = Vec::new();
    for f in hull.faces.iter().filter(|f| f.alive) {
        // Every input point must be inside; a violation means tolerance trouble.
        if points.iter().any(|q| dot(f.n, *q) - f.d > eps * 10.0) {
            return None;
        }
        triangles.push(f.v.map(|v| {
            if remap[v] == u32::MAX {
                remap[v] = vertices.len() as u32;
                vertices.push(points[v]);
            }
            remap[v]
        }));
    }
    let mesh = Mesh::new(vertices, triangles);
    check_closed(&mesh).ok()?;
    Some(mesh)
}

/// A point uniformly distributed in the unit ball, or on the unit sphere.
fn ball_point<R: RngCore + ?Sized>(rng: &mut R, on_surface: bool) -> [f64; 3] {
    loop {
        let p = [
            2.0 * unit(rng) - 1.0,
            2.0 * unit(rng) - 1.0,
            2.0 * unit(rng) - 1.0,
        ];
        let r = norm(p);
        // Near the centre the direction is too poorly resolved to project.
        if r <= 1.0 && r > 1e-3 {
            return if on_surface { p.map(|c| c / r) } else { p };
        }
    }
}

/// Hull of `n_points` random points in (or on) the unit ball; redraws the points until the
/// hull builds, which for random doubles is almost always the first draw.
fn random_unit_hull<R: RngCore + ?Sized>(rng: &mut R, n_points: usize, on_surface: bool) -> Mesh {
    let n = n_points.max(4);
    for _ in 0..64 {
        let pts: Vec<[f64; 3]> = (0..n).map(|_| ball_point(rng, on_surface)).collect();
        if let Some(m) = convex_hull(&pts) {
            return m;
        }
    }
    // Unreachable with a working rng; a box keeps callers total.
    box_mesh(1.0, 1.0, 1.0)
}

/// Hull of `n_points` (at least 4) random points uniformly inside a ball of radius 5 cm
/// centred at the origin.
pub fn convex_polytope<R: RngCore + ?Sized>(rng: &mut R, n_points: usize) -> Mesh {
    let mut m = random_unit_hull(rng, n_points, false);
    for v in &mut m.vertices {
        *v = v.map(|c| c * 0.05);
    }
    m
}

/// Hull of `n_points` random points in the unit ball (`on_surface`: on the unit sphere, so
/// every point is a vertex and the polytope is rounder), stretched per axis so that its
/// bounding box is exactly `size` and centred at the origin.
pub fn convex_polytope_fit<R: RngCore + ?Sized>(
    rng: &mut R,
    n_points: usize,
    size: [f64; 3],
    on_surface: bool,
) -> Mesh {
    let mut m = random_unit_hull(rng, n_points, on_surface);
    let (lo, hi) = m.bounds().expect("a hull has vertices");
    for v in &mut m.vertices {
        for k in 0..3 {
            // A positive per-axis scale keeps convexity and the winding.
            v[k] = (v[k] - (lo[k] + hi[k]) / 2.0) * size[k] / (hi[k] - lo[k]);
        }
    }
    m
}
