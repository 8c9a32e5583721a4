//! A shard record's binary layout in the job state: one tag byte, then protobuf.
//!
//! The JSON layout (`shard::StoredShard`) spelled every field's name and the SHA-256 twice as
//! long as its bytes: about 550 bytes a committed shard, a third of which redb copied into
//! every page it split, and its encoding was the largest part of a completion's time under the
//! coordinator's lock. Protobuf keeps the fields by number (a later version adds fields as the
//! wire does) and reuses the wire's own `ShardSummary` and `ObjectFailure`. A JSON record
//! starts with `{`, so the tag byte tells the layouts apart: state files of earlier versions
//! load, and are rewritten in this layout record by record as their shards change.

use super::crashes::{Crash, Suspect};
use super::shard::{ActiveLease, Commit, ShardRecord, ShardState};
use prost::Message;
use uop_proto::farm::v1::{ObjectFailure, ShardSummary};

/// The first byte of a record in this layout (a JSON record's is `{`).
pub(super) const TAG: u8 = 0;

#[derive(Clone, PartialEq, prost::Message)]
struct PbShard {
    /// 0 pending, 1 leased, 2 done, 3 quarantined.
    #[prost(uint32, tag = "1")]
    state: u32,
    #[prost(uint32, tag = "2")]
    attempts: u32,
    #[prost(uint32, tag = "3")]
    failed: u32,
    #[prost(message, repeated, tag = "4")]
    active: Vec<PbLease>,
    #[prost(message, optional, tag = "5")]
    commit: Option<PbCommit>,
    #[prost(string, repeated, tag = "6")]
    errors: Vec<String>,
    #[prost(string, repeated, tag = "7")]
    fault_workers: Vec<String>,
    #[prost(message, repeated, tag = "8")]
    suspects: Vec<PbSuspect>,
}

#[derive(Clone, PartialEq, prost::Message)]
struct PbLease {
    #[prost(uint32, tag = "1")]
    attempt: u32,
    #[prost(string, tag = "2")]
    worker: String,
    #[prost(uint64, tag = "3")]
    started_ms: u64,
    #[prost(uint64, tag = "4")]
    deadline_ms: u64,
}

#[derive(Clone, PartialEq, prost::Message)]
struct PbCommit {
    #[prost(uint32, tag = "1")]
    attempt: u32,
    #[prost(string, tag = "2")]
    worker: String,
    #[prost(uint64, tag = "3")]
    at_ms: u64,
    #[prost(string, tag = "4")]
    location: String,
    #[prost(string, tag = "5")]
    etag: String,
    #[prost(message, repeated, tag = "6")]
    failures: Vec<ObjectFailure>,
    #[prost(message, optional, tag = "7")]
    summary: Option<ShardSummary>,
    #[prost(bool, tag = "8")]
    ids_planned: bool,
}

#[derive(Clone, PartialEq, prost::Message)]
struct PbSuspect {
    #[prost(string, tag = "1")]
    object_id: String,
    #[prost(message, repeated, tag = "2")]
    crashes: Vec<PbCrash>,
    #[prost(string, optional, tag = "3")]
    isolated: Option<String>,
}

#[derive(Clone, PartialEq, prost::Message)]
struct PbCrash {
    #[prost(string, tag = "1")]
    worker: String,
    #[prost(bool, tag = "2")]
    alone: bool,
}

fn lease_to(l: &ActiveLease) -> PbLease {
    PbLease {
        attempt: l.attempt,
        worker: l.worker.clone(),
        started_ms: l.started_ms,
        deadline_ms: l.deadline_ms,
    }
}

fn lease_from(l: PbLease) -> ActiveLease {
    ActiveLease {
        attempt: l.attempt,
        worker: l.worker,
        started_ms: l.started_ms,
        deadline_ms: l.deadline_ms,
    }
}

/// `r` in this layout, tag byte first.
pub(super) fn encode(r: &ShardRecord) -> Vec<u8> {
    let (state, active, commit) = match &r.state {
        ShardState::Pending => (0, Vec::new(), None),
        ShardState::Leased(active) => (1, active.iter().map(lease_to).collect(), None),
        ShardState::Done(c) => (
            2,
            Vec::new(),
            Some(PbCommit {
                attempt: c.attempt,
                worker: c.worker.clone(),
                at_ms: c.at_ms,
                location: c.location.clone(),
                etag: c.etag.clone(),
                failures: c.failures.clone(),
                summary: Some(c.summary.clone()),
                ids_planned: c.ids_planned,
            }),
        ),
        ShardState::Quarantined => (3, Vec::new(), None),
    };
    let pb = PbShard {
        state,
        attempts: r.attempts,
        failed: r.failed,
        active,
        commit,
        errors: r.errors.clone(),
        fault_workers: r.fault_workers.clone(),
        suspects: r
            .suspects
            .iter()
            .map(|s| PbSuspect {
                object_id: s.object_id.clone(),
                crashes: s
                    .crashes
                    .iter()
                    .map(|c| PbCrash {
                        worker: c.worker.clone(),
                        alone: c.alone,
                    })
                    .collect(),
                isolated: s.isolated.clone(),
            })
            .collect(),
    };
    let mut out = Vec::with_capacity(1 + pb.encoded_len());
    out.push(TAG);
    pb.encode(&mut out)
        .expect("a Vec grows to hold whatever is encoded into it");
    out
}

/// The record of `bytes` (after the tag byte), or why it is not one.
pub(super) fn decode(bytes: &[u8]) -> Result<ShardRecord, String> {
    let pb = PbShard::decode(bytes).map_err(|e| e.to_string())?;
    let (active, commit) = (pb.active.len(), pb.commit.is_some());
    let state = match (pb.state, pb.active, pb.commit) {
        (0, a, None) if a.is_empty() => ShardState::Pending,
        (1, a, None) if !a.is_empty() => {
            ShardState::Leased(a.into_iter().map(lease_from).collect())
        }
        (2, a, Some(c)) if a.is_empty() => ShardState::Done(Box::new(Commit {
            attempt: c.attempt,
            worker: c.worker,
            at_ms: c.at_ms,
            location: c.location,
            etag: c.etag,
            failures: c.failures,
            summary: c.summary.unwrap_or_default(),
            stripped: false,
            ids_planned: c.ids_planned,
        })),
        (3, a, None) if a.is_empty() => ShardState::Quarantined,
        (s, _, _) => {
            return Err(format!(
                "stored shard is in state {s} with {active} leases and {} commit",
                if commit { "a" } else { "no" }
            ))
        }
    };
    Ok(ShardRecord {
        state,
        attempts: pb.attempts,
        failed: pb.failed,
        errors: pb.errors,
        fault_workers: pb.fault_workers,
        suspects: pb
            .suspects
            .into_iter()
            .map(|s| Suspect {
                object_id: s.object_id,
                crashes: s
                    .crashes
                    .into_iter()
                    .map(|c| Crash {
                        worker: c.worker,
                        alone: c.alone,
                    })
                    .collect(),
                isolated: s.isolated,
            })
            .collect(),
    })
}
