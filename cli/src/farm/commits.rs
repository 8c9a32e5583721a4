//! The coordinator's view of the output: [`CommitStore`] over the worker's [`Output`], so the
//! coordinator checks completions and writes the manifest through the same code that
//! publishes shards.

use uop_coordinator::{CommitStore, CommittedShard, ManifestError, StatError, StoredObject};
use uop_dataset::{Manifest, ShardEntry, MANIFEST_FILE};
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

    async fn write_manifest(&self, shards: Vec<CommittedShard>) -> Result<String, ManifestError> {
        let manifest = Manifest::from_entries(shards.into_iter().map(entry).collect());
        self.0
            .write(MANIFEST_FILE, manifest.to_json().into_bytes())
            .await
            .map_err(|e| ManifestError(Box::new(e)))
    }
}

/// A committed shard as the manifest lists it.
fn entry(s: CommittedShard) -> ShardEntry {
    ShardEntry {
        file: s.file,
        sha256: s.completion.sha256,
        bytes: s.completion.bytes,
        objects: s.completion.objects as u64,
        views: s.completion.views as u64,
        object_ids: s.object_ids,
        shard_index: s.shard as u64,
        params_sha256: s.params_sha256,
        generator_version: s.completion.generator_version,
        audit: s.completion.audit,
    }
}
