//! The job: shards handed out under leases, completions, retries, quarantine, status.
//!
//! All times are milliseconds on the Unix epoch's scale, passed in by the caller (the service
//! passes [`crate::clock::now_ms`], monotonic while the process runs), so the state machine is
//! testable and a restarted coordinator keeps the deadlines it promised.
//!
//! One concept per file, the modules private and what users need re-exported here:
//! - `spec`: what every worker needs to label a shard the same way ([`JobSpec`]);
//! - `shard`: where one shard stands, as one enum whose variants carry their data, and the
//!   JSON layout earlier versions stored it in; `shard_binary`: the layout it is stored in now;
//! - `coordinator`: the state machine itself ([`Coordinator`]), opening and resuming it;
//! - `lease`: handing out, renewing, releasing and expiring leases ([`Lease`], [`LeaseOutcome`]);
//! - `crashes`: objects that crash the labeller, suspected, tried alone and isolated;
//! - `secrets`: the secret each lease carries, checked on every call about it;
//! - `workers`: the worker registry, worker faults and fencing ([`WorkerInfo`]);
//! - `commits`: recording what a worker reports when a shard is committed (the wire's
//!   `CompleteRequest`, with the writer's `ShardSummary`) and what the committed shards hold;
//! - `status`: the run at a glance ([`Status`]);
//! - `record`: what a finished run leaves beside its shards, its manifest written entry by
//!   entry from the store;
//! - `index`: the shards by state, the counts and the next expiry, kept up to date shard by
//!   shard, so that no call scans every shard.

mod commits;
mod coordinator;
mod crashes;
mod index;
mod lease;
mod record;
mod secrets;
mod shard;
mod shard_binary;
mod spec;
mod status;
mod workers;

#[cfg(test)]
pub(crate) mod tests;

pub use commits::ObjectFailure;
pub use coordinator::{resumed_deadline, Coordinator};
pub use crashes::MAX_CRASHES_PER_ATTEMPT;
pub use lease::{Lease, LeaseOutcome, SPECULATE_AFTER_MEDIAN};
pub use spec::JobSpec;
pub use status::{Page, Status, DEFAULT_FAILURES_LISTED, DEFAULT_LISTED};
pub use workers::{WorkerInfo, FENCE_AFTER, MAX_WORKERS};
