//! The coordinator's view of the output: [`CommitStore`] over the worker's [`Output`], so the
//! coordinator checks completions and writes the manifest through the same code that
//! publishes shards.

use uop_coordinator::{
    CommitStore, ManifestError, ObjectFailure, QuarantinedShard, RunRecord, StatError, StoredObject,
};
use uop_dataset::{render_card, CardInfo, CARD_FILE, MANIFEST_FILE};
use uop_worker::output::Output;

/// A directory or object-store output, as the coordinator uses it.
pub struct OutputCommits {
    /// Where the shards and the run's record go.
    pub output: Output,
    /// The catalog's licence, for the dataset card.
    pub license: Option<String>,
}

#[tonic::async_trait]
impl CommitStore for OutputCommits {
    fn shard_name(&self, shard: u32) -> String {
        uop_dataset::shard_file_name(shard as u64)
    }

    fn location(&self, name: &str) -> String {
        self.output.location(name)
    }

    async fn stat(&self, name: &str) -> Result<StoredObject, StatError> {
        let s = self.output.stat(name).await.map_err(|e| {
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

    async fn write_record(&self, record: RunRecord) -> Result<String, ManifestError> {
        let RunRecord {
            manifest,
            failures,
            failures_by_kind,
            quarantined,
            sources,
            params_json,
            seed,
        } = record;
        let json =
            failures_json(&failures, &quarantined).map_err(|e| ManifestError(Box::new(e)))?;
        self.put(FAILURES_FILE, json).await?;
        let card = render_card(
            &manifest.totals,
            &CardInfo {
                sources,
                params_json,
                seed,
                failures_by_kind,
                license: self.license.clone(),
            },
        );
        self.put(CARD_FILE, card).await?;
        // Last: a manifest present means the record is whole.
        self.output
            .write_file(MANIFEST_FILE, &manifest.path)
            .await
            .map_err(|e| ManifestError(Box::new(e)))
    }
}

impl OutputCommits {
    /// Writes one file of the run's record; returns where it went.
    async fn put(&self, name: &str, text: String) -> Result<String, ManifestError> {
        self.output
            .write(name, text.into_bytes())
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
