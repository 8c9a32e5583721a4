//! What the coordinator can fail with, and why a worker's lease was found stale.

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
        reason: StaleReason,
    },
    /// A completion that does not describe the object stored (missing, other size or checksum,
    /// another location): the shard is not marked done.
    #[error("shard {shard} not committed: {reason}")]
    NotCommitted {
        /// The shard.
        shard: u32,
        /// What does not match.
        reason: String,
    },
    #[error("invalid job: {0}")]
    InvalidJob(String),
    /// A mesh asked for by a worker that holds no live lease on the object's shard.
    #[error("object {object} is not in a live lease of worker {worker}")]
    NotLeased {
        /// The asking worker's id.
        worker: String,
        /// The object asked for.
        object: String,
    },
}

impl CoordinatorError {
    pub(crate) fn store(path: &str, e: impl std::fmt::Display) -> Self {
        CoordinatorError::Store {
            path: path.to_string(),
            reason: e.to_string(),
        }
    }
}

/// Why a lease named in a call is no longer current; the worker should drop the shard.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum StaleReason {
    /// Another attempt committed the shard first.
    #[error("the shard is already done")]
    Done,
    /// The shard failed too often and is out of the run.
    #[error("the shard is quarantined")]
    Quarantined,
    /// The lease ran out, or was released, and the shard went back to the queue (possibly to
    /// another worker).
    #[error("the lease expired or was handed to another worker")]
    Superseded,
}
