//! The job's settings: what every worker needs to label a shard the same way, and the record
//! that ties a state file to one job.

use serde::{Deserialize, Serialize};

/// What every worker needs to label a shard the same way.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct JobSpec {
    /// The labelling parameters as JSON (the labeler's `Params`).
    pub params_json: String,
    /// SHA-256 (hex) of the parameters: a resumed job must have the same.
    pub params_sha256: String,
    /// The seed of every random choice.
    pub seed: u64,
    /// Objects per shard.
    pub shard_size: usize,
    /// How long a lease lasts without renewal.
    pub lease_ms: u64,
    /// Attempts after which a failing shard is quarantined.
    pub max_attempts: u32,
    /// Hand idle workers a duplicate of a straggling shard near the end.
    pub speculate: bool,
    /// Where shards go: a directory or an object-store URL.
    pub output: String,
    /// Meshes larger than this (by the catalog's size) fail as objects, unfetched; 0: no cap.
    #[serde(default)]
    pub max_mesh_bytes: u64,
    /// Time one object may take to label before it fails as "timeout"; 0: no budget.
    #[serde(default)]
    pub object_timeout_ms: u64,
}

/// The job a state file holds: a resumed coordinator must bring the same catalog and spec.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub(super) struct JobRecord {
    pub(super) spec: JobSpec,
    pub(super) catalog_digest: String,
    pub(super) created_ms: u64,
}
