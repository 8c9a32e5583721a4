//! Objects that crash the labeller: a panic a worker caught, or a worker process that died
//! (an abort, an out-of-memory kill) with objects in flight, as its successor reports from the
//! journal. Each crash makes its objects suspects of the shard; a suspect is labelled alone on
//! the next attempt, so that a second crash names it by itself. An object that crashed two
//! different workers, once at least alone, is isolated: later leases tell workers not to label
//! it, it fails with kind `crashed`, and the rest of its shard is labelled.
//!
//! None of this counts against the worker (it did nothing wrong) or, while objects are named,
//! against the shard; so that every run ends all the same, a shard is quarantined after
//! [`MAX_CRASHES_PER_ATTEMPT`] × `max_attempts` crashes.

use super::coordinator::Coordinator;
use super::shard::{ShardRecord, ShardState};
use crate::error::CoordinatorError;
use serde::{Deserialize, Serialize};
use uop_proto::rpc::{cap, MAX_NAME_BYTES, MAX_REASON_BYTES};

/// Crashes a shard may see per allowed attempt before it is quarantined: a shard with several
/// crashing objects needs a few attempts each, but not without end.
pub const MAX_CRASHES_PER_ATTEMPT: u32 = 3;

/// Crashes kept per suspect: isolation needs two, the rest only shows in the status.
const MAX_CRASHES_KEPT: usize = 8;

/// One crash of the labeller with this object in flight.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub(super) struct Crash {
    /// The worker that crashed.
    pub(super) worker: String,
    /// Whether the object was the only one in flight (a caught panic always is).
    pub(super) alone: bool,
}

/// An object of the shard that was in flight when the labeller crashed.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub(super) struct Suspect {
    pub(super) object_id: String,
    pub(super) crashes: Vec<Crash>,
    /// Set once it is isolated: the failure's reason.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub(super) isolated: Option<String>,
}

/// How a crash came to be known.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum CrashSource {
    /// The worker caught a panic labelling the object.
    Panic,
    /// The worker process died; its successor's journal named the objects in flight.
    Death,
}

impl ShardRecord {
    /// The suspect `object_id`, if it is one.
    pub(super) fn suspect(&self, object_id: &str) -> Option<&Suspect> {
        self.suspects.iter().find(|s| s.object_id == object_id)
    }

    /// Whether `worker` crashed on one of the suspects still to be decided: it is then not the
    /// one to try them again, when another worker can.
    pub(super) fn crashed_on(&self, worker: &str) -> bool {
        self.suspects
            .iter()
            .filter(|s| s.isolated.is_none())
            .any(|s| s.crashes.iter().any(|c| c.worker == worker))
    }

    fn crashes(&self) -> u32 {
        self.suspects.iter().map(|s| s.crashes.len() as u32).sum()
    }
}

impl Coordinator {
    /// Workers heard from within the last lease time: who could try a suspect again.
    pub(super) fn live_workers(&self, now_ms: u64) -> usize {
        let since = now_ms.saturating_sub(self.spec.lease_ms);
        self.workers
            .values()
            .filter(|w| w.last_seen_ms >= since)
            .count()
    }

    /// `worker`'s labeller panicked on `object_id` of the shard it holds (`reason` says how):
    /// the lease goes back and the object is a suspect, isolated if it crashed another worker
    /// before. Neither the worker nor the shard is charged.
    pub fn panicked(
        &mut self,
        worker: &str,
        shard: u32,
        attempt: u32,
        object_id: &str,
        reason: &str,
        now_ms: u64,
    ) -> Result<(), CoordinatorError> {
        self.touch(worker, now_ms)?;
        self.active_mut(shard, attempt, worker)?;
        if !self.plan_has(shard, object_id) {
            return Err(CoordinatorError::InvalidRequest(format!(
                "object {:?} is not one of shard {shard}'s",
                cap(object_id, MAX_NAME_BYTES)
            )));
        }
        let live = self.live_workers(now_ms);
        let max = self.spec.max_attempts;
        let s = &mut self.shards[shard as usize];
        s.drop_lease(attempt, worker);
        s.push_error(format!(
            "attempt {attempt} on {worker}: {}",
            cap(reason, MAX_REASON_BYTES)
        ));
        record(
            s,
            shard,
            &[object_id],
            worker,
            CrashSource::Panic,
            live,
            max,
        );
        self.persist(&[shard], Some(worker))
    }

    /// A worker process died holding `attempt` of `shard` as `dead` (reported by its successor,
    /// `reporter`, from the journal), labelling `in_flight`. Its lease, if still held, is
    /// dropped at once, without waiting for it to expire. The objects become suspects; a death
    /// with no object in flight is the shard's failed attempt, as an expiry would have been.
    /// A report about a worker this coordinator never registered, or an attempt it never
    /// handed out, is ignored (with a warning): it says nothing about this job.
    pub fn died(
        &mut self,
        reporter: &str,
        dead: &str,
        shard: u32,
        attempt: u32,
        in_flight: &[String],
        now_ms: u64,
    ) -> Result<(), CoordinatorError> {
        self.touch(reporter, now_ms)?;
        let known = self.workers.contains_key(dead)
            && self
                .shards
                .get(shard as usize)
                .is_some_and(|s| attempt >= 1 && attempt <= s.attempts);
        if !known {
            tracing::warn!(
                reporter,
                dead = cap(dead, MAX_NAME_BYTES),
                shard,
                attempt,
                "a crash report about no lease of this job: ignored"
            );
            return Ok(());
        }
        let in_plan: Vec<&str> = in_flight
            .iter()
            .map(String::as_str)
            .filter(|o| self.plan_has(shard, o))
            .collect();
        let live = self.live_workers(now_ms);
        let max = self.spec.max_attempts;
        let s = &mut self.shards[shard as usize];
        let held = s
            .leases()
            .iter()
            .any(|l| l.attempt == attempt && l.worker == dead);
        if !held && s.is_settled() {
            return Ok(());
        }
        let emptied = held && s.drop_lease(attempt, dead);
        if in_plan.is_empty() {
            // Not an object's doing as far as anyone can tell: the attempt failed, as when its
            // lease expires (which, if it already did, was counted then).
            if held {
                s.failed += 1;
                s.push_error(format!(
                    "attempt {attempt}: worker {dead} died with no object in flight"
                ));
                if emptied && s.failed >= max {
                    tracing::warn!(shard, "quarantined after {} failed attempts", s.failed);
                    s.state = ShardState::Quarantined;
                }
            }
        } else {
            s.push_error(format!(
                "attempt {attempt}: worker {dead} died labelling {}",
                in_plan.join(", ")
            ));
            record(s, shard, &in_plan, dead, CrashSource::Death, live, max);
        }
        self.persist(&[shard], Some(reporter))
    }

    /// Whether `object_id` is one of `shard`'s planned objects.
    fn plan_has(&self, shard: u32, object_id: &str) -> bool {
        self.catalog
            .find(object_id)
            .is_some_and(|i| self.plan.range(&self.catalog, shard).contains(&i))
    }
}

/// Counts a crash of `worker` against `objects` of shard `k`, isolating those that now crashed
/// two different workers, once at least alone. With only one worker alive, two alone crashes
/// on it are enough: no other worker will come to confirm them, and the run must end.
fn record(
    s: &mut ShardRecord,
    k: u32,
    objects: &[&str],
    worker: &str,
    how: CrashSource,
    live_workers: usize,
    max_attempts: u32,
) {
    let alone = how == CrashSource::Panic || objects.len() == 1;
    for &o in objects {
        let i = match s.suspects.iter().position(|x| x.object_id == o) {
            Some(i) => i,
            None => {
                s.suspects.push(Suspect {
                    object_id: o.to_string(),
                    crashes: Vec::new(),
                    isolated: None,
                });
                s.suspects.len() - 1
            }
        };
        let x = &mut s.suspects[i];
        if x.crashes.len() < MAX_CRASHES_KEPT {
            x.crashes.push(Crash {
                worker: worker.to_string(),
                alone,
            });
        }
        if x.isolated.is_some() {
            continue;
        }
        let mut workers: Vec<&str> = x.crashes.iter().map(|c| c.worker.as_str()).collect();
        workers.sort_unstable();
        workers.dedup();
        let alone_crashes = x.crashes.iter().filter(|c| c.alone).count();
        let confirmed =
            alone_crashes >= 1 && workers.len() >= 2 || live_workers <= 1 && alone_crashes >= 2;
        if confirmed {
            let how = match how {
                CrashSource::Panic => "panicked",
                CrashSource::Death => "died",
            };
            let reason = format!(
                "the labeller crashed on it on {} (last: the worker {how}); isolated",
                workers.join(", ")
            );
            tracing::warn!(shard = k, object = o, "{reason}");
            x.isolated = Some(reason);
        }
    }
    if s.crashes() >= MAX_CRASHES_PER_ATTEMPT * max_attempts && !s.is_settled() {
        tracing::warn!(shard = k, "quarantined after {} crashes", s.crashes());
        s.push_error(format!("quarantined after {} crashes", s.crashes()));
        s.drop_leases(|_| true);
        s.state = ShardState::Quarantined;
    }
}
