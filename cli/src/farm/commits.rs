//! The coordinator's view of the output: [`CommitStore`] over the worker's [`Output`], so the
//! coordinator checks completions and writes the manifest through the same code that
//! publishes shards.

use uop_coordinator::{CommitStore, ManifestError, ShardSummary, StatError, StoredObject};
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
}
