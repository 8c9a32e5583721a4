//! Commits: what a worker reports when a shard is written and published, recording it (the
//! first valid completion wins), a shard-level failure, and what the committed shards hold.

use super::coordinator::Coordinator;
use super::shard::{Commit, ShardState};
use crate::commit::CommittedShard;
use crate::error::CoordinatorError;
use serde::{Deserialize, Serialize};

/// An object a worker could not label (unreadable or unusable mesh), with the reason: the
/// message the worker sends, kept as it arrived.
pub use uop_proto::farm::v1::ObjectFailure;

/// What a worker reports when a shard is written and committed.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Completion {
    /// Where the shard was published (a path or an object-store URL).
    pub location: String,
    /// SHA-256 (hex) of the shard file's bytes.
    pub sha256: String,
    /// Size of the shard file.
    pub bytes: u64,
    /// Objects the shard holds (the shard's objects less its failures).
    pub objects: u32,
    /// Partial views the shard holds.
    pub views: u32,
    /// The shard's objects that could not be labelled.
    pub failures: Vec<ObjectFailure>,
    /// The object store's ETag of the shard (empty for a directory output).
    #[serde(default)]
    pub etag: String,
    /// Version of the labeler that wrote the shard.
    #[serde(default)]
    pub generator_version: String,
    /// The label-fidelity audit of its objects, when the worker reported one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub audit: Option<uop_proto::audit::AuditCounts>,
}

impl Coordinator {
    /// Records a committed shard. Only a current attempt may complete it; the first valid
    /// completion wins and later ones (a duplicate, a worker that was paused past its lease)
    /// are refused.
    pub fn complete(
        &mut self,
        worker: &str,
        shard: u32,
        attempt: u32,
        completion: Completion,
        now_ms: u64,
    ) -> Result<(), CoordinatorError> {
        self.touch(worker, now_ms)?;
        let mut touched = self.expire(now_ms);
        let started_ms = self.active_mut(shard, attempt, worker)?.started_ms;
        self.shard_ms.push(now_ms.saturating_sub(started_ms));
        // Every other lease on it (a speculative duplicate) goes with the state.
        self.shards[shard as usize].state = ShardState::Done(Box::new(Commit {
            attempt,
            worker: worker.to_string(),
            completion,
            at_ms: now_ms,
        }));
        if let Some(w) = self.workers.get_mut(worker) {
            w.shards_done += 1;
            w.faults = 0;
        }
        touched.push(shard);
        self.persist(&touched, Some(worker))
    }

    /// A shard-level failure (the worker could not write or commit it).
    pub fn fail(
        &mut self,
        worker: &str,
        shard: u32,
        attempt: u32,
        error: &str,
        now_ms: u64,
    ) -> Result<(), CoordinatorError> {
        self.touch(worker, now_ms)?;
        self.active_mut(shard, attempt, worker)?;
        let max = self.spec.max_attempts;
        let s = &mut self.shards[shard as usize];
        let emptied = s.drop_lease(attempt, worker);
        s.errors
            .push(format!("attempt {attempt} on {worker}: {error}"));
        s.failed += 1;
        if emptied && s.failed >= max {
            tracing::warn!(
                shard,
                "quarantined after {} failed attempts: {error}",
                s.failed
            );
            s.state = ShardState::Quarantined;
        }
        self.persist(&[shard], Some(worker))
    }

    /// The label audit of every committed shard whose worker reported one, without copying the
    /// completions' failure lists (status asks for it on every poll).
    pub fn audits(&self) -> Vec<(u32, uop_proto::audit::AuditCounts)> {
        self.shards
            .iter()
            .enumerate()
            .filter_map(|(k, s)| Some((k as u32, s.commit()?.completion.audit?)))
            .collect()
    }

    /// Every committed shard and what its worker reported.
    pub fn completions(&self) -> Vec<(u32, Completion)> {
        self.shards
            .iter()
            .enumerate()
            .filter_map(|(k, s)| Some((k as u32, s.commit()?.completion.clone())))
            .collect()
    }

    /// Every committed shard with what the manifest lists: file name, checksums and counts as
    /// checked at commit, and the objects in the order the worker writes them (the shard's
    /// objects less its failures).
    pub fn committed(&self, file_name: impl Fn(u32) -> String) -> Vec<CommittedShard> {
        self.shards
            .iter()
            .enumerate()
            .filter_map(|(k, s)| {
                let c = s.commit()?;
                let failed: std::collections::HashSet<&str> = c
                    .completion
                    .failures
                    .iter()
                    .map(|f| f.object_id.as_str())
                    .collect();
                let k = k as u32;
                Some(CommittedShard {
                    shard: k,
                    file: file_name(k),
                    completion: c.completion.clone(),
                    object_ids: self
                        .plan
                        .objects(&self.catalog, k)
                        .iter()
                        .filter(|e| !failed.contains(e.object_id.as_str()))
                        .map(|e| e.object_id.clone())
                        .collect(),
                    params_sha256: self.spec.params_sha256.clone(),
                })
            })
            .collect()
    }
}
