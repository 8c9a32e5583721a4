//! Triangle meshes: the in-memory type every stage consumes and its validation. Loading from
//! files is `uop-labeler`'s (`uop_labeler::mesh::load_mesh_file`); the type is here so that mass
//! properties and hulls need no loader.

mod error;

pub use error::MeshError;

/// Hard limits on what a mesh may hold, so a hostile or corrupt file cannot exhaust memory.
pub const MAX_VERTICES: usize = 5_000_000;
/// Most triangles a mesh may have.
pub const MAX_TRIANGLES: usize = 10_000_000;
/// Largest accepted absolute coordinate (in source units).
pub const MAX_COORDINATE: f64 = 1.0e7;

/// An indexed triangle mesh in its source units.
///
/// `parts` splits the triangles into the objects the source declared (OBJ `o`/`g`, glTF
/// primitives, ...); a single-part mesh has one range covering everything.  Parts matter for
/// mass properties: a convex decomposition stores overlapping closed parts.
#[derive(Debug, Clone, PartialEq)]
pub struct Mesh {
    /// Vertex positions, source units.
    pub vertices: Vec<[f64; 3]>,
    /// Triangles as indices into `vertices` (winding as the source gave it).
    pub triangles: Vec<[u32; 3]>,
    /// Ranges of `triangles`, one per part.
    pub parts: Vec<std::ops::Range<usize>>,
}

impl Mesh {
    /// A single-part mesh.
    pub fn new(vertices: Vec<[f64; 3]>, triangles: Vec<[u32; 3]>) -> Self {
        let n = triangles.len();
        Self {
            vertices,
            triangles,
            parts: std::iter::once(0..n).collect(),
        }
    }

    /// Axis-aligned bounding box `(min, max)`; `None` for a mesh without vertices.
    pub fn bounds(&self) -> Option<([f64; 3], [f64; 3])> {
        let first = *self.vertices.first()?;
        let mut lo = first;
        let mut hi = first;
        for v in &self.vertices {
            for k in 0..3 {
                lo[k] = lo[k].min(v[k]);
                hi[k] = hi[k].max(v[k]);
            }
        }
        Some((lo, hi))
    }

    /// Largest side of the bounding box.
    pub fn max_extent(&self) -> f64 {
        match self.bounds() {
            Some((lo, hi)) => (0..3).map(|k| hi[k] - lo[k]).fold(0.0, f64::max),
            None => 0.0,
        }
    }

    /// Total surface area.
    pub fn area(&self) -> f64 {
        self.triangles.iter().map(|t| tri_area(self.tri(t))).sum()
    }

    /// The three corners of triangle `t`.
    pub fn tri(&self, t: &[u32; 3]) -> [[f64; 3]; 3] {
        [
            self.vertices[t[0] as usize],
            self.vertices[t[1] as usize],
            self.vertices[t[2] as usize],
        ]
    }

    /// Appends `other` as new part(s).
    pub fn append(&mut self, other: &Mesh) {
        let base = self.vertices.len() as u32;
        let tbase = self.triangles.len();
        self.vertices.extend_from_slice(&other.vertices);
        self.triangles.extend(
            other
                .triangles
                .iter()
                .map(|t| [t[0] + base, t[1] + base, t[2] + base]),
        );
        self.parts
            .extend(other.parts.iter().map(|r| r.start + tbase..r.end + tbase));
    }

    /// Checks the invariants every later stage relies on. `name` goes into the error.
    ///
    /// Degenerate (zero-area) triangles are dropped rather than rejected: exporters emit them
    /// routinely and they carry no geometry.
    pub fn validate(mut self, name: &str) -> Result<Mesh, MeshError> {
        let path = name.to_string();
        if self.vertices.len() > MAX_VERTICES {
            return Err(MeshError::TooLarge {
                path,
                what: format!("{} vertices (limit {MAX_VERTICES})", self.vertices.len()),
            });
        }
        if self.triangles.len() > MAX_TRIANGLES {
            return Err(MeshError::TooLarge {
                path,
                what: format!("{} triangles (limit {MAX_TRIANGLES})", self.triangles.len()),
            });
        }
        if self.triangles.is_empty() {
            return Err(MeshError::NoFaces { path });
        }
        if let Some((i, v)) = self
            .vertices
            .iter()
            .enumerate()
            .find(|(_, v)| v.iter().any(|c| !c.is_finite()))
        {
            return Err(MeshError::NonFinite {
                path,
                vertex: i,
                value: *v,
            });
        }
        if let Some((i, v)) = self
            .vertices
            .iter()
            .enumerate()
            .find(|(_, v)| v.iter().any(|c| c.abs() > MAX_COORDINATE))
        {
            return Err(MeshError::TooLarge {
                path,
                what: format!("vertex {i} at {v:?} exceeds |{MAX_COORDINATE}|"),
            });
        }
        let n = self.vertices.len();
        for (f, t) in self.triangles.iter().enumerate() {
            if let Some(&bad) = t.iter().find(|&&i| i as usize >= n) {
                return Err(MeshError::IndexOutOfRange {
                    path,
                    face: f,
                    index: bad as u64,
                    vertices: n,
                });
            }
        }
        // Drop degenerate triangles, keeping part ranges consistent.
        let scale = self.max_extent();
        if scale.is_nan() || scale <= 0.0 {
            return Err(MeshError::ZeroExtent { path });
        }
        let min_area = (scale * 1e-9).powi(2);
        let mut kept = Vec::with_capacity(self.triangles.len());
        let mut parts = Vec::with_capacity(self.parts.len());
        for r in &self.parts {
            let start = kept.len();
            for t in &self.triangles[r.clone()] {
                if t[0] != t[1] && t[1] != t[2] && t[0] != t[2] && tri_area(self.tri(t)) > min_area
                {
                    kept.push(*t);
                }
            }
            if kept.len() > start {
                parts.push(start..kept.len());
            }
        }
        if kept.is_empty() {
            return Err(MeshError::NoFaces { path });
        }
        self.triangles = kept;
        self.parts = parts;
        // A flat mesh (all points on a plane) has no volume and cannot stand.
        let (lo, hi) = self
            .bounds()
            .ok_or(MeshError::NoFaces { path: path.clone() })?;
        let min_side = (0..3).map(|k| hi[k] - lo[k]).fold(f64::INFINITY, f64::min);
        if min_side <= scale * 1e-6 {
            return Err(MeshError::ZeroExtent { path });
        }
        Ok(self)
    }
}

/// `a − b`.
pub fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// The cross product `a × b`.
pub fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// The dot product `a · b`.
pub fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// The Euclidean length of `a`.
pub fn norm(a: [f64; 3]) -> f64 {
    dot(a, a).sqrt()
}

/// The area of the triangle with corners `t`.
pub fn tri_area(t: [[f64; 3]; 3]) -> f64 {
    0.5 * norm(cross(sub(t[1], t[0]), sub(t[2], t[0])))
}
