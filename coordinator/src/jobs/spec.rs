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
    /// How long one lease may be held, renewed or not, before it ends as a failed attempt (a
    /// worker that keeps renewing but never finishes); 0: no maximum. An operational setting:
    /// a resumed job may change it. [`JobSpec::default_max_lease_ms`] is the CLI's default.
    #[serde(default)]
    pub max_lease_ms: u64,
}

/// Leases' worth of slack in [`JobSpec::default_max_lease_ms`], for what the object budget
/// does not cover: fetching the meshes, writing, publishing and committing the shard.
pub const MAX_LEASE_SLACK_LEASES: u64 = 10;

impl JobSpec {
    /// The longest a shard can take when every object uses its whole time budget, plus
    /// [`MAX_LEASE_SLACK_LEASES`] lease times: past that, the holder is stuck rather than slow.
    /// Without an object budget (0) no bound follows from the job, and there is none (0).
    pub fn default_max_lease_ms(shard_size: usize, object_timeout_ms: u64, lease_ms: u64) -> u64 {
        if object_timeout_ms == 0 {
            return 0;
        }
        (shard_size as u64)
            .saturating_mul(object_timeout_ms)
            .saturating_add(lease_ms.saturating_mul(MAX_LEASE_SLACK_LEASES))
    }
}

/// The job a state file holds: a resumed coordinator must bring the same catalog and spec.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub(super) struct JobRecord {
    pub(super) spec: JobSpec,
    pub(super) catalog_digest: String,
    pub(super) created_ms: u64,
}

/// Whether two `--out` values name the same output: object-store URLs as written (without a
/// trailing `/`), directories by their absolute path, so `out`, `./out/` and `$PWD/out` agree.
pub(super) fn same_output(a: &str, b: &str) -> bool {
    fn norm(s: &str) -> std::path::PathBuf {
        let t = s.trim_end_matches('/');
        if t.contains("://") {
            return t.into();
        }
        let p = std::path::Path::new(if t.is_empty() { s } else { t });
        let abs = std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf());
        // Lexically, without touching the filesystem: `.` components go, `..` stays.
        abs.components().collect()
    }
    norm(a) == norm(b)
}

#[cfg(test)]
mod tests {
    use super::same_output;

    #[test]
    fn outputs_compare_by_what_they_name() {
        assert!(same_output("out", "./out/"));
        let here = std::env::current_dir().unwrap().join("out");
        assert!(same_output("out", here.to_str().unwrap()));
        assert!(same_output("s3://b/run-1/", "s3://b/run-1"));
        assert!(!same_output("out", "out2"));
        assert!(!same_output("s3://b/run-1", "s3://b/run-2"));
        assert!(!same_output("/data/a", "/data/b"));
    }
}
