//! Where one shard stands: pending, leased (to whom, until when), done (with the commit) or
//! quarantined, as one enum whose variants carry their data, so that "done without a commit" or
//! "pending with a live lease" cannot be represented; and the layout it is stored in.

use super::commits::ObjectFailure;
use super::crashes::Suspect;
use crate::error::StaleReason;
use serde::{Deserialize, Serialize};
use uop_proto::farm::v1::ShardSummary;

/// Errors kept per shard: the first ones and the latest, so a shard that keeps coming back
/// cannot grow its record (and the status) without bound.
const MAX_SHARD_ERRORS: usize = 16;

/// One worker's hold on a shard.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub(super) struct ActiveLease {
    pub(super) attempt: u32,
    pub(super) worker: String,
    pub(super) started_ms: u64,
    pub(super) deadline_ms: u64,
}

/// What a shard was committed with: which attempt of which worker and when, where it was
/// published, the objects that could not be labelled, and the writer's summary of the shard.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
// Stored as the tuple earlier versions wrote, so a coordinator resumes their state files.
#[serde(from = "StoredCommit", into = "StoredCommit")]
pub(super) struct Commit {
    pub(super) attempt: u32,
    pub(super) worker: String,
    pub(super) at_ms: u64,
    /// Where the shard was published (a path or an object-store URL).
    pub(super) location: String,
    /// The object store's ETag of the shard (empty for a directory output).
    pub(super) etag: String,
    /// The shard's objects that could not be labelled, as the worker reported them.
    pub(super) failures: Vec<ObjectFailure>,
    /// The shard as its writer summarised it: what the manifest lists. In a commit stored
    /// before summaries existed, `file` is empty and only the fields earlier completions
    /// carried are set (see `Coordinator::summaries`).
    pub(super) summary: ShardSummary,
    /// Held in memory without what only the run's record reads (see [`Commit::strip`]).
    pub(super) stripped: bool,
    /// The summary's object ids were the shard's planned objects less the failures, in plan
    /// order, and are stored as that (an empty list): a third of a record at 16 objects a
    /// shard. Its parameters' hash, always the job's (checked), is stored empty too.
    pub(super) ids_planned: bool,
}

impl Commit {
    /// Drops what only the run's record needs: the object ids, the file's name, location and
    /// checksums, the parameters' hash, the writer's version and the worker. Kept: the
    /// attempt, the time, the failures, the audit and the counts, which calls and the status
    /// read. A commit is final and is stored whole when it is made; the record reads it back
    /// from the store. At a million shards this is most of the coordinator's memory.
    pub(super) fn strip(&mut self) {
        self.stripped = true;
        self.worker = String::new();
        self.location = String::new();
        self.etag = String::new();
        let s = &mut self.summary;
        s.object_ids = Vec::new();
        s.file = String::new();
        s.sha256 = String::new();
        s.params_sha256 = String::new();
        s.generator_version = String::new();
        self.failures.shrink_to_fit();
    }
}

/// [`Commit`]'s layout in the job state: `[attempt, worker, completion, at_ms]`.
type StoredCommit = (u32, String, StoredCompletion, u64);

/// The completion as the job state holds it: one JSON object with the fields earlier versions
/// wrote (`location`, `sha256`, `bytes`, `objects`, `views`, `failures`, `etag`,
/// `generator_version`, `audit`), which the summary's own names match, plus the summary's
/// newer ones (`file`, `object_ids`, `shard_index`, `params_sha256`), and `ids_planned` where
/// the ids and the parameters' hash are left to the plan and the job (see
/// [`Commit::ids_planned`]). Older files load (the newer fields default); an older coordinator
/// reads this one, and lists no object ids for a shard stored with `ids_planned`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
struct StoredCompletion {
    location: String,
    #[serde(flatten)]
    summary: ShardSummary,
    failures: Vec<ObjectFailure>,
    #[serde(default)]
    etag: String,
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    ids_planned: bool,
}

impl From<StoredCommit> for Commit {
    fn from((attempt, worker, c, at_ms): StoredCommit) -> Self {
        Commit {
            attempt,
            worker,
            at_ms,
            location: c.location,
            etag: c.etag,
            failures: c.failures,
            summary: c.summary,
            stripped: false,
            ids_planned: c.ids_planned,
        }
    }
}

impl From<Commit> for StoredCommit {
    fn from(c: Commit) -> Self {
        let stored = StoredCompletion {
            location: c.location,
            summary: c.summary,
            failures: c.failures,
            etag: c.etag,
            ids_planned: c.ids_planned,
        };
        (c.attempt, c.worker, stored, c.at_ms)
    }
}

/// Where a shard stands.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(super) enum ShardState {
    /// Waiting for a worker.
    Pending,
    /// Held by one worker, or two when speculated: never empty (a shard whose last lease goes
    /// is pending or quarantined again).
    Leased(Vec<ActiveLease>),
    /// Committed, with what it was committed with (boxed: a commit is ten times the size of the
    /// other states, and most shards of a run are not done).
    Done(Box<Commit>),
    /// Out of the run: it failed too often.
    Quarantined,
}

/// A shard's record: its state and the history every state keeps.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(try_from = "StoredShard", into = "StoredShard")]
pub(super) struct ShardRecord {
    pub(super) state: ShardState,
    /// Attempts handed out so far; the next lease gets `attempts + 1`, so attempt numbers are
    /// never reused.
    pub(super) attempts: u32,
    /// Attempts that failed or expired: these, not releases, lead to quarantine.
    pub(super) failed: u32,
    pub(super) errors: Vec<String>,
    /// Workers that gave the shard back with a fault of their own: such faults do not count
    /// against the shard, unless `max_attempts` different workers all had one on it.
    pub(super) fault_workers: Vec<String>,
    /// Objects that were in flight when the labeller crashed (see `crashes`).
    pub(super) suspects: Vec<Suspect>,
}

impl ShardRecord {
    /// A shard no worker has seen.
    pub(super) fn new() -> Self {
        ShardRecord {
            state: ShardState::Pending,
            attempts: 0,
            failed: 0,
            errors: Vec::new(),
            fault_workers: Vec::new(),
            suspects: Vec::new(),
        }
    }

    /// The leases held on it (none unless it is leased).
    pub(super) fn leases(&self) -> &[ActiveLease] {
        match &self.state {
            ShardState::Leased(active) => active,
            _ => &[],
        }
    }

    /// The commit it was committed with, when it is done.
    pub(super) fn commit(&self) -> Option<&Commit> {
        match &self.state {
            ShardState::Done(c) => Some(c),
            _ => None,
        }
    }

    /// Whether it is out of the run for good: done or quarantined.
    pub(super) fn is_settled(&self) -> bool {
        matches!(self.state, ShardState::Done(_) | ShardState::Quarantined)
    }

    /// Adds a lease; the shard is leased from now on.
    pub(super) fn add_lease(&mut self, lease: ActiveLease) {
        match &mut self.state {
            ShardState::Leased(active) => active.push(lease),
            _ => self.state = ShardState::Leased(vec![lease]),
        }
    }

    /// Drops the lease of `attempt` by `worker`; when no lease is left the shard is pending
    /// again and `true` comes back, so the caller may quarantine it instead.
    pub(super) fn drop_lease(&mut self, attempt: u32, worker: &str) -> bool {
        self.drop_leases(|l| l.attempt == attempt && l.worker == worker)
    }

    /// Drops the leases `gone` picks; `true` when that left none (the shard is then pending).
    pub(super) fn drop_leases(&mut self, mut gone: impl FnMut(&ActiveLease) -> bool) -> bool {
        let ShardState::Leased(active) = &mut self.state else {
            return false;
        };
        active.retain(|l| !gone(l));
        if active.is_empty() {
            self.state = ShardState::Pending;
            true
        } else {
            false
        }
    }

    /// Why a lease on this shard is no longer current, from where the shard stands.
    pub(super) fn stale_reason(&self) -> StaleReason {
        match self.state {
            ShardState::Done(_) => StaleReason::Done,
            ShardState::Quarantined => StaleReason::Quarantined,
            ShardState::Pending | ShardState::Leased(_) => StaleReason::Superseded,
        }
    }

    /// Adds `e` to the errors, keeping the first half of [`MAX_SHARD_ERRORS`] and the latest.
    pub(super) fn push_error(&mut self, e: String) {
        if self.errors.len() >= MAX_SHARD_ERRORS {
            self.errors.remove(MAX_SHARD_ERRORS / 2);
        }
        self.errors.push(e);
    }
}

impl crate::store::ShardBytes for ShardRecord {
    fn to_stored(&self) -> Vec<u8> {
        super::shard_binary::encode(self)
    }

    /// Either layout: the binary one, or the JSON one of earlier versions.
    fn from_stored(bytes: &[u8]) -> Result<Self, String> {
        match bytes.split_first() {
            Some((&super::shard_binary::TAG, rest)) => super::shard_binary::decode(rest),
            _ => serde_json::from_slice(bytes).map_err(|e| e.to_string()),
        }
    }
}

/// The state's name as stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
enum StoredState {
    Pending,
    Leased,
    Done,
    Quarantined,
}

/// [`ShardRecord`]'s layout in the job state, field for field what earlier versions wrote (a
/// state beside the leases and an optional commit), so a coordinator resumes their files and
/// writes the same bytes.
#[derive(Serialize, Deserialize)]
struct StoredShard {
    state: StoredState,
    attempts: u32,
    failed: u32,
    active: Vec<ActiveLease>,
    completion: Option<Commit>,
    errors: Vec<String>,
    #[serde(default)]
    fault_workers: Vec<String>,
    // Left out when empty: a shard that never crashed is stored as before suspects existed.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    suspects: Vec<Suspect>,
}

/// A stored shard whose state and data disagree (no version writes one).
#[derive(Debug, thiserror::Error)]
#[error("stored shard is {state:?} with {leases} leases and {} commit", if *.committed { "a" } else { "no" })]
pub(super) struct InconsistentShard {
    state: StoredState,
    leases: usize,
    committed: bool,
}

impl TryFrom<StoredShard> for ShardRecord {
    type Error = InconsistentShard;

    fn try_from(s: StoredShard) -> Result<Self, Self::Error> {
        let err = InconsistentShard {
            state: s.state,
            leases: s.active.len(),
            committed: s.completion.is_some(),
        };
        let state = match (s.state, s.active.is_empty(), s.completion) {
            (StoredState::Pending, true, None) => ShardState::Pending,
            (StoredState::Leased, false, None) => ShardState::Leased(s.active),
            (StoredState::Done, true, Some(c)) => ShardState::Done(Box::new(c)),
            (StoredState::Quarantined, true, None) => ShardState::Quarantined,
            _ => return Err(err),
        };
        Ok(ShardRecord {
            state,
            attempts: s.attempts,
            failed: s.failed,
            errors: s.errors,
            fault_workers: s.fault_workers,
            suspects: s.suspects,
        })
    }
}

impl From<ShardRecord> for StoredShard {
    fn from(r: ShardRecord) -> Self {
        let (state, active, completion) = match r.state {
            ShardState::Pending => (StoredState::Pending, Vec::new(), None),
            ShardState::Leased(active) => (StoredState::Leased, active, None),
            ShardState::Done(c) => (StoredState::Done, Vec::new(), Some(*c)),
            ShardState::Quarantined => (StoredState::Quarantined, Vec::new(), None),
        };
        StoredShard {
            state,
            attempts: r.attempts,
            failed: r.failed,
            active,
            completion,
            errors: r.errors,
            fault_workers: r.fault_workers,
            suspects: r.suspects,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn records_are_stored_in_the_layout_earlier_versions_wrote() {
        // Written by the coordinator before the state became one enum (and before completions
        // carried the audit or the writer's summary).
        let leased = r#"{"state":"leased","attempts":2,"failed":1,"active":[{"attempt":2,"worker":"w-1","started_ms":5,"deadline_ms":9}],"completion":null,"errors":["lease expired at attempt 1"],"fault_workers":[]}"#;
        let done = r#"{"state":"done","attempts":1,"failed":0,"active":[],"completion":[1,"w-1",{"location":"x","sha256":"s","bytes":1,"objects":4,"views":0,"failures":[],"etag":"","generator_version":""},7],"errors":[],"fault_workers":["w-2"]}"#;
        let pending = r#"{"state":"pending","attempts":0,"failed":0,"active":[],"completion":null,"errors":[]}"#;
        let rec: ShardRecord = serde_json::from_str(leased).unwrap();
        assert_eq!(serde_json::to_string(&rec).unwrap(), leased);
        assert_eq!(rec.leases().len(), 1);
        assert_eq!(rec.leases()[0].deadline_ms, 9);
        let rec: ShardRecord = serde_json::from_str(done).unwrap();
        let c = rec.commit().unwrap();
        assert_eq!((c.attempt, c.worker.as_str(), c.at_ms), (1, "w-1", 7));
        assert_eq!(c.location, "x");
        let want = ShardSummary {
            sha256: "s".into(),
            bytes: 1,
            objects: 4,
            ..Default::default()
        };
        assert_eq!(c.summary, want);
        assert_eq!(rec.fault_workers, ["w-2"]);
        // Written back, the completion keeps every field an earlier version reads, with the
        // summary's own beside them, and loads as it was.
        let text = serde_json::to_string(&rec).unwrap();
        assert!(
            text.contains(r#"{"location":"x","file":"","sha256":"s","bytes":1,"objects":4,"views":0,"object_ids":[],"shard_index":0,"params_sha256":"","generator_version":"","failures":[],"etag":""}"#),
            "{text}"
        );
        assert_eq!(serde_json::from_str::<ShardRecord>(&text).unwrap(), rec);
        // Files from before fault_workers existed.
        let rec: ShardRecord = serde_json::from_str(pending).unwrap();
        assert_eq!(rec, ShardRecord::new());
    }

    #[test]
    fn a_commit_with_its_summary_round_trips() {
        let mut rec = ShardRecord::new();
        rec.state = ShardState::Done(Box::new(Commit {
            attempt: 2,
            worker: "w-3".into(),
            at_ms: 11,
            location: "s3://b/shard-00002.mcap".into(),
            etag: "\"e\"".into(),
            failures: vec![ObjectFailure {
                object_id: "o9".into(),
                kind: uop_proto::farm::v1::FailureKind::Timeout.into(),
                ..Default::default()
            }],
            summary: ShardSummary {
                file: "shard-00002.mcap".into(),
                object_ids: vec!["o1".into(), "o2".into()],
                shard_index: 2,
                audit: Some(uop_proto::farm::v1::LabelAudit {
                    planes: 3,
                    ..Default::default()
                }),
                ..Default::default()
            },
            stripped: false,
            ids_planned: false,
        }));
        let text = serde_json::to_string(&rec).unwrap();
        assert!(text.contains(r#""audit":{"planes":3,"#), "{text}");
        assert_eq!(serde_json::from_str::<ShardRecord>(&text).unwrap(), rec);
    }

    /// A committed shard as a worker reports one: every field of the summary set.
    fn committed() -> ShardRecord {
        let mut rec = ShardRecord::new();
        rec.attempts = 2;
        rec.failed = 1;
        rec.errors = vec!["lease expired at attempt 1".into()];
        rec.fault_workers = vec!["w-9".into()];
        rec.suspects = vec![Suspect {
            object_id: "o3".into(),
            crashes: vec![super::super::crashes::Crash {
                worker: "w-9".into(),
                alone: true,
            }],
            isolated: Some("crashed twice".into()),
        }];
        rec.state = ShardState::Done(Box::new(Commit {
            attempt: 2,
            worker: "worker-0017".into(),
            at_ms: 1_766_000_000_123,
            location: "/data/out/shard-0000123.mcap".into(),
            etag: String::new(),
            failures: vec![ObjectFailure {
                object_id: "o9".into(),
                rel_path: "a/o9.obj".into(),
                reason: "no faces".into(),
                kind: uop_proto::farm::v1::FailureKind::Mesh.into(),
            }],
            summary: ShardSummary {
                file: "shard-0000123.mcap".into(),
                sha256: "9f".repeat(32),
                bytes: 1 << 20,
                objects: 15,
                views: 120,
                object_ids: Vec::new(),
                shard_index: 123,
                params_sha256: String::new(),
                generator_version: "uop-farm 0.1.0".into(),
                audit: Some(uop_proto::farm::v1::LabelAudit {
                    planes: 60,
                    disagreements: 2,
                    slid: 1,
                    ..Default::default()
                }),
            },
            stripped: false,
            ids_planned: true,
        }));
        rec
    }

    #[test]
    fn every_state_round_trips_in_the_binary_layout() {
        use crate::store::ShardBytes;
        let mut leased = ShardRecord::new();
        leased.add_lease(ActiveLease {
            attempt: 3,
            worker: "w-1".into(),
            started_ms: 5,
            deadline_ms: 9,
        });
        leased.add_lease(ActiveLease {
            attempt: 4,
            worker: "w-2".into(),
            started_ms: 6,
            deadline_ms: 10,
        });
        let mut quarantined = ShardRecord::new();
        quarantined.state = ShardState::Quarantined;
        quarantined.failed = 3;
        for rec in [ShardRecord::new(), leased, committed(), quarantined] {
            let bytes = rec.to_stored();
            assert_eq!(bytes[0], super::super::shard_binary::TAG);
            assert_eq!(ShardRecord::from_stored(&bytes).unwrap(), rec);
        }
    }

    #[test]
    fn a_committed_shard_takes_under_half_its_json() {
        use crate::store::ShardBytes;
        let rec = committed();
        let (binary, json) = (rec.to_stored(), serde_json::to_vec(&rec).unwrap());
        assert!(
            binary.len() * 2 < json.len(),
            "{} vs {}",
            binary.len(),
            json.len()
        );
        // Both layouts load through the store's one entry point.
        assert_eq!(ShardRecord::from_stored(&json).unwrap(), rec);
    }

    #[test]
    fn a_damaged_binary_record_is_an_error_not_a_shard() {
        use crate::store::ShardBytes;
        let bytes = committed().to_stored();
        assert!(ShardRecord::from_stored(&bytes[..bytes.len() / 2]).is_err());
        // Done without its commit: a state no version writes.
        let mut pending = ShardRecord::new().to_stored();
        pending.extend([0x08, 2]); // field 1 (state) = 2, done
        let e = ShardRecord::from_stored(&pending).unwrap_err();
        assert!(e.contains("state 2 with 0 leases and no commit"), "{e}");
    }

    #[test]
    fn a_state_that_disagrees_with_its_data_is_refused() {
        let done_without_commit =
            r#"{"state":"done","attempts":1,"failed":0,"active":[],"completion":null,"errors":[]}"#;
        let e = serde_json::from_str::<ShardRecord>(done_without_commit).unwrap_err();
        assert!(
            e.to_string().contains("Done with 0 leases and no commit"),
            "{e}"
        );
        let leased_without_lease = r#"{"state":"leased","attempts":1,"failed":0,"active":[],"completion":null,"errors":[]}"#;
        assert!(serde_json::from_str::<ShardRecord>(leased_without_lease).is_err());
    }

    #[test]
    fn dropping_the_last_lease_makes_the_shard_pending() {
        let mut rec = ShardRecord::new();
        let lease = |attempt, worker: &str| ActiveLease {
            attempt,
            worker: worker.into(),
            started_ms: 0,
            deadline_ms: 10,
        };
        rec.add_lease(lease(1, "a"));
        rec.add_lease(lease(2, "b"));
        assert!(!rec.drop_lease(1, "b"), "no such lease: nothing changes");
        assert_eq!(rec.leases().len(), 2);
        assert!(!rec.drop_lease(1, "a"));
        assert!(matches!(rec.state, ShardState::Leased(_)));
        assert!(rec.drop_lease(2, "b"));
        assert_eq!(rec.state, ShardState::Pending);
    }
}
