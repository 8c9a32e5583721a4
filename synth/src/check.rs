//! Verification that every part of a mesh is a closed, outward-wound surface.

use thiserror::Error;
use uop_geometry::mesh::{cross, dot, sub, tri_area, Mesh};

/// Why a mesh is not a set of closed, outward-wound parts.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum NotClosed {
    /// The mesh declares no parts.
    #[error("mesh has no parts")]
    NoParts,
    /// The parts do not cover the triangles exactly.
    #[error("parts cover {covered} of {total} triangles")]
    Coverage {
        /// Triangles inside some part.
        covered: usize,
        /// Triangles of the mesh.
        total: usize,
    },
    /// One part's defect.
    #[error("part {part}: {defect}")]
    Part {
        /// The part's index.
        part: usize,
        /// What is wrong with it.
        defect: PartDefect,
    },
}

/// What is wrong with one part of a mesh.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum PartDefect {
    /// The part holds no triangle.
    #[error("empty part")]
    Empty,
    /// A triangle indexes a vertex that does not exist.
    #[error("triangle {0} {1:?} indexes past {2} vertices")]
    IndexPastEnd(usize, [u32; 3], usize),
    /// A triangle names a vertex twice.
    #[error("triangle {0} {1:?} repeats a vertex")]
    RepeatedVertex(usize, [u32; 3]),
    /// A triangle's area is at or below the threshold.
    #[error("triangle {0} {1:?} is degenerate (area {2:e})")]
    Degenerate(usize, [u32; 3], f64),
    /// Two triangles traverse an edge the same way.
    #[error("edge {0:?} used twice in the same direction")]
    EdgeTwice((u32, u32)),
    /// An edge with no reverse twin: a hole, or a flipped neighbour.
    #[error("edge {0:?} has no opposite twin (open or flipped)")]
    NoTwin((u32, u32)),
    /// A vertex's surrounding triangles do not close into a fan.
    #[error("vertex {0}: broken fan")]
    BrokenFan(u32),
    /// A vertex surrounded by several fans.
    #[error("vertex {0} is a pinch point (several fans)")]
    Pinch(u32),
    /// Two distinct vertices at the same position.
    #[error("vertices {0} and {1} coincide at {2:?}")]
    Coincide(u32, u32, [f64; 3]),
    /// The signed volume is not positive.
    #[error("signed volume {0:e} is not positive (inward winding?)")]
    Volume(f64),
}

/// What [`check_closed`] measured on one part.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PartStats {
    /// Signed volume (positive: outward winding).
    pub volume: f64,
    /// V - E + F over the part: 2 for a sphere-like surface, 0 for a torus.
    pub euler: i64,
    /// Vertices of the part.
    pub vertices: usize,
    /// Triangles of the part.
    pub triangles: usize,
}

/// Checks, per part: indices in range; no degenerate triangles (by the same area threshold
/// `Mesh::validate` uses, so validation never opens a checked surface); every edge shared
/// by exactly two triangles with opposite orientation; every vertex surrounded by a single
/// fan (no pinch points); no two vertices at the same position; positive signed volume.
pub fn check_closed(mesh: &Mesh) -> Result<Vec<PartStats>, NotClosed> {
    if mesh.parts.is_empty() {
        return Err(NotClosed::NoParts);
    }
    let covered: usize = mesh.parts.iter().map(|r| r.len()).sum();
    if covered != mesh.triangles.len() {
        return Err(NotClosed::Coverage {
            covered,
            total: mesh.triangles.len(),
        });
    }
    let min_area = (mesh.max_extent() * 1e-9).powi(2);
    mesh.parts
        .iter()
        .enumerate()
        .map(|(i, r)| {
            check_part(mesh, &mesh.triangles[r.clone()], min_area)
                .map_err(|defect| NotClosed::Part { part: i, defect })
        })
        .collect()
}

fn check_part(mesh: &Mesh, tris: &[[u32; 3]], min_area: f64) -> Result<PartStats, PartDefect> {
    if tris.is_empty() {
        return Err(PartDefect::Empty);
    }
    let nv = mesh.vertices.len();
    let mut edges = Vec::with_capacity(3 * tris.len());
    // (vertex, link edge): the edge opposite the vertex, in the triangle's winding.
    let mut links = Vec::with_capacity(3 * tris.len());
    for (f, t) in tris.iter().enumerate() {
        if t.iter().any(|&v| v as usize >= nv) {
            return Err(PartDefect::IndexPastEnd(f, *t, nv));
        }
        if t[0] == t[1] || t[1] == t[2] || t[0] == t[2] {
            return Err(PartDefect::RepeatedVertex(f, *t));
        }
        let area = tri_area(mesh.tri(t));
        if area.is_nan() || area <= min_area {
            return Err(PartDefect::Degenerate(f, *t, area));
        }
        for k in 0..3 {
            let (a, b, c) = (t[k], t[(k + 1) % 3], t[(k + 2) % 3]);
            edges.push((a, b));
            links.push((a, b, c));
        }
    }
    edges.sort_unstable();
    if let Some(w) = edges.windows(2).find(|w| w[0] == w[1]) {
        return Err(PartDefect::EdgeTwice(w[0]));
    }
    if let Some(e) = edges
        .iter()
        .find(|e| edges.binary_search(&(e.1, e.0)).is_err())
    {
        return Err(PartDefect::NoTwin(*e));
    }
    // With every edge paired, each vertex's link edges form cycles; more than one cycle is
    // a pinch point, which breaks manifold-ness for every downstream consumer.
    links.sort_unstable();
    let mut used = Vec::new();
    for group in links.chunk_by(|a, b| a.0 == b.0) {
        let v = group[0].0;
        used.push(v);
        let mut at = group[0].2;
        let mut steps = 1;
        while at != group[0].1 {
            let next = group
                .iter()
                .find(|l| l.1 == at)
                .ok_or(PartDefect::BrokenFan(v))?;
            at = next.2;
            steps += 1;
            if steps > group.len() {
                return Err(PartDefect::BrokenFan(v));
            }
        }
        if steps != group.len() {
            return Err(PartDefect::Pinch(v));
        }
    }
    check_distinct(mesh, &used)?;

    let o = mesh.vertices[tris[0][0] as usize];
    let volume: f64 = tris
        .iter()
        .map(|t| {
            let [a, b, c] = mesh.tri(t).map(|p| sub(p, o));
            dot(a, cross(b, c))
        })
        .sum::<f64>()
        / 6.0;
    if volume.is_nan() || volume <= 0.0 {
        return Err(PartDefect::Volume(volume));
    }
    let n_edges = edges.len() / 2;
    Ok(PartStats {
        volume,
        euler: used.len() as i64 - n_edges as i64 + tris.len() as i64,
        vertices: used.len(),
        triangles: tris.len(),
    })
}

/// No two of the part's vertices closer than a relative 1e-9 of its extent.
fn check_distinct(mesh: &Mesh, used: &[u32]) -> Result<(), PartDefect> {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for &v in used {
        let p = mesh.vertices[v as usize];
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    let extent = (0..3).map(|k| hi[k] - lo[k]).fold(0.0, f64::max);
    let tol = extent * 1e-9;
    let mut order = used.to_vec();
    order.sort_by(|&a, &b| mesh.vertices[a as usize][0].total_cmp(&mesh.vertices[b as usize][0]));
    for (i, &a) in order.iter().enumerate() {
        let pa = mesh.vertices[a as usize];
        for &b in &order[i + 1..] {
            let pb = mesh.vertices[b as usize];
            if pb[0] - pa[0] > tol {
                break;
            }
            if (0..3).all(|k| (pa[k] - pb[k]).abs() <= tol) {
                return Err(PartDefect::Coincide(a, b, pa));
            }
        }
    }
    Ok(())
}
