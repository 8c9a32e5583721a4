//! Per-format parsers. Each turns raw bytes into an unvalidated [`Mesh`]; `load` validates it,
//! so a parser only has to reject what it cannot represent or what would make it misbehave
//! (absurd counts, truncation, indices it would otherwise have to trust).

pub(crate) mod gltf;
pub(crate) mod obj;
pub(crate) mod off;
pub(crate) mod ply;
pub(crate) mod stl;

use uop_geometry::mesh::{MeshError, MAX_TRIANGLES, MAX_VERTICES};

/// The file and format an error is about, so every parser builds errors the same way.
#[derive(Clone, Copy)]
pub(crate) struct Ctx<'a> {
    pub name: &'a str,
    pub format: &'static str,
}

impl<'a> Ctx<'a> {
    pub fn new(name: &'a str, format: &'static str) -> Self {
        Self { name, format }
    }

    pub fn parse(&self, reason: impl Into<String>) -> MeshError {
        MeshError::Parse {
            path: self.name.to_string(),
            format: self.format,
            reason: reason.into(),
        }
    }

    pub fn truncated(&self, reason: impl Into<String>) -> MeshError {
        MeshError::Truncated {
            path: self.name.to_string(),
            format: self.format,
            reason: reason.into(),
        }
    }

    pub fn too_large(&self, what: impl Into<String>) -> MeshError {
        MeshError::TooLarge {
            path: self.name.to_string(),
            what: what.into(),
        }
    }

    pub fn index_out_of_range(&self, face: usize, index: u64, vertices: usize) -> MeshError {
        MeshError::IndexOutOfRange {
            path: self.name.to_string(),
            face,
            index,
            vertices,
        }
    }

    /// Rejects declared or accumulated counts over the mesh limits before anything is
    /// allocated for them (`Mesh::validate` checks again, but only after the allocation).
    pub fn check_limits(&self, vertices: u64, triangles: u64) -> Result<(), MeshError> {
        if vertices > MAX_VERTICES as u64 {
            return Err(self.too_large(format!("{vertices} vertices (limit {MAX_VERTICES})")));
        }
        if triangles > MAX_TRIANGLES as u64 {
            return Err(self.too_large(format!("{triangles} triangles (limit {MAX_TRIANGLES})")));
        }
        Ok(())
    }

    /// Checks one polygon's vertex indices against the vertex count and fan-triangulates it
    /// into `out`. `face` is the polygon's ordinal in the file, for the error message.
    /// Polygons with fewer than three corners carry no area and are skipped.
    pub fn push_polygon(
        &self,
        out: &mut Vec<[u32; 3]>,
        face: usize,
        indices: &[i64],
        vertices: usize,
    ) -> Result<(), MeshError> {
        for &i in indices {
            if i < 0 {
                return Err(self.parse(format!("face {face} has negative vertex index {i}")));
            }
            if i as u64 >= vertices as u64 {
                return Err(self.index_out_of_range(face, i as u64, vertices));
            }
        }
        if indices.len() < 3 {
            return Ok(());
        }
        // In range of a vertex count bounded by MAX_VERTICES, so the casts are lossless.
        let a = indices[0] as u32;
        for w in indices[1..].windows(2) {
            out.push([a, w[0] as u32, w[1] as u32]);
        }
        Ok(())
    }
}

/// Collapses a multi-line library error message into one readable line of bounded length
/// (some crates embed the whole offending input line in their messages).
pub(crate) fn condense(message: &str) -> String {
    const MAX_CHARS: usize = 300;
    let mut out = String::new();
    for word in message.split_whitespace() {
        if !out.is_empty() {
            out.push(' ');
        }
        out.push_str(word);
        if out.chars().count() > MAX_CHARS {
            let cut: String = out.chars().take(MAX_CHARS).collect();
            return format!("{cut}...");
        }
    }
    out
}
