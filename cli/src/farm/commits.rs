//! The coordinator's view of the output: [`CommitStore`] over the worker's [`Output`], so the
//! coordinator checks completions and writes the manifest through the same code that
//! publishes shards.

use uop_coordinator::{
    CommitStore, ManifestError, ObjectFailure, QuarantinedShard, ShardSummary, StatError,
    StoredObject,
};
use uop_dataset::{Manifest, MANIFEST_FILE};
use uop_worker::output::Output;

/// A directory or object-store output, as the coordinator uses it.
pub struct OutputCommits(pub Output);

#[tonic::async_trait]
impl CommitStore for OutputCommits {
    fn shard_name(&self, shard: u32) -> String {
        uop_dataset::shard_file_name(shard as u64)
    }

    fn location(&self, name: &str) -> String {
        self.0.location(name)
    }

    async fn stat(&self, name: &str) -> Result<StoredObject, StatError> {
        let s = self.0.stat(name).await.map_err(|e| {
            if e.is_not_found() {
                StatError::Missing(e.to_string())
            } else {
                StatError::Unreadable(e.to_string())
            }
        })?;
        Ok(StoredObject {
            bytes: s.bytes,
            sha256: s.sha256,
            etag: s.etag,
        })
    }

    async fn write_manifest(&self, shards: Vec<ShardSummary>) -> Result<String, ManifestError> {
        let manifest = Manifest::from_shards(shards);
        self.0
            .write(MANIFEST_FILE, manifest.to_json().into_bytes())
            .await
            .map_err(|e| ManifestError(Box::new(e)))
    }

    async fn write_failures(
        &self,
        failures: Vec<ObjectFailure>,
        quarantined: Vec<QuarantinedShard>,
    ) -> Result<String, ManifestError> {
        let json =
            failures_json(&failures, &quarantined).map_err(|e| ManifestError(Box::new(e)))?;
        self.0
            .write(FAILURES_FILE, json.into_bytes())
            .await
            .map_err(|e| ManifestError(Box::new(e)))
    }
}

/// The run's failures beside its manifest.
pub const FAILURES_FILE: &str = "failures.json";

/// `failures.json`: a list of `{object_id, path, kind, reason}`, the failed objects of the
/// committed shards and then, with kind `quarantined`, each object of a quarantined shard (no
/// shard holds it; the reason is the shard's last error).
pub fn failures_json(
    failures: &[ObjectFailure],
    quarantined: &[QuarantinedShard],
) -> serde_json::Result<String> {
    let mut list: Vec<serde_json::Value> =
        failures.iter().map(super::status::failure_json).collect();
    for q in quarantined {
        let last = q
            .errors
            .last()
            .map(String::as_str)
            .unwrap_or("no error recorded");
        for o in &q.objects {
            list.push(serde_json::json!({
                "object_id": o.object_id,
                "path": o.rel_path,
                "kind": "quarantined",
                "reason": format!("shard {} quarantined: {last}", q.shard),
            }));
        }
    }
    serde_json::to_string_pretty(&list)
}
