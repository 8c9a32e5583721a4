//! Which side of each triangle is the outside, where the mesh says so unambiguously.
//!
//! A camera can only see a closed solid from outside, and from outside the first surface a ray
//! meets is always entered, never left. So a first hit on the inner side of a triangle of a
//! closed, consistently wound shell means the ray started inside the solid (a camera inside the
//! object) or slipped through a crack between triangles in f32; both hits are dropped. Open or
//! inconsistently wound shells have no inside, so every hit on them counts.

use crate::mesh::Mesh;
use glam::DVec3;
use std::collections::HashMap;

/// Per triangle: +1 when its winding normal `(b − a) × (c − a)` points out of the solid, −1
/// when it points in, 0 when unknown (open, non-manifold or inconsistently wound shell, or a
/// triangle with repeated vertices).
pub(super) fn outward_signs(mesh: &Mesh, centre: DVec3) -> Vec<i8> {
    let n = mesh.triangles.len();

    // Loaders for STL and similar formats repeat a vertex per triangle; weld exact copies so
    // that their shells are still recognised as closed. Parts are welded separately because
    // touching parts of a decomposition share positions without sharing edges.
    let mut part_of = vec![u32::MAX; n];
    for (k, r) in mesh.parts.iter().enumerate() {
        let end = r.end.min(n);
        for p in part_of.iter_mut().take(end).skip(r.start) {
            *p = u32::try_from(k).unwrap_or(u32::MAX);
        }
    }
    let mut ids: HashMap<(u32, [u64; 3]), u32> = HashMap::new();
    let mut welded: Vec<Option<[u32; 3]>> = Vec::with_capacity(n);
    for (t, tri) in mesh.triangles.iter().enumerate() {
        let w = tri.map(|i| {
            let v = mesh.vertices[i as usize];
            // -0.0 and 0.0 are the same point.
            let key = v.map(|c| (c + 0.0).to_bits());
            let next = ids.len() as u32;
            *ids.entry((part_of[t], key)).or_insert(next)
        });
        welded.push((w[0] != w[1] && w[1] != w[2] && w[0] != w[2]).then_some(w));
    }

    // (low vertex, high vertex, triangle, traversed low → high)
    let mut edges: Vec<(u32, u32, u32, bool)> = Vec::with_capacity(3 * n);
    for (t, w) in welded.iter().enumerate() {
        if let Some(w) = w {
            for k in 0..3 {
                let (a, b) = (w[k], w[(k + 1) % 3]);
                edges.push((a.min(b), a.max(b), t as u32, a < b));
            }
        }
    }
    edges.sort_unstable();

    let mut uf = UnionFind::new(n);
    let mut bad = vec![false; n];
    for (t, w) in welded.iter().enumerate() {
        bad[t] = w.is_none();
    }
    let mut i = 0;
    while i < edges.len() {
        let mut j = i + 1;
        while j < edges.len() && (edges[j].0, edges[j].1) == (edges[i].0, edges[i].1) {
            j += 1;
        }
        let users = &edges[i..j];
        // Consistent neighbours traverse their shared edge in opposite directions.
        let consistent = users.len() == 2 && users[0].3 != users[1].3;
        if !consistent {
            for u in users {
                bad[u.2 as usize] = true;
            }
        }
        // Bad edges still join the shell, so the whole shell is marked unknown.
        for w in users.windows(2) {
            uf.union(w[0].2 as usize, w[1].2 as usize);
        }
        i = j;
    }

    let mut shell_bad = vec![false; n];
    let mut shell_volume = vec![0.0f64; n];
    for (t, (tri, &is_bad)) in mesh.triangles.iter().zip(&bad).enumerate() {
        let r = uf.find(t);
        shell_bad[r] |= is_bad;
        let [a, b, c] = mesh.tri(tri).map(|v| DVec3::from_array(v) - centre);
        shell_volume[r] += a.dot(b.cross(c));
    }
    (0..n)
        .map(|t| {
            let r = uf.find(t);
            let v = shell_volume[r];
            if shell_bad[r] || v == 0.0 || !v.is_finite() {
                0
            } else if v > 0.0 {
                1
            } else {
                -1
            }
        })
        .collect()
}

struct UnionFind {
    parent: Vec<usize>,
}

impl UnionFind {
    fn new(n: usize) -> Self {
        Self {
            parent: (0..n).collect(),
        }
    }

    fn find(&mut self, mut x: usize) -> usize {
        while self.parent[x] != x {
            self.parent[x] = self.parent[self.parent[x]];
            x = self.parent[x];
        }
        x
    }

    fn union(&mut self, a: usize, b: usize) {
        let (ra, rb) = (self.find(a), self.find(b));
        if ra != rb {
            // Smaller root wins, so the result does not depend on the order of unions.
            let (lo, hi) = (ra.min(rb), ra.max(rb));
            self.parent[hi] = lo;
        }
    }
}
