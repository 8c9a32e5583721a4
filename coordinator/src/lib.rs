//! uop-coordinator: the catalog of meshes, the shard plan, leases and the durable job state of
//! a labelling run. The gRPC service in `service` is a thin layer over [`Coordinator`].

pub mod catalog;
pub mod commit;
pub mod error;
pub mod jobs;
pub mod plan;
pub mod store;

pub use catalog::{Catalog, CatalogEntry};
pub use commit::{
    CommitMismatch, CommitStore, CommittedShard, ManifestError, StatError, StoredObject,
};
pub use error::{CoordinatorError, StaleReason};
pub use jobs::{Completion, Coordinator, JobSpec, Lease, LeaseOutcome, ObjectFailure, Status};
pub use plan::ShardPlan;
pub mod metrics;
pub mod server;
pub mod service;
