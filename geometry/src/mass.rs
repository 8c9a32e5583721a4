//! Mass properties from the mesh volume at uniform density, with a stated policy for meshes that
//! are not one clean closed surface.
//!
//! Policy (recorded as [`MassSource`] in every annotation):
//! 1. Vertices are welded within each declared part (OBJ object, glTF primitive, ...) and each
//!    part is split into connected shells.
//! 2. A shell whose every edge is shared by exactly two triangles is *closed*; its triangles are
//!    re-oriented consistently (breadth-first over shared edges) and flipped outward if its
//!    signed volume is negative. Inconsistent winding is therefore repaired, not rejected.
//! 3. All shells closed and pairwise disjoint bounding boxes → exact volume integrals
//!    (`Volume`); one closed shell is the common case.
//! 4. All shells closed but some overlap (convex decompositions such as every random_urdfs
//!    object, a mug body and its handle) → the *union* of the shells' interiors, voxelised by
//!    ray parity per shell (`UnionVoxels`); summing the shells would count overlaps twice.
//! 5. Any open shell → the solid convex hull of all vertices (`Hull`): an open surface bounds no
//!    volume, and the hull is the solid the object behaves like when it rests on a table.

use crate::mesh::Mesh;
use glam::{DMat3, DVec3};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;

/// Which volume the mass properties were integrated over (policy steps 3-5 above).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MassSource {
    /// The mesh's own closed, disjoint shells (exact volume integrals).
    Volume,
    /// The union of overlapping closed shells, voxelised.
    UnionVoxels,
    /// The solid convex hull of all vertices (some shell is open).
    Hull,
}

impl MassSource {
    /// The name annotations store (`volume`, `union_voxels`, `hull`).
    pub fn name(&self) -> &'static str {
        match self {
            MassSource::Volume => "volume",
            MassSource::UnionVoxels => "union_voxels",
            MassSource::Hull => "hull",
        }
    }
}

/// Mass, centre of mass and inertia of a mesh at uniform density.
#[derive(Debug, Clone, PartialEq)]
pub struct MassProps {
    /// Which volume they were computed from.
    pub source: MassSource,
    /// Volume, in the cube of the mesh's length unit.
    pub volume: f64,
    /// Mass: density × volume.
    pub mass: f64,
    /// Centre of mass, in the mesh's frame and units.
    pub com: DVec3,
    /// Inertia tensor about the centre of mass.
    pub inertia: DMat3,
    /// Connected shells found, and how many of them were closed.
    pub shells: usize,
    /// How many of `shells` were closed.
    pub closed_shells: usize,
    /// Triangles whose winding had to be flipped to make their shell consistent and outward.
    pub flipped_triangles: usize,
}

/// Accumulates volume, first and second moments of a closed, outward-wound triangle set by the
/// signed-tetrahedron decomposition (each triangle with the origin).
#[derive(Clone, Copy)]
struct Moments {
    vol: f64,
    first: DVec3,
    /// ∫ x xᵀ dV
    second: DMat3,
}

// Not derived: glam's `DMat3::default()` is the identity.
impl Default for Moments {
    fn default() -> Self {
        Self {
            vol: 0.0,
            first: DVec3::ZERO,
            second: DMat3::ZERO,
        }
    }
}

impl Moments {
    fn add_triangle(&mut self, a: DVec3, b: DVec3, c: DVec3) {
        let det = a.dot(b.cross(c));
        self.vol += det / 6.0;
        self.first += det * (a + b + c) / 24.0;
        // ∫ over the tetrahedron (0,a,b,c) of x xᵀ = det/120 · (Σ v vᵀ + (Σ v)(Σ v)ᵀ)
        let s = a + b + c;
        let outer = |u: DVec3, v: DVec3| DMat3::from_cols(u * v.x, u * v.y, u * v.z);
        let m = outer(a, a) + outer(b, b) + outer(c, c) + outer(s, s);
        self.second += m * (det / 120.0);
    }

    fn add(&mut self, o: &Moments) {
        self.vol += o.vol;
        self.first += o.first;
        self.second += o.second;
    }

    fn into_props(self, density: f64, source: MassSource) -> Option<MassProps> {
        if !(self.vol.is_finite() && self.vol > 0.0) {
            return None;
        }
        let com = self.first / self.vol;
        // Second moment about the centre of mass, then I = tr(C)·Id − C.
        let c = (self.second - DMat3::from_cols(com * com.x, com * com.y, com * com.z) * self.vol)
            * density;
        let tr = c.x_axis.x + c.y_axis.y + c.z_axis.z;
        let inertia = DMat3::from_diagonal(DVec3::splat(tr)) - c;
        Some(MassProps {
            source,
            volume: self.vol,
            mass: self.vol * density,
            com,
            inertia,
            shells: 0,
            closed_shells: 0,
            flipped_triangles: 0,
        })
    }
}

struct Shell {
    tris: Vec<[u32; 3]>,
    closed: bool,
}

/// Welds vertices closer than `tol` (by grid rounding) within each declared part and returns
/// the triangle list on the welded vertex indices, with degenerate triangles removed. Parts are
/// welded separately: touching parts of a decomposition share positions, and joining them would
/// make one non-manifold shell out of several closed ones.
fn weld(mesh: &Mesh, tol: f64) -> (Vec<DVec3>, Vec<[u32; 3]>) {
    let mut map: HashMap<(usize, [i64; 3]), u32> = HashMap::new();
    let mut verts = Vec::new();
    let mut tris = Vec::with_capacity(mesh.triangles.len());
    for (part, range) in mesh.parts.iter().enumerate() {
        for t in &mesh.triangles[range.clone()] {
            let w = t.map(|i| {
                let v = mesh.vertices[i as usize];
                let key = (
                    part,
                    [
                        (v[0] / tol).round() as i64,
                        (v[1] / tol).round() as i64,
                        (v[2] / tol).round() as i64,
                    ],
                );
                *map.entry(key).or_insert_with(|| {
                    verts.push(DVec3::from_array(v));
                    (verts.len() - 1) as u32
                })
            });
            if w[0] != w[1] && w[1] != w[2] && w[0] != w[2] {
                tris.push(w);
            }
        }
    }
    (verts, tris)
}

fn edge_key(a: u32, b: u32) -> (u32, u32) {
    if a < b {
        (a, b)
    } else {
        (b, a)
    }
}

/// Splits into connected shells and orients each closed one consistently (not yet outward).
fn shells(tris: &[[u32; 3]], flipped: &mut usize) -> Vec<Shell> {
    // Edge → triangles using it. A sorted Vec keeps this deterministic and compact.
    let mut edges: Vec<((u32, u32), u32)> = Vec::with_capacity(tris.len() * 3);
    for (i, t) in tris.iter().enumerate() {
        for k in 0..3 {
            edges.push((edge_key(t[k], t[(k + 1) % 3]), i as u32));
        }
    }
    edges.sort_unstable();
    let mut neighbours: Vec<Vec<u32>> = vec![Vec::new(); tris.len()];
    let mut manifold_ok = vec![true; tris.len()];
    let mut i = 0;
    while i < edges.len() {
        let mut j = i;
        while j < edges.len() && edges[j].0 == edges[i].0 {
            j += 1;
        }
        let users = &edges[i..j];
        if users.len() == 2 {
            let (a, b) = (users[0].1, users[1].1);
            neighbours[a as usize].push(b);
            neighbours[b as usize].push(a);
        } else {
            for u in users {
                manifold_ok[u.1 as usize] = false;
            }
            // Boundary or non-manifold edges still connect triangles into one shell.
            for w in users.windows(2) {
                neighbours[w[0].1 as usize].push(w[1].1);
                neighbours[w[1].1 as usize].push(w[0].1);
            }
        }
        i = j;
    }

    let mut out = Vec::new();
    let mut seen = vec![false; tris.len()];
    let mut oriented: Vec<[u32; 3]> = tris.to_vec();
    for start in 0..tris.len() {
        if seen[start] {
            continue;
        }
        let mut queue = std::collections::VecDeque::from([start]);
        seen[start] = true;
        let mut members = Vec::new();
        let mut closed = true;
        while let Some(t) = queue.pop_front() {
            members.push(t);
            closed &= manifold_ok[t];
            for &n in &neighbours[t] {
                let n = n as usize;
                if seen[n] {
                    continue;
                }
                seen[n] = true;
                // Consistent neighbours traverse their shared edge in opposite directions.
                if manifold_ok[t] && manifold_ok[n] && same_direction(&oriented[t], &oriented[n]) {
                    oriented[n].swap(1, 2);
                    *flipped += 1;
                }
                queue.push_back(n);
            }
        }
        members.sort_unstable();
        out.push(Shell {
            tris: members.iter().map(|&m| oriented[m]).collect(),
            closed,
        });
    }
    out
}

/// True when `a` and `b` share an edge that both traverse in the same direction.
fn same_direction(a: &[u32; 3], b: &[u32; 3]) -> bool {
    for k in 0..3 {
        let (p, q) = (a[k], a[(k + 1) % 3]);
        for m in 0..3 {
            if b[m] == p && b[(m + 1) % 3] == q {
                return true;
            }
        }
    }
    false
}

fn moments_of(verts: &[DVec3], tris: &[[u32; 3]]) -> Moments {
    let mut m = Moments::default();
    for t in tris {
        m.add_triangle(
            verts[t[0] as usize],
            verts[t[1] as usize],
            verts[t[2] as usize],
        );
    }
    m
}

fn aabb(verts: &[DVec3], tris: &[[u32; 3]]) -> (DVec3, DVec3) {
    let mut lo = DVec3::splat(f64::INFINITY);
    let mut hi = DVec3::splat(f64::NEG_INFINITY);
    for t in tris {
        for &i in t {
            lo = lo.min(verts[i as usize]);
            hi = hi.max(verts[i as usize]);
        }
    }
    (lo, hi)
}

/// Mass properties of `mesh` (assumed in metres) at `density`, following the module policy.
/// `hull` is the convex hull `(vertices, triangles)` used by the open-mesh fallback.
pub fn mass_properties(
    mesh: &Mesh,
    density: f64,
    hull: (&[DVec3], &[[u32; 3]]),
    voxel_resolution: usize,
) -> Option<MassProps> {
    let extent = mesh.max_extent();
    let (verts, tris) = weld(mesh, extent * 1e-7);
    let mut flipped = 0;
    let mut shells = shells(&tris, &mut flipped);
    let n_shells = shells.len();
    let closed_shells = shells.iter().filter(|s| s.closed).count();

    let mut props = if closed_shells == n_shells && n_shells > 0 {
        for s in &mut shells {
            if moments_of(&verts, &s.tris).vol < 0.0 {
                for t in &mut s.tris {
                    t.swap(1, 2);
                }
                flipped += s.tris.len();
            }
        }
        let boxes: Vec<_> = shells.iter().map(|s| aabb(&verts, &s.tris)).collect();
        let overlapping = (0..boxes.len()).any(|i| {
            (i + 1..boxes.len()).any(|j| {
                let (a, b) = (boxes[i], boxes[j]);
                a.0.cmple(b.1).all() && b.0.cmple(a.1).all()
            })
        });
        if overlapping {
            let shell_tris: Vec<&[[u32; 3]]> = shells.iter().map(|s| s.tris.as_slice()).collect();
            union_voxels(&verts, &shell_tris, voxel_resolution)
                .into_props(density, MassSource::UnionVoxels)?
        } else {
            let mut m = Moments::default();
            for s in &shells {
                m.add(&moments_of(&verts, &s.tris));
            }
            m.into_props(density, MassSource::Volume)?
        }
    } else {
        moments_of(hull.0, hull.1).into_props(density, MassSource::Hull)?
    };
    props.shells = n_shells;
    props.closed_shells = closed_shells;
    props.flipped_triangles = flipped;
    Some(props)
}

/// Moments of the union of closed shells, by voxel columns along z: each column's crossings
/// with a shell, sorted, pair up into inside intervals (ray parity); intervals of all shells are
/// merged so overlaps count once. Exact along z, voxel-accurate in x and y.
fn union_voxels(verts: &[DVec3], shells: &[&[[u32; 3]]], resolution: usize) -> Moments {
    let mut lo = DVec3::splat(f64::INFINITY);
    let mut hi = DVec3::splat(f64::NEG_INFINITY);
    for s in shells {
        let (a, b) = aabb(verts, s);
        lo = lo.min(a);
        hi = hi.max(b);
    }
    let size = hi - lo;
    let cell = size.x.max(size.y) / resolution as f64;
    let nx = ((size.x / cell).ceil() as usize).max(1);
    let ny = ((size.y / cell).ceil() as usize).max(1);
    // Column centres offset by an irrational fraction so rays almost never graze an edge.
    let off = (
        0.5 + 1e-4 * std::f64::consts::SQRT_2,
        0.5 + 1e-4 * std::f64::consts::PI,
    );
    let col_x = |i: usize| lo.x + (i as f64 + off.0) * cell;
    let col_y = |j: usize| lo.y + (j as f64 + off.1) * cell;

    let mut columns: Vec<Vec<(f64, f64)>> = vec![Vec::new(); nx * ny];
    let mut crossings: Vec<Vec<f64>> = vec![Vec::new(); nx * ny];
    for s in shells {
        for c in crossings.iter_mut() {
            c.clear();
        }
        for t in s.iter() {
            let (a, b, c) = (
                verts[t[0] as usize],
                verts[t[1] as usize],
                verts[t[2] as usize],
            );
            let tmin = a.min(b).min(c);
            let tmax = a.max(b).max(c);
            let i0 = (((tmin.x - lo.x) / cell - off.0).ceil().max(0.0)) as usize;
            let i1 = (((tmax.x - lo.x) / cell - off.0).floor()) as isize;
            let j0 = (((tmin.y - lo.y) / cell - off.1).ceil().max(0.0)) as usize;
            let j1 = (((tmax.y - lo.y) / cell - off.1).floor()) as isize;
            if i1 < 0 || j1 < 0 {
                continue;
            }
            let d = (b.x - a.x) * (c.y - a.y) - (c.x - a.x) * (b.y - a.y);
            if d.abs() < 1e-300 {
                continue; // vertical triangle: parallel to the column rays
            }
            for i in i0..=(i1 as usize).min(nx - 1) {
                for j in j0..=(j1 as usize).min(ny - 1) {
                    let (px, py) = (col_x(i), col_y(j));
                    let u = ((b.x - px) * (c.y - py) - (c.x - px) * (b.y - py)) / d;
                    let v = ((c.x - px) * (a.y - py) - (a.x - px) * (c.y - py)) / d;
                    let w = 1.0 - u - v;
                    if u >= 0.0 && v >= 0.0 && w >= 0.0 {
                        crossings[i * ny + j].push(u * a.z + v * b.z + w * c.z);
                    }
                }
            }
        }
        for (k, c) in crossings.iter_mut().enumerate() {
            c.sort_unstable_by(f64::total_cmp);
            for pair in c.chunks_exact(2) {
                columns[k].push((pair[0], pair[1]));
            }
        }
    }

    let area = cell * cell;
    let mut m = Moments::default();
    for i in 0..nx {
        for j in 0..ny {
            let col = &mut columns[i * ny + j];
            if col.is_empty() {
                continue;
            }
            col.sort_unstable_by(|a, b| a.0.total_cmp(&b.0));
            let (x, y) = (
                lo.x + (i as f64 + 0.5) * cell,
                lo.y + (j as f64 + 0.5) * cell,
            );
            let mut merged: Vec<(f64, f64)> = Vec::new();
            for &(z0, z1) in col.iter() {
                match merged.last_mut() {
                    Some(last) if z0 <= last.1 => last.1 = last.1.max(z1),
                    _ => merged.push((z0, z1)),
                }
            }
            for (z0, z1) in merged {
                // A box of cell × cell × (z1 − z0) centred at (x, y, zc).
                let h = z1 - z0;
                let vol = area * h;
                let zc = 0.5 * (z0 + z1);
                let c = DVec3::new(x, y, zc);
                m.vol += vol;
                m.first += c * vol;
                let own = DVec3::new(cell * cell, cell * cell, h * h) * (vol / 12.0);
                m.second +=
                    DMat3::from_cols(c * c.x, c * c.y, c * c.z) * vol + DMat3::from_diagonal(own);
            }
        }
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cube(c: [f64; 3], s: f64) -> Mesh {
        let h = s / 2.0;
        let mut v = Vec::new();
        for &z in &[-h, h] {
            for &y in &[-h, h] {
                for &x in &[-h, h] {
                    v.push([c[0] + x, c[1] + y, c[2] + z]);
                }
            }
        }
        let t = vec![
            [0, 2, 1],
            [1, 2, 3],
            [4, 5, 6],
            [5, 7, 6],
            [0, 1, 4],
            [1, 5, 4],
            [2, 6, 3],
            [3, 6, 7],
            [0, 4, 2],
            [2, 4, 6],
            [1, 3, 5],
            [3, 7, 5],
        ];
        Mesh::new(v, t)
    }

    fn no_hull() -> (&'static [DVec3], &'static [[u32; 3]]) {
        (&[], &[])
    }

    #[test]
    fn unit_cube_exact() {
        let p = mass_properties(&cube([1.0, 2.0, 3.0], 1.0), 1000.0, no_hull(), 64).unwrap();
        assert_eq!(p.source, MassSource::Volume);
        assert!((p.volume - 1.0).abs() < 1e-12);
        assert!((p.com - DVec3::new(1.0, 2.0, 3.0)).length() < 1e-12);
        // I = m s² / 6 on the diagonal.
        assert!(
            (p.inertia.x_axis.x - 1000.0 / 6.0).abs() < 1e-9,
            "{:?}",
            p.inertia
        );
        assert!(p.inertia.x_axis.y.abs() < 1e-9);
    }

    #[test]
    fn inverted_and_half_flipped_winding_is_repaired() {
        let mut m = cube([0.0; 3], 2.0);
        for t in m.triangles.iter_mut().take(5) {
            t.swap(1, 2);
        }
        let p = mass_properties(&m, 1.0, no_hull(), 64).unwrap();
        assert!((p.volume - 8.0).abs() < 1e-12, "{}", p.volume);
        assert!(p.flipped_triangles > 0);
        for t in m.triangles.iter_mut() {
            t.swap(1, 2);
        }
        let p = mass_properties(&m, 1.0, no_hull(), 64).unwrap();
        assert!((p.volume - 8.0).abs() < 1e-12);
    }

    #[test]
    fn overlapping_parts_are_unioned_not_summed() {
        // Two unit cubes overlapping by half: union volume 1.5, centre at x = 0.25.
        let mut m = cube([0.0; 3], 1.0);
        m.append(&cube([0.5, 0.0, 0.0], 1.0));
        let p = mass_properties(&m, 1.0, no_hull(), 128).unwrap();
        assert_eq!(p.source, MassSource::UnionVoxels);
        assert!((p.volume - 1.5).abs() < 0.02, "{}", p.volume);
        assert!((p.com.x - 0.25).abs() < 0.01, "{:?}", p.com);
        // Disjoint parts keep the exact integral.
        let mut m = cube([0.0; 3], 1.0);
        m.append(&cube([3.0, 0.0, 0.0], 1.0));
        let p = mass_properties(&m, 1.0, no_hull(), 64).unwrap();
        assert_eq!(p.source, MassSource::Volume);
        assert!((p.volume - 2.0).abs() < 1e-12);
        assert!((p.com.x - 1.5).abs() < 1e-12);
    }

    #[test]
    fn open_mesh_falls_back_to_hull() {
        let mut m = cube([0.0; 3], 1.0);
        m.triangles.truncate(10);
        m.parts = std::iter::once(0..10).collect();
        let closed = cube([0.0; 3], 1.0);
        let hv: Vec<DVec3> = closed
            .vertices
            .iter()
            .map(|v| DVec3::from_array(*v))
            .collect();
        let p = mass_properties(&m, 1.0, (&hv, &closed.triangles), 64).unwrap();
        assert_eq!(p.source, MassSource::Hull);
        assert!((p.volume - 1.0).abs() < 1e-12);
        assert_eq!(p.closed_shells, 0);
    }
}
