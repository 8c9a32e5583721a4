use std::path::PathBuf;

/// Everything training, checkpoints and inference can fail with.
#[derive(Debug, thiserror::Error)]
pub enum TrainerError {
    /// A file or directory could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
    /// The dataset (manifest, shards, split) could not be read.
    #[error(transparent)]
    Dataset(#[from] uop_dataset::DatasetError),
    /// A checkpoint is missing, damaged, or of another format or architecture.
    #[error("checkpoint {path}: {reason}")]
    Checkpoint {
        /// The checkpoint file.
        path: PathBuf,
        /// What is wrong with it.
        reason: String,
    },
    /// The training parameters contradict each other or are out of range.
    #[error("invalid training configuration: {0}")]
    Config(String),
    /// The split left no usable sample (no shards, no planes, every cloud too small).
    #[error("no training data: {0}")]
    NoData(String),
    /// The requested device needs a feature this binary was built without.
    #[error("device {0} is not available in this build (rebuild with --features cuda)")]
    DeviceUnavailable(String),
    /// `metrics.csv` could not be read back or appended to.
    #[error("training metrics {path}: {reason}")]
    Metrics {
        /// The metrics file.
        path: PathBuf,
        /// What is wrong with it.
        reason: String,
    },
}

impl TrainerError {
    /// A [`TrainerError::Io`] for `path`.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        TrainerError::Io {
            path: path.into(),
            source,
        }
    }

    /// A [`TrainerError::Checkpoint`] for `path`.
    pub fn checkpoint(path: impl Into<PathBuf>, reason: impl ToString) -> Self {
        TrainerError::Checkpoint {
            path: path.into(),
            reason: reason.to_string(),
        }
    }
}
