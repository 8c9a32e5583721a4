use thiserror::Error;

/// Why a mesh was rejected. Every variant names the file.
#[derive(Debug, Error)]
pub enum MeshError {
    /// The file could not be read.
    #[error("{path}: cannot read file: {source}")]
    Io {
        /// The file.
        path: String,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
    /// The extension is none of the formats the loader reads.
    #[error("{path}: unsupported mesh format (expected .obj, .ply, .stl, .off, .gltf or .glb)")]
    UnsupportedFormat {
        /// The file.
        path: String,
    },
    /// The bytes do not follow the format.
    #[error("{path}: malformed {format} file: {reason}")]
    Parse {
        /// The file.
        path: String,
        /// The format it was read as.
        format: &'static str,
        /// What the parser found wrong.
        reason: String,
    },
    /// The file ends before the data its header announces.
    #[error("{path}: truncated {format} file: {reason}")]
    Truncated {
        /// The file.
        path: String,
        /// The format it was read as.
        format: &'static str,
        /// What is missing.
        reason: String,
    },
    /// The file holds no triangle.
    #[error("{path}: mesh has no faces")]
    NoFaces {
        /// The file.
        path: String,
    },
    /// A vertex coordinate is NaN or infinite.
    #[error("{path}: vertex {vertex} is not finite ({value:?})")]
    NonFinite {
        /// The file.
        path: String,
        /// Index of the first such vertex.
        vertex: usize,
        /// Its coordinates.
        value: [f64; 3],
    },
    /// A face refers to a vertex that does not exist.
    #[error("{path}: face {face} references vertex {index}, but the mesh has {vertices} vertices")]
    IndexOutOfRange {
        /// The file.
        path: String,
        /// Index of the face.
        face: usize,
        /// The vertex index it names.
        index: u64,
        /// Vertices the mesh has.
        vertices: usize,
    },
    /// The vertices span no volume, so the mesh has no mass to simulate.
    #[error("{path}: mesh has zero extent (all vertices coincide or lie on a plane)")]
    ZeroExtent {
        /// The file.
        path: String,
    },
    /// The file or mesh exceeds one of the loader's hard limits.
    #[error("{path}: mesh too large: {what}")]
    TooLarge {
        /// The file.
        path: String,
        /// Which limit, and by how much.
        what: String,
    },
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
