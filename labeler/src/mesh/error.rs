use thiserror::Error;

/// Why a mesh was rejected. Every variant names the file.
#[derive(Debug, Error)]
pub enum MeshError {
    #[error("{path}: cannot read file: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: unsupported mesh format (expected .obj, .ply, .stl, .off, .gltf or .glb)")]
    UnsupportedFormat { path: String },
    #[error("{path}: malformed {format} file: {reason}")]
    Parse {
        path: String,
        format: &'static str,
        reason: String,
    },
    #[error("{path}: truncated {format} file: {reason}")]
    Truncated {
        path: String,
        format: &'static str,
        reason: String,
    },
    #[error("{path}: mesh has no faces")]
    NoFaces { path: String },
    #[error("{path}: vertex {vertex} is not finite ({value:?})")]
    NonFinite {
        path: String,
        vertex: usize,
        value: [f64; 3],
    },
    #[error("{path}: face {face} references vertex {index}, but the mesh has {vertices} vertices")]
    IndexOutOfRange {
        path: String,
        face: usize,
        index: u64,
        vertices: usize,
    },
    #[error("{path}: mesh has zero extent (all vertices coincide or lie on a plane)")]
    ZeroExtent { path: String },
    #[error("{path}: mesh too large: {what}")]
    TooLarge { path: String, what: String },
}

impl MeshError {
    /// The file the error is about.
    pub fn path(&self) -> &str {
        match self {
            MeshError::Io { path, .. }
            | MeshError::UnsupportedFormat { path }
            | MeshError::Parse { path, .. }
            | MeshError::Truncated { path, .. }
            | MeshError::NoFaces { path }
            | MeshError::NonFinite { path, .. }
            | MeshError::IndexOutOfRange { path, .. }
            | MeshError::ZeroExtent { path }
            | MeshError::TooLarge { path, .. } => path,
        }
    }
}
