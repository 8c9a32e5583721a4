use std::path::PathBuf;
use thiserror::Error;

#[derive(Debug, Error)]
pub enum EvalError {
    #[error(transparent)]
    Dataset(#[from] uop_dataset::DatasetError),
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("object {object_id}: mesh {path} is missing (give the catalog root with --meshes)")]
    MeshMissing { object_id: String, path: PathBuf },
    #[error("object {object_id}: mesh {path} has SHA-256 {found}, the annotation records {expected}: not the mesh that was labelled")]
    MeshChanged {
        object_id: String,
        path: PathBuf,
        expected: String,
        found: String,
    },
    #[error("object {object_id}: {reason}")]
    Object { object_id: String, reason: String },
    #[error("no objects to evaluate in {0}")]
    NoObjects(PathBuf),
    #[error("invalid setting: {0}")]
    Settings(String),
    #[error("writing {path}: {reason}")]
    Output { path: PathBuf, reason: String },
}

impl EvalError {
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        EvalError::Io {
            path: path.into(),
            source,
        }
    }
}
