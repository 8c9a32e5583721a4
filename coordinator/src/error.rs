use thiserror::Error;

#[derive(Debug, Error)]
pub enum CoordinatorError {
    #[error("{path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("catalog {path}: {reason}")]
    Catalog { path: String, reason: String },
    #[error("job state {path}: {reason}")]
    Store { path: String, reason: String },
    #[error("job state {path} belongs to another job ({reason}); use a new state file or the same catalog and parameters")]
    JobMismatch { path: String, reason: String },
    #[error("unknown worker {0}: register first")]
    UnknownWorker(String),
    #[error("unknown shard {0}")]
    UnknownShard(u32),
    #[error("lease on shard {shard} attempt {attempt} is not current ({reason})")]
    StaleLease {
        shard: u32,
        attempt: u32,
        reason: String,
    },
    #[error("invalid job: {0}")]
    InvalidJob(String),
}

impl CoordinatorError {
    pub(crate) fn store(path: &str, e: impl std::fmt::Display) -> Self {
        CoordinatorError::Store {
            path: path.to_string(),
            reason: e.to_string(),
        }
    }
}
