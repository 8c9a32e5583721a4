//! What can end a worker's run, or fail one shard.

use thiserror::Error;

/// A worker error. Those raised while a shard is worked on ([`Shard`](Self::Shard),
/// [`Task`](Self::Task), [`Output`](Self::Output)) are the worker's own faults: the lease is
/// given back with the reason, not counted against the shard. The others end the run.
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
    /// The client that reads meshes from an object store could not be made (its TLS setup).
    #[error("HTTP client for the catalog's object store: {0}")]
    Http(String),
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
    /// The shard file could not be written, or the labeller panicked.
    #[error("writing shard {shard}: {source}")]
    Shard {
        /// The shard's index.
        shard: u32,
        /// Why not.
        #[source]
        source: crate::shard::ShardError,
    },
    /// `--mesh-root` lacks a mesh the coordinator has: the worker is misconfigured.
    #[error(
        "mesh root {root} has no {rel_path}, which the coordinator's catalog holds: \
         is --mesh-root the catalog's root on this machine?"
    )]
    MeshRoot {
        /// The worker's `--mesh-root`.
        root: String,
        /// The catalog path it lacks.
        rel_path: String,
    },
    /// `--mesh-root` is not a readable directory.
    #[error("mesh root {root}: {reason}")]
    MeshRootUnusable {
        /// The worker's `--mesh-root`.
        root: String,
        /// What is wrong with it.
        reason: String,
    },
    /// The coordinator does not find a shard this worker published where the job's output
    /// keeps it: this worker's output is not the coordinator's. The coordinator has given the
    /// lease back as this worker's fault (no attempt counted); the worker stops.
    #[error(
        "this worker's output is not the coordinator's: shard {shard} was published here at \
         {published}, and the coordinator says: {reason}. Give this worker the job's output \
         {output} itself: the coordinator's volume mounted there (or at --out-root), or the same \
         bucket and AWS_ENDPOINT_URL"
    )]
    NotInOutput {
        /// The job's output, as the coordinator names it.
        output: String,
        /// The shard.
        shard: u32,
        /// Where this worker published it.
        published: String,
        /// What the coordinator found.
        reason: String,
    },
    /// `--out-root` was given for a job whose output is not a directory.
    #[error("--out-root {root}: the job's output {output} is not a directory")]
    OutRootNotADirectory {
        /// The worker's `--out-root`.
        root: String,
        /// The job's output.
        output: String,
    },
    /// The worker gave up after failing shard after shard by faults of its own.
    #[error("giving up after {faults} faults of this worker in a row; the last: {last}")]
    Faulty {
        /// Faults in a row.
        faults: u32,
        /// The last one.
        last: String,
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
    /// Every slot of the scratch directory is held by a live worker.
    #[error("scratch directory {path}: all {slots} slots are held by running workers; give this worker its own --scratch")]
    ScratchFull {
        /// The directory.
        path: String,
        /// The slots there are.
        slots: usize,
    },
}
