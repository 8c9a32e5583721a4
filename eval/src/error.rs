//! The evaluation's errors.

use std::path::PathBuf;
use thiserror::Error;

/// Why an evaluation could not run or could not write its results.
#[derive(Debug, Error)]
pub enum EvalError {
    /// A shard or annotation could not be read.
    #[error(transparent)]
    Dataset(#[from] uop_dataset::DatasetError),
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What the system said.
        source: std::io::Error,
    },
    /// An object's mesh is not under the catalog root.
    #[error("object {object_id}: mesh {path} is missing (give the catalog root with --meshes)")]
    MeshMissing {
        /// The object.
        object_id: String,
        /// Where its mesh was looked for.
        path: PathBuf,
    },
    /// An object's mesh is not the file that was labelled.
    #[error("object {object_id}: mesh {path} has SHA-256 {found}, the annotation records {expected}: not the mesh that was labelled")]
    MeshChanged {
        /// The object.
        object_id: String,
        /// Its mesh file.
        path: PathBuf,
        /// The SHA-256 the annotation records.
        expected: String,
        /// The SHA-256 of the file now.
        found: String,
    },
    /// The annotation records no mesh SHA-256, so the mesh cannot be checked.
    #[error("object {object_id}: the annotation records no SHA-256 of its mesh, so nothing shows that {path} is the mesh that was labelled (label it again with a current `uop label`)")]
    NoChecksum {
        /// The object.
        object_id: String,
        /// Its mesh file.
        path: PathBuf,
    },
    /// A `synth.json` manifest under the catalog root does not parse.
    #[error("{path}: not a readable synth manifest ({reason}); it names the shape kind of each generated mesh")]
    Manifest {
        /// The manifest.
        path: PathBuf,
        /// The parser's complaint.
        reason: String,
    },
    /// An object cannot be evaluated (its parameters or mesh do not fit its annotation).
    #[error("object {object_id}: {reason}")]
    Object {
        /// The object.
        object_id: String,
        /// Why, in words.
        reason: String,
    },
    /// The selection left no object.
    #[error("no objects to evaluate in {0}")]
    NoObjects(PathBuf),
    /// A setting of the run is out of range.
    #[error("invalid setting: {0}")]
    Settings(#[from] crate::trial::InvalidSetting),
    /// A table, CSV or plot could not be written.
    #[error("writing {path}: {reason}")]
    Output {
        /// The output file.
        path: PathBuf,
        /// Why, in words.
        reason: String,
    },
}

impl EvalError {
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        EvalError::Io {
            path: path.into(),
            source,
        }
    }
}
