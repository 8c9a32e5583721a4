//! What can end a worker's run, or fail one shard.

use thiserror::Error;

/// A worker error. Those raised while a shard is worked on ([`Shard`](Self::Shard),
/// [`Task`](Self::Task), [`Output`](Self::Output)) fail that shard and are reported to the
/// coordinator; the others end the run.
#[derive(Debug, Error)]
pub enum WorkerError {
    /// The coordinator did not answer for the whole retry period.
    #[error("coordinator {url} unreachable for {secs} s: {last}{hint}")]
    Unreachable {
        /// The coordinator's URL.
        url: String,
        /// How long the worker kept trying.
        secs: u64,
        /// The last failure, with its causes.
        last: String,
        /// What a TLS mismatch looks like, when the failure suggests one (else empty).
        hint: &'static str,
    },
    /// The coordinator URL does not parse.
    #[error("invalid coordinator URL {0}")]
    Url(String),
    /// TLS settings that do not fit the URL, or a handshake the other side refused.
    #[error("TLS with coordinator {url}: {reason}")]
    Tls {
        /// The coordinator's URL.
        url: String,
        /// What went wrong.
        reason: String,
    },
    /// The coordinator answered with an error that retrying will not fix.
    #[error("coordinator refused: {0}")]
    Refused(String),
    /// The job's parameters are not the labeler's `Params` as JSON.
    #[error("job parameters: {0}")]
    ParamsJson(#[source] serde_json::Error),
    /// The job's parameters are out of range.
    #[error("job parameters: {0}")]
    Params(#[from] uop_labeler::params::ParamsError),
    /// The labelling threads could not be started.
    #[error("cannot start {threads} labelling threads: {source}")]
    Pool {
        /// Threads asked for.
        threads: usize,
        /// Why not.
        #[source]
        source: rayon::ThreadPoolBuildError,
    },
    /// The labelling task panicked or was cancelled.
    #[error("labelling task: {0}")]
    Task(#[from] tokio::task::JoinError),
    /// The shard file could not be written.
    #[error("writing shard {shard}: {source}")]
    Shard {
        /// The shard's index.
        shard: u32,
        /// Why not.
        #[source]
        source: uop_dataset::DatasetError,
    },
    /// The shard could not be published to the output.
    #[error(transparent)]
    Output(#[from] crate::output::OutputError),
    /// The scratch directory could not be created.
    #[error("scratch directory {path}: {source}")]
    Scratch {
        /// The directory.
        path: String,
        /// Why not.
        #[source]
        source: std::io::Error,
    },
}
