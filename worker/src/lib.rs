//! uop-worker: the lease loop, heartbeats, labelling a shard and committing it.

pub mod output;
pub mod run;
pub mod shard;
