//! What the coordinator can fail with, and why a worker's lease was found stale.

use thiserror::Error;

/// A coordinator error: the catalog, the job state, or a call that does not fit the job.
#[derive(Debug, Error)]
pub enum CoordinatorError {
    /// A file or directory could not be read or created.
    #[error("{path}: {source}")]
    Io {
        /// The file or directory.
        path: String,
        /// Why not.
        #[source]
        source: std::io::Error,
    },
    /// The catalog cannot be made (not a directory, a bad list line, a path out of the root).
    #[error("catalog {path}: {reason}")]
    Catalog {
        /// The catalog root, list file or entry at fault.
        path: String,
        /// What is wrong.
        reason: String,
    },
    /// The job state (redb) failed.
    #[error("job state {path}: {reason}")]
    Store {
        /// The state file.
        path: String,
        /// The store's error.
        reason: String,
    },
    /// The state file holds another job: it is refused rather than mixed.
    #[error("job state {path} belongs to another job ({reason}); use a new state file (--state), or resume with the job's own catalog, parameters, seed, shard size, output, --max-mesh-bytes and --object-timeout-secs")]
    JobMismatch {
        /// The state file.
        path: String,
        /// What differs, with the stored value and the new one where they can be shown.
        reason: String,
    },
    /// A call named a worker id this coordinator never gave out.
    #[error("unknown worker {0}: register first")]
    UnknownWorker(String),
    /// A call named a shard the plan does not have.
    #[error("unknown shard {0}")]
    UnknownShard(u32),
    /// A call named a lease that is no longer current.
    #[error("lease on shard {shard} attempt {attempt} is not current ({reason})")]
    StaleLease {
        /// The shard.
        shard: u32,
        /// The attempt named.
        attempt: u32,
        /// Why it is not current.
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
    /// A completion without the writer's shard summary: from a worker that predates
    /// `ShardSummary`, whose per-field report this coordinator no longer reads.
    #[error("shard {shard}: the completion carries no shard summary (a worker older than this coordinator); run workers of the coordinator's version")]
    NoSummary {
        /// The shard.
        shard: u32,
    },
    /// A completion whose shard the coordinator does not find at the shard's location in the
    /// job's output (or that names another location): the worker published into an output
    /// that is not the coordinator's. Its lease has been given back as a fault of the worker.
    #[error("shard {shard} is not in the coordinator's output: {reason}")]
    NotInOutput {
        /// The shard.
        shard: u32,
        /// Where the coordinator looked, and what it found.
        reason: String,
    },
    /// The job's settings cannot work (a zero shard size, attempts or lease time).
    #[error("invalid job: {0}")]
    InvalidJob(String),
    /// A call about a lease without the secret issued with it: not from the worker it was
    /// issued to.
    #[error("shard {shard} attempt {attempt}: the lease secret does not match (only the worker the lease was issued to may act on it)")]
    WrongSecret {
        /// The shard.
        shard: u32,
        /// The attempt named.
        attempt: u32,
    },
    /// A call naming a worker that registered with another client certificate.
    #[error("worker {worker} registered with another client certificate: a worker speaks only for itself")]
    NotTheWorker {
        /// The worker named.
        worker: String,
    },
    /// A call that names something its own lease does not hold (an object of another shard).
    #[error("invalid request: {0}")]
    InvalidRequest(String),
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
    /// The lease was held for the job's maximum lease lifetime without a completion: it is
    /// renewed no more, and the attempt counts as failed.
    #[error("the lease reached its maximum lifetime of {max_secs} s (--max-lease-secs) and counts as a failed attempt")]
    LifetimeReached {
        /// The job's maximum lease lifetime, seconds.
        max_secs: u64,
    },
}
