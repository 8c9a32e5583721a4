//! uop-worker: the lease loop, heartbeats, labelling a shard and committing it.
//!
//! [`run`] is the worker's life (register, lease, label, commit); [`shard`] the one path from
//! meshes to a shard file, which `uop label --out FILE.mcap` takes too; [`transport`] the link
//! to the coordinator; [`output`] where shards are published; [`lease`] a lease's deadline as
//! the worker keeps it; [`journal`] the scratch slot a worker process holds and the journal that
//! names what it was labelling should it die; [`store_read`] a mesh read from an object-store
//! catalog with its lease's presigned URL.

pub mod error;
pub mod journal;
pub mod lease;
pub mod output;
pub mod run;
pub mod shard;
pub mod store_read;
pub mod transport;

pub use error::WorkerError;
pub use output::{Claim, Output, OutputError, Published};
pub use run::{run, Exit, WorkerConfig};
pub use shard::{label_shard, Input, Labelled};
