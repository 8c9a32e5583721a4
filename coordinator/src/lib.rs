//! uop-coordinator: the catalog of meshes, the shard plan, leases and the durable job state of
//! a labelling run. The gRPC service in `service` is a thin layer over [`Coordinator`].

pub mod catalog;
pub mod catalog_cache;
pub mod catalog_list;
pub mod clock;
pub mod commit;
pub mod error;
pub mod group_commit;
pub mod jobs;
pub mod plan;
pub mod store;

pub use catalog::{Catalog, CatalogEntry};
pub use commit::{
    CommitMismatch, CommitStore, ManifestError, ManifestFile, QuarantinedShard, RunRecord,
    StatError, StoredObject,
};
pub use error::{CoordinatorError, StaleReason};
pub use jobs::{Coordinator, JobSpec, Lease, LeaseOutcome, ObjectFailure, Status};
pub use plan::ShardPlan;
pub mod metrics;
pub mod server;
pub mod service;
pub mod simulate;

/// The wire messages a completion is made of: the worker's report and the writer's summary of
/// the shard, which the coordinator keeps as they arrive.
pub use uop_proto::farm::v1::{CompleteRequest, ShardSummary};
