use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum TrainerError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error(transparent)]
    Dataset(#[from] uop_dataset::DatasetError),
    #[error("checkpoint {path}: {reason}")]
    Checkpoint { path: PathBuf, reason: String },
    #[error("invalid training configuration: {0}")]
    Config(String),
    #[error("no training data: {0}")]
    NoData(String),
    #[error("device {0} is not available in this build (rebuild with --features cuda)")]
    DeviceUnavailable(String),
    #[error("training metrics {path}: {reason}")]
    Metrics { path: PathBuf, reason: String },
}

impl TrainerError {
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        TrainerError::Io {
            path: path.into(),
            source,
        }
    }

    pub fn checkpoint(path: impl Into<PathBuf>, reason: impl ToString) -> Self {
        TrainerError::Checkpoint {
            path: path.into(),
            reason: reason.to_string(),
        }
    }
}
