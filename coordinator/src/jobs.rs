//! The job: shards handed out under leases, completions, retries, quarantine, status.
//!
//! All times are milliseconds since the Unix epoch, passed in by the caller, so the state
//! machine is testable and a restarted coordinator keeps the deadlines it promised.

use crate::catalog::{Catalog, CatalogEntry};
use crate::commit::CommittedShard;
use crate::error::{CoordinatorError, StaleReason};
use crate::plan::ShardPlan;
use crate::store::{Batch, Store};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, VecDeque};
use std::path::Path;
use uop_proto::rpc::{cap, MAX_NAME_BYTES, MAX_REASON_BYTES};

/// A worker's own faults in a row after which it is fenced (given no lease for a while).
pub const FENCE_AFTER: u32 = 3;

/// Longest fence, however often a worker keeps failing.
const MAX_FENCE_MS: u64 = 10 * 60 * 1000;

/// Errors kept per shard: the first ones and the latest, so a shard that keeps coming back
/// cannot grow its record (and the status) without bound.
const MAX_SHARD_ERRORS: usize = 16;

/// Failed objects a status lists unless asked for another number.
pub const DEFAULT_FAILURES_LISTED: usize = 20;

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

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
/// Where a shard stands.
pub enum ShardState {
    /// Waiting for a worker.
    Pending,
    /// Held by one worker, or two when speculated.
    Leased,
    /// Committed.
    Done,
    /// Out of the run: it failed too often.
    Quarantined,
}

#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
struct ActiveLease {
    attempt: u32,
    worker: String,
    started_ms: u64,
    deadline_ms: u64,
}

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

/// The completion a shard was committed with: which attempt of which worker, and when.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
// Stored as the tuple earlier versions wrote, so a coordinator resumes their state files.
#[serde(from = "StoredCommit", into = "StoredCommit")]
struct Commit {
    attempt: u32,
    worker: String,
    completion: Completion,
    at_ms: u64,
}

/// [`Commit`]'s layout in the job state: `[attempt, worker, completion, at_ms]`.
type StoredCommit = (u32, String, Completion, u64);

impl From<StoredCommit> for Commit {
    fn from((attempt, worker, completion, at_ms): StoredCommit) -> Self {
        Commit {
            attempt,
            worker,
            completion,
            at_ms,
        }
    }
}

impl From<Commit> for StoredCommit {
    fn from(c: Commit) -> Self {
        (c.attempt, c.worker, c.completion, c.at_ms)
    }
}

#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
struct ShardRecord {
    state: ShardState,
    /// Attempts handed out so far; the next lease gets `attempts + 1`, so attempt numbers are
    /// never reused.
    attempts: u32,
    /// Attempts that failed or expired: these, not releases, lead to quarantine.
    failed: u32,
    active: Vec<ActiveLease>,
    completion: Option<Commit>,
    errors: Vec<String>,
    /// Workers that gave the shard back with a fault of their own: such faults do not count
    /// against the shard, unless `max_attempts` different workers all had one on it.
    #[serde(default)]
    fault_workers: Vec<String>,
}

/// A registered worker as the status shows it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct WorkerInfo {
    /// The id the coordinator gave it (its name, cleaned, and a number).
    pub id: String,
    /// The name it registered with, cut to [`MAX_NAME_BYTES`].
    pub name: String,
    /// Labelling threads it announced.
    pub threads: u32,
    /// When it registered.
    pub registered_ms: u64,
    /// Its last call.
    pub last_seen_ms: u64,
    /// Shards it committed.
    pub shards_done: u32,
    /// Its own faults in a row (I/O, full disk, output, a panic); a commit resets them.
    #[serde(default)]
    pub faults: u32,
    /// The last fault's reason (empty when none).
    #[serde(default)]
    pub last_fault: String,
    /// No lease is handed to it before this time: it kept failing.
    #[serde(default)]
    pub fenced_until_ms: u64,
}

#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
struct JobRecord {
    spec: JobSpec,
    catalog_digest: String,
    created_ms: u64,
}

/// A shard handed to a worker.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Lease {
    /// The shard.
    pub shard: u32,
    /// Its attempt number (never reused): only this attempt may complete it.
    pub attempt: u32,
    /// When it expires without a renewal.
    pub deadline_ms: u64,
    /// The shard's objects.
    pub objects: Vec<CatalogEntry>,
    /// A second copy of a straggling shard: the first valid completion wins.
    pub duplicate: bool,
}

/// The answer to a worker asking for work.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum LeaseOutcome {
    /// A shard to work on.
    Lease(Lease),
    /// Nothing to hand out now, but shards are still running: ask again later.
    Wait,
    /// Every shard is done or quarantined.
    Finished,
}

/// The run at a glance, as `uop farm status` and the metrics show it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Status {
    /// Shards in the plan.
    pub shards_total: u32,
    /// Shards waiting for a worker.
    pub pending: u32,
    /// Shards being worked on.
    pub leased: u32,
    /// Shards committed.
    pub done: u32,
    /// Shards out of the run.
    pub quarantined: u32,
    /// Objects in the catalog.
    pub objects_total: u64,
    /// Objects of committed shards (failed ones included).
    pub objects_done: u64,
    /// Objects of committed shards that could not be labelled.
    pub objects_failed: u64,
    /// Objects committed per second since this coordinator opened the job (shards a resumed job
    /// brought along are not counted).
    pub objects_per_sec: f64,
    /// Seconds to finish at that rate; `None` until this coordinator has seen a commit.
    pub eta_secs: Option<f64>,
    /// Every shard is done or quarantined.
    pub finished: bool,
    /// Every worker that registered.
    pub workers: Vec<WorkerInfo>,
    /// Quarantined shards and their errors.
    pub quarantine: Vec<(u32, Vec<String>)>,
}

/// The job's state machine: shards, leases, workers, all kept in the store before a call is
/// answered.
pub struct Coordinator {
    store: Store,
    spec: JobSpec,
    catalog: Catalog,
    plan: ShardPlan,
    shards: Vec<ShardRecord>,
    workers: BTreeMap<String, WorkerInfo>,
    /// When this coordinator opened the job: the start of the window its rate is measured over.
    opened_ms: u64,
    /// How long each shard committed since then took, lease to commit: what a straggler is
    /// measured against.
    shard_ms: Vec<u64>,
    /// When workers reached this coordinator (any call of a registered worker) over the last
    /// two lease times, oldest first: whether the coordinator itself was reachable while a
    /// lease ran out (see [`Coordinator::expire`]).
    heard_ms: VecDeque<u64>,
}

/// Most worker calls remembered in [`Coordinator`]'s `heard_ms` (a bound on its memory).
const MAX_HEARD: usize = 1 << 16;

/// Added to the fresh deadline a restarted coordinator gives live leases: longer than a
/// worker's longest backoff between retries (10 s), so a worker that lost its lease during the
/// downtime reaches the coordinator to release it before it expires.
pub const RESTART_GRACE_MS: u64 = 15_000;

/// A shard is duplicated onto an idle worker only once its lease is this many times older than
/// the median shard time: earlier, the duplicate would mostly burn a core on work that is about
/// to arrive.
pub const SPECULATE_AFTER_MEDIAN: f64 = 1.5;

impl Coordinator {
    /// Opens the job state at `state`, creating the job if the store is new. A store that holds
    /// another job (other catalog, parameters, seed or shard size) is refused rather than mixed.
    pub fn open(
        state: &Path,
        spec: JobSpec,
        catalog: Catalog,
        now_ms: u64,
    ) -> Result<Coordinator, CoordinatorError> {
        if spec.shard_size == 0 || spec.max_attempts == 0 || spec.lease_ms == 0 {
            return Err(CoordinatorError::InvalidJob(
                "shard size, attempts and lease time must be positive".into(),
            ));
        }
        let store = Store::open(state)?;
        let digest = catalog.digest();
        let plan = ShardPlan::new(&catalog, spec.shard_size);
        let existing: Option<JobRecord> = store.get_meta("job")?;
        let (shards, workers) = match existing {
            Some(job) => {
                let mismatch = |what: &str| CoordinatorError::JobMismatch {
                    path: store.path().to_string(),
                    reason: format!("different {what}"),
                };
                if job.catalog_digest != digest {
                    return Err(mismatch("catalog"));
                }
                if job.spec.params_sha256 != spec.params_sha256 {
                    return Err(mismatch("labelling parameters"));
                }
                if job.spec.seed != spec.seed {
                    return Err(mismatch("seed"));
                }
                if job.spec.shard_size != spec.shard_size {
                    return Err(mismatch("shard size"));
                }
                let mut shards: Vec<ShardRecord> = vec![empty_shard(); plan.shards];
                for (k, rec) in store.all_shards::<ShardRecord>()? {
                    if let Some(slot) = shards.get_mut(k as usize) {
                        *slot = rec;
                    }
                }
                // Workers could not renew while this coordinator was down: every live lease
                // gets a fresh deadline, so the downtime costs no attempt. The grace covers a
                // worker's reconnection backoff (its lapsed lease is then released, not left
                // to expire); a worker that died meanwhile is noticed that much later.
                let mut b = Batch::default();
                for (k, s) in shards.iter_mut().enumerate() {
                    if s.active.is_empty() {
                        continue;
                    }
                    for l in &mut s.active {
                        l.deadline_ms =
                            l.deadline_ms.max(now_ms + spec.lease_ms + RESTART_GRACE_MS);
                    }
                    b.shard(k as u32, &*s);
                }
                store.commit(b)?;
                let workers = store.all_workers::<WorkerInfo>()?.into_iter().collect();
                tracing::info!(
                    shards = plan.shards,
                    created_unix_ms = job.created_ms,
                    "resumed job from {}",
                    store.path()
                );
                (shards, workers)
            }
            None => {
                let shards = vec![empty_shard(); plan.shards];
                let mut b = Batch::default();
                b.meta(
                    "job",
                    &JobRecord {
                        spec: spec.clone(),
                        catalog_digest: digest,
                        created_ms: now_ms,
                    },
                );
                for (k, s) in shards.iter().enumerate() {
                    b.shard(k as u32, s);
                }
                store.commit(b)?;
                (shards, BTreeMap::new())
            }
        };
        Ok(Coordinator {
            store,
            spec,
            catalog,
            plan,
            shards,
            workers,
            opened_ms: now_ms,
            shard_ms: Vec::new(),
            heard_ms: VecDeque::new(),
        })
    }

    /// The job's settings.
    pub fn spec(&self) -> &JobSpec {
        &self.spec
    }

    /// The meshes of the run.
    pub fn catalog(&self) -> &Catalog {
        &self.catalog
    }

    /// How the catalog is cut into shards.
    pub fn plan(&self) -> &ShardPlan {
        &self.plan
    }

    /// Registers a worker (its name cut to [`MAX_NAME_BYTES`]) and returns its new id.
    pub fn register(
        &mut self,
        name: &str,
        threads: u32,
        now_ms: u64,
    ) -> Result<String, CoordinatorError> {
        let id = format!("{}-{}", sanitize(name), self.workers.len() + 1);
        let info = WorkerInfo {
            id: id.clone(),
            name: cap(name, MAX_NAME_BYTES),
            threads,
            registered_ms: now_ms,
            last_seen_ms: now_ms,
            shards_done: 0,
            faults: 0,
            last_fault: String::new(),
            fenced_until_ms: 0,
        };
        let mut b = Batch::default();
        b.worker(&id, &info);
        self.store.commit(b)?;
        self.workers.insert(id.clone(), info);
        self.heard(now_ms);
        Ok(id)
    }

    fn touch(&mut self, worker: &str, now_ms: u64) -> Result<(), CoordinatorError> {
        match self.workers.get_mut(worker) {
            Some(w) => {
                w.last_seen_ms = now_ms;
                self.heard(now_ms);
                Ok(())
            }
            None => Err(CoordinatorError::UnknownWorker(worker.to_string())),
        }
    }

    /// A worker reached the coordinator at `now_ms`.
    fn heard(&mut self, now_ms: u64) {
        let keep_from = now_ms.saturating_sub(2 * self.spec.lease_ms);
        while self
            .heard_ms
            .front()
            .is_some_and(|&t| t < keep_from || self.heard_ms.len() >= MAX_HEARD)
        {
            self.heard_ms.pop_front();
        }
        self.heard_ms.push_back(now_ms);
    }

    /// Drops expired leases; a shard left without one is pending again. Returns touched shards.
    ///
    /// An expiry counts as a failed attempt of the shard only when some worker reached this
    /// coordinator in the second half of the lease's last lease time, by when its holder (which
    /// renews every third of a lease) should have renewed: then the coordinator was reachable
    /// and the holder went silent (killed, cut off, frozen). When no worker at all got through
    /// then, the likelier cause is that this coordinator was cut off from every worker (its own
    /// network, a partition around it): the lease is dropped all the same, but no attempt is
    /// counted against the shard. (A lone worker that dies is then not charged either: with a
    /// single worker there is no telling the two apart.)
    fn expire(&mut self, now_ms: u64) -> Vec<u32> {
        let mut touched = Vec::new();
        let (heard, lease_ms) = (&self.heard_ms, self.spec.lease_ms);
        let reachable_before = |deadline: u64| {
            let from = deadline.saturating_sub(lease_ms / 2);
            heard.iter().rev().any(|&t| t > from && t <= deadline)
        };
        for (k, s) in self.shards.iter_mut().enumerate() {
            if s.state != ShardState::Leased {
                continue;
            }
            let before = s.active.len();
            let mut charged = false;
            s.active.retain(|l| {
                let live = l.deadline_ms > now_ms;
                if !live && reachable_before(l.deadline_ms) {
                    charged = true;
                }
                live
            });
            if s.active.len() != before {
                if s.active.is_empty() {
                    s.state = ShardState::Pending;
                    if charged {
                        s.failed += 1;
                        s.errors
                            .push(format!("lease expired at attempt {}", s.attempts));
                        if s.failed >= self.spec.max_attempts {
                            s.state = ShardState::Quarantined;
                            tracing::warn!(
                                shard = k,
                                "quarantined after {} failed attempts",
                                s.failed
                            );
                        }
                    } else {
                        tracing::warn!(
                            shard = k,
                            "lease expired while no worker reached this coordinator: \
                             not counted as an attempt"
                        );
                    }
                }
                touched.push(k as u32);
            }
        }
        touched
    }

    fn persist(&self, shards: &[u32], worker: Option<&str>) -> Result<(), CoordinatorError> {
        let mut b = Batch::default();
        for &k in shards {
            b.shard(k, &self.shards[k as usize]);
        }
        if let Some(w) = worker.and_then(|w| self.workers.get(w)) {
            b.worker(&w.id, w);
        }
        self.store.commit(b)
    }

    /// Hands `worker` a pending shard, else a duplicate of a straggler (when speculating), else
    /// tells it to wait or that the run is finished; a fenced worker is told to wait.
    pub fn lease(&mut self, worker: &str, now_ms: u64) -> Result<LeaseOutcome, CoordinatorError> {
        self.touch(worker, now_ms)?;
        let mut touched = self.expire(now_ms);
        let deadline_ms = now_ms + self.spec.lease_ms;
        let fenced = self
            .workers
            .get(worker)
            .is_some_and(|w| w.fenced_until_ms > now_ms);
        let pick = self
            .shards
            .iter()
            .position(|s| s.state == ShardState::Pending)
            .map(|k| (k, false))
            .or_else(|| {
                if !self.spec.speculate {
                    return None;
                }
                // The straggler: the single-leased shard whose lease began first, once it is
                // clearly late against the shards seen so far.
                let late_after = self.median_shard_ms()? as f64 * SPECULATE_AFTER_MEDIAN;
                self.shards
                    .iter()
                    .enumerate()
                    .filter(|(_, s)| {
                        s.state == ShardState::Leased
                            && s.active.len() == 1
                            && s.active.iter().all(|l| l.worker != worker)
                            && now_ms.saturating_sub(s.active[0].started_ms) as f64 > late_after
                    })
                    .min_by_key(|(k, s)| (s.active[0].started_ms, *k))
                    .map(|(k, _)| (k, true))
            })
            // A fenced worker kept failing by its own fault: it waits out the fence.
            .filter(|_| !fenced);
        let outcome = match pick {
            Some((k, duplicate)) => {
                let s = &mut self.shards[k];
                s.attempts += 1;
                s.state = ShardState::Leased;
                s.active.push(ActiveLease {
                    attempt: s.attempts,
                    worker: worker.to_string(),
                    started_ms: now_ms,
                    deadline_ms,
                });
                touched.push(k as u32);
                LeaseOutcome::Lease(Lease {
                    shard: k as u32,
                    attempt: s.attempts,
                    deadline_ms,
                    objects: self.plan.objects(&self.catalog, k as u32).to_vec(),
                    duplicate,
                })
            }
            None if self.finished() => LeaseOutcome::Finished,
            None => LeaseOutcome::Wait,
        };
        touched.sort_unstable();
        touched.dedup();
        self.persist(&touched, Some(worker))?;
        Ok(outcome)
    }

    /// The median time from lease to commit of the shards committed since this coordinator
    /// opened the job; `None` before the first.
    fn median_shard_ms(&self) -> Option<u64> {
        let mut v = self.shard_ms.clone();
        v.sort_unstable();
        v.get(v.len() / 2).copied()
    }

    /// Whether `attempt` of `worker` still holds a current lease on `shard`: checked before
    /// the (slow) look at the stored object, and again when the completion is recorded.
    pub fn check_current(
        &self,
        worker: &str,
        shard: u32,
        attempt: u32,
        now_ms: u64,
    ) -> Result<(), CoordinatorError> {
        let s = self
            .shards
            .get(shard as usize)
            .ok_or(CoordinatorError::UnknownShard(shard))?;
        if !self.workers.contains_key(worker) {
            return Err(CoordinatorError::UnknownWorker(worker.to_string()));
        }
        let live = s
            .active
            .iter()
            .any(|l| l.attempt == attempt && l.worker == worker && l.deadline_ms > now_ms);
        if live {
            return Ok(());
        }
        Err(CoordinatorError::StaleLease {
            shard,
            attempt,
            reason: match s.state {
                ShardState::Done => StaleReason::Done,
                ShardState::Quarantined => StaleReason::Quarantined,
                ShardState::Pending | ShardState::Leased => StaleReason::Superseded,
            },
        })
    }

    fn active_mut(
        &mut self,
        shard: u32,
        attempt: u32,
        worker: &str,
    ) -> Result<&mut ActiveLease, CoordinatorError> {
        let s = self
            .shards
            .get_mut(shard as usize)
            .ok_or(CoordinatorError::UnknownShard(shard))?;
        let state = s.state;
        s.active
            .iter_mut()
            .find(|l| l.attempt == attempt && l.worker == worker)
            .ok_or(CoordinatorError::StaleLease {
                shard,
                attempt,
                reason: match state {
                    ShardState::Done => StaleReason::Done,
                    ShardState::Quarantined => StaleReason::Quarantined,
                    ShardState::Pending | ShardState::Leased => StaleReason::Superseded,
                },
            })
    }

    /// Extends a current lease; a stale one is refused, and the worker should drop the shard.
    pub fn renew(
        &mut self,
        worker: &str,
        shard: u32,
        attempt: u32,
        now_ms: u64,
    ) -> Result<u64, CoordinatorError> {
        self.touch(worker, now_ms)?;
        let touched = self.expire(now_ms);
        let deadline = now_ms + self.spec.lease_ms;
        let result = self.active_mut(shard, attempt, worker).map(|l| {
            l.deadline_ms = deadline;
            deadline
        });
        let mut all = touched;
        all.push(shard);
        if (shard as usize) < self.shards.len() {
            self.persist(&all, Some(worker))?;
        }
        result
    }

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
        let s = &mut self.shards[shard as usize];
        s.state = ShardState::Done;
        s.active.clear();
        s.completion = Some(Commit {
            attempt,
            worker: worker.to_string(),
            completion,
            at_ms: now_ms,
        });
        if let Some(w) = self.workers.get_mut(worker) {
            w.shards_done += 1;
            w.faults = 0;
        }
        touched.push(shard);
        self.persist(&touched, Some(worker))
    }

    /// A worker gives a shard back unfinished (shutting down): it is pending again at once.
    pub fn release(
        &mut self,
        worker: &str,
        shard: u32,
        attempt: u32,
        now_ms: u64,
    ) -> Result<(), CoordinatorError> {
        self.touch(worker, now_ms)?;
        self.active_mut(shard, attempt, worker)?;
        let s = &mut self.shards[shard as usize];
        s.active
            .retain(|l| !(l.attempt == attempt && l.worker == worker));
        // A release is not the shard's fault: it does not count towards quarantine.
        if s.active.is_empty() {
            s.state = ShardState::Pending;
        }
        self.persist(&[shard], Some(worker))
    }

    /// A worker gives a shard back because of a fault of its own (I/O, full disk, output or
    /// object-store errors, a labeller panic, a mesh its `--mesh-root` lacks): the shard is
    /// pending again and no attempt is counted against it, unless `max_attempts` different
    /// workers have each had a fault on it. The worker's faults in a row are counted; from
    /// [`FENCE_AFTER`] on it is fenced (no lease) for the lease time, doubling with every further
    /// fault up to ten minutes. The reason shows in the status, cut to [`MAX_REASON_BYTES`].
    pub fn worker_fault(
        &mut self,
        worker: &str,
        shard: u32,
        attempt: u32,
        reason: &str,
        now_ms: u64,
    ) -> Result<(), CoordinatorError> {
        self.fault(worker, shard, attempt, reason, true, now_ms)
    }

    /// A completion whose shard is not in the job's output (the worker published into an
    /// output that is not this coordinator's): a fault of the worker alone. Like
    /// [`worker_fault`](Self::worker_fault) the lease goes back at once, no attempt is counted
    /// and the worker's faults in a row grow (and fence it), but the shard is not marked as
    /// having had a fault on this worker either, so no number of such workers, or of restarts
    /// of one under new ids, can quarantine it.
    pub fn output_fault(
        &mut self,
        worker: &str,
        shard: u32,
        attempt: u32,
        reason: &str,
        now_ms: u64,
    ) -> Result<(), CoordinatorError> {
        self.fault(worker, shard, attempt, reason, false, now_ms)
    }

    fn fault(
        &mut self,
        worker: &str,
        shard: u32,
        attempt: u32,
        reason: &str,
        may_be_the_shards: bool,
        now_ms: u64,
    ) -> Result<(), CoordinatorError> {
        self.touch(worker, now_ms)?;
        self.active_mut(shard, attempt, worker)?;
        let reason = cap(reason, MAX_REASON_BYTES);
        let max = self.spec.max_attempts;
        let s = &mut self.shards[shard as usize];
        s.active
            .retain(|l| !(l.attempt == attempt && l.worker == worker));
        if may_be_the_shards {
            push_error(
                &mut s.errors,
                format!("attempt {attempt} on {worker} (worker fault): {reason}"),
            );
            if !s.fault_workers.iter().any(|w| w == worker) {
                s.fault_workers.push(worker.to_string());
            }
        }
        if s.active.is_empty() {
            s.state = if s.fault_workers.len() as u32 >= max {
                tracing::warn!(
                    shard,
                    "quarantined: {} different workers had a fault on it",
                    s.fault_workers.len()
                );
                ShardState::Quarantined
            } else {
                ShardState::Pending
            };
        }
        if let Some(w) = self.workers.get_mut(worker) {
            w.faults += 1;
            w.last_fault = format!("shard {shard}: {reason}");
            if w.faults >= FENCE_AFTER {
                let doublings = (w.faults - FENCE_AFTER).min(20);
                let fence = self
                    .spec
                    .lease_ms
                    .saturating_mul(1 << doublings)
                    .min(MAX_FENCE_MS);
                w.fenced_until_ms = now_ms + fence;
                tracing::warn!(
                    worker,
                    faults = w.faults,
                    fence_ms = fence,
                    "worker fenced: {reason}"
                );
            }
        }
        self.persist(&[shard], Some(worker))
    }

    /// The catalog entry of `object_id` if it belongs to a shard `worker` holds a live lease on:
    /// meshes are served only to the workers labelling them.
    pub fn leased_object(
        &self,
        worker: &str,
        object_id: &str,
        now_ms: u64,
    ) -> Result<&CatalogEntry, CoordinatorError> {
        let not_leased = || CoordinatorError::NotLeased {
            worker: cap(worker, MAX_NAME_BYTES),
            object: cap(object_id, MAX_NAME_BYTES),
        };
        // Entries are sorted by id (then path); a shard is a run of them.
        let index = self
            .catalog
            .entries
            .binary_search_by(|e| e.object_id.as_str().cmp(object_id))
            .map_err(|_| not_leased())?;
        let shard = index / self.plan.shard_size;
        let live = self.shards.get(shard).is_some_and(|s| {
            s.state == ShardState::Leased
                && s.active
                    .iter()
                    .any(|l| l.worker == worker && l.deadline_ms > now_ms)
        });
        if live {
            Ok(&self.catalog.entries[index])
        } else {
            Err(not_leased())
        }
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
        s.active
            .retain(|l| !(l.attempt == attempt && l.worker == worker));
        s.errors
            .push(format!("attempt {attempt} on {worker}: {error}"));
        s.failed += 1;
        if s.active.is_empty() {
            s.state = if s.failed >= max {
                tracing::warn!(
                    shard,
                    "quarantined after {} failed attempts: {error}",
                    s.failed
                );
                ShardState::Quarantined
            } else {
                ShardState::Pending
            };
        }
        self.persist(&[shard], Some(worker))
    }

    /// Whether every shard is done or quarantined.
    pub fn finished(&self) -> bool {
        self.shards
            .iter()
            .all(|s| matches!(s.state, ShardState::Done | ShardState::Quarantined))
    }

    /// The label audit of every committed shard whose worker reported one, without copying the
    /// completions' failure lists (status asks for it on every poll).
    pub fn audits(&self) -> Vec<(u32, uop_proto::audit::AuditCounts)> {
        self.shards
            .iter()
            .enumerate()
            .filter_map(|(k, s)| {
                let audit = s.completion.as_ref()?.completion.audit?;
                Some((k as u32, audit))
            })
            .collect()
    }

    /// Every committed shard and what its worker reported.
    pub fn completions(&self) -> Vec<(u32, Completion)> {
        self.shards
            .iter()
            .enumerate()
            .filter_map(|(k, s)| {
                s.completion
                    .as_ref()
                    .map(|c| (k as u32, c.completion.clone()))
            })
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
                let c = s.completion.as_ref()?;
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

    /// The failed objects of committed shards, in shard order: the first `limit` of them (all
    /// when `None`), and how many there are of each kind.
    pub fn failures(&self, limit: Option<usize>) -> (Vec<ObjectFailure>, BTreeMap<String, u64>) {
        let mut listed = Vec::new();
        let mut counts: BTreeMap<String, u64> = BTreeMap::new();
        for c in self.shards.iter().filter_map(|s| s.completion.as_ref()) {
            for f in &c.completion.failures {
                let kind = if f.kind.is_empty() { "mesh" } else { &f.kind };
                *counts.entry(kind.to_string()).or_default() += 1;
                if limit.is_none_or(|n| listed.len() < n) {
                    listed.push(f.clone());
                }
            }
        }
        (listed, counts)
    }

    /// The run's counts, rate, workers and quarantine at `now_ms`.
    pub fn status(&self, now_ms: u64) -> Status {
        let count = |st: ShardState| self.shards.iter().filter(|s| s.state == st).count() as u32;
        let mut objects_done = 0u64;
        let mut objects_failed = 0u64;
        // Only what this coordinator saw committed: shards a resumed job brought along were
        // labelled in an earlier window and would inflate the rate (and shrink the ETA).
        let mut done_since_open = 0u64;
        for (k, s) in self.shards.iter().enumerate() {
            if let Some(c) = &s.completion {
                let n = self.plan.objects(&self.catalog, k as u32).len() as u64;
                objects_done += n;
                objects_failed += c.completion.failures.len() as u64;
                if c.at_ms >= self.opened_ms {
                    done_since_open += n;
                }
            }
        }
        let elapsed = (now_ms.saturating_sub(self.opened_ms)) as f64 / 1000.0;
        let rate = if elapsed > 0.0 {
            done_since_open as f64 / elapsed
        } else {
            0.0
        };
        let total = self.catalog.entries.len() as u64;
        let remaining = total.saturating_sub(objects_done);
        Status {
            shards_total: self.shards.len() as u32,
            pending: count(ShardState::Pending),
            leased: count(ShardState::Leased),
            done: count(ShardState::Done),
            quarantined: count(ShardState::Quarantined),
            objects_total: total,
            objects_done,
            objects_failed,
            objects_per_sec: rate,
            eta_secs: (rate > 0.0).then(|| remaining as f64 / rate),
            finished: self.finished(),
            workers: self.workers.values().cloned().collect(),
            quarantine: self
                .shards
                .iter()
                .enumerate()
                .filter(|(_, s)| s.state == ShardState::Quarantined)
                .map(|(k, s)| (k as u32, s.errors.clone()))
                .collect(),
        }
    }
}

fn empty_shard() -> ShardRecord {
    ShardRecord {
        state: ShardState::Pending,
        attempts: 0,
        failed: 0,
        active: Vec::new(),
        completion: None,
        errors: Vec::new(),
        fault_workers: Vec::new(),
    }
}

/// Adds `e` to a shard's errors, keeping the first half of [`MAX_SHARD_ERRORS`] and the latest.
fn push_error(errors: &mut Vec<String>, e: String) {
    if errors.len() >= MAX_SHARD_ERRORS {
        errors.remove(MAX_SHARD_ERRORS / 2);
    }
    errors.push(e);
}

fn sanitize(name: &str) -> String {
    let s: String = name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .take(48)
        .collect();
    if s.is_empty() {
        "worker".into()
    } else {
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn catalog(n: usize) -> Catalog {
        let dir = tempfile::tempdir().unwrap();
        for i in 0..n {
            std::fs::write(dir.path().join(format!("m{i:03}.obj")), "v").unwrap();
        }
        let mut c = Catalog::scan(dir.path()).unwrap();
        c.root = "/meshes".into();
        c
    }

    fn spec() -> JobSpec {
        JobSpec {
            params_json: "{}".into(),
            params_sha256: "p".into(),
            seed: 0,
            shard_size: 4,
            lease_ms: 1000,
            max_attempts: 3,
            speculate: false,
            output: "/out".into(),
            max_mesh_bytes: 0,
            object_timeout_ms: 0,
        }
    }

    fn done() -> Completion {
        Completion {
            location: "x".into(),
            sha256: "s".into(),
            bytes: 1,
            objects: 4,
            views: 0,
            failures: vec![],
            etag: String::new(),
            generator_version: String::new(),
            audit: None,
        }
    }

    #[test]
    fn completions_from_before_the_audit_load_and_audits_round_trip() {
        let old = r#"{"location":"x","sha256":"s","bytes":1,"objects":4,"views":0,"failures":[]}"#;
        let c: Completion = serde_json::from_str(old).unwrap();
        assert_eq!(c, done());
        assert!(!serde_json::to_string(&done()).unwrap().contains("audit"));
        let mut with = done();
        with.audit = Some(uop_proto::audit::AuditCounts {
            planes: 7,
            disagreements: 1,
            slid: 1,
            ..Default::default()
        });
        let back: Completion =
            serde_json::from_str(&serde_json::to_string(&with).unwrap()).unwrap();
        assert_eq!(back, with);
    }

    fn lease(c: &mut Coordinator, w: &str, t: u64) -> Lease {
        match c.lease(w, t).unwrap() {
            LeaseOutcome::Lease(l) => l,
            other => panic!("expected a lease, got {other:?}"),
        }
    }

    #[test]
    fn shards_are_handed_out_once_and_expire() {
        let dir = tempfile::tempdir().unwrap();
        let mut c = Coordinator::open(&dir.path().join("s.redb"), spec(), catalog(10), 0).unwrap();
        assert_eq!(c.plan().shards, 3);
        let a = c.register("a", 2, 0).unwrap();
        let b = c.register("b", 2, 0).unwrap();
        let l0 = lease(&mut c, &a, 0);
        let l1 = lease(&mut c, &b, 0);
        assert_ne!(l0.shard, l1.shard);
        assert_eq!(l0.objects.len(), 4);
        // a renews, b goes silent: b's shard comes back with a new attempt after the deadline.
        c.renew(&a, l0.shard, l0.attempt, 900).unwrap();
        let l3 = lease(&mut c, &a, 1500);
        assert_eq!((l3.shard, l3.attempt), (l1.shard, 2));
        let l2 = lease(&mut c, &a, 1600);
        assert_eq!(l2.shard, 2);
        // b wakes up: its stale attempt is refused, a's is accepted; then b's again refused.
        assert!(matches!(
            c.complete(&b, l1.shard, l1.attempt, done(), 1700),
            Err(CoordinatorError::StaleLease {
                reason: StaleReason::Superseded,
                ..
            })
        ));
        c.complete(&a, l3.shard, l3.attempt, done(), 1700).unwrap();
        let e = c
            .complete(&b, l1.shard, l1.attempt, done(), 1800)
            .unwrap_err();
        assert!(
            matches!(
                e,
                CoordinatorError::StaleLease {
                    reason: StaleReason::Done,
                    ..
                }
            ),
            "{e}"
        );
        assert!(e.to_string().contains("already done"), "{e}");
        c.complete(&a, l0.shard, l0.attempt, done(), 1800).unwrap();
        c.complete(&a, l2.shard, l2.attempt, done(), 1800).unwrap();
        assert_eq!(c.lease(&a, 1900).unwrap(), LeaseOutcome::Finished);
        assert_eq!(c.status(2000).done, 3);
    }

    #[test]
    fn restart_keeps_commits_and_live_leases() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("s.redb");
        let (a, l0, l1) = {
            let mut c = Coordinator::open(&path, spec(), catalog(10), 0).unwrap();
            let a = c.register("a", 1, 0).unwrap();
            let l0 = lease(&mut c, &a, 0);
            c.complete(&a, l0.shard, l0.attempt, done(), 10).unwrap();
            let l1 = lease(&mut c, &a, 20);
            (a, l0, l1)
        };
        let mut c = Coordinator::open(&path, spec(), catalog(10), 30).unwrap();
        let s = c.status(30);
        assert_eq!((s.done, s.objects_done), (1, 4));
        // The shard committed before the restart is not this coordinator's throughput.
        assert_eq!((s.objects_per_sec, s.eta_secs), (0.0, None));
        // The live lease survives: the next lease is a new shard, and the old one renews.
        let l2 = lease(&mut c, &a, 40);
        assert!(l2.shard != l0.shard && l2.shard != l1.shard);
        c.renew(&a, l1.shard, l1.attempt, 50).unwrap();
        // The last shard (2 objects) committed 1 s after the restart: 2 objects/s, and the
        // 4 objects of the still leased shard take 2 s more.
        assert_eq!(c.plan().objects(c.catalog(), l2.shard).len(), 2);
        c.complete(&a, l2.shard, l2.attempt, done(), 1030).unwrap();
        let s = c.status(1030);
        assert_eq!(s.objects_done, 6);
        assert!((s.objects_per_sec - 2.0).abs() < 1e-9, "{s:?}");
        assert!((s.eta_secs.unwrap() - 2.0).abs() < 1e-9, "{s:?}");
        // Another job's store is refused.
        drop(c);
        let other = JobSpec { seed: 7, ..spec() };
        assert!(matches!(
            Coordinator::open(&path, other, catalog(10), 60),
            Err(CoordinatorError::JobMismatch { .. })
        ));
    }

    #[test]
    fn failing_shard_is_quarantined_and_the_run_finishes() {
        let dir = tempfile::tempdir().unwrap();
        let mut c = Coordinator::open(&dir.path().join("s.redb"), spec(), catalog(4), 0).unwrap();
        let a = c.register("a", 1, 0).unwrap();
        for t in 0..3 {
            let l = lease(&mut c, &a, t);
            c.fail(&a, l.shard, l.attempt, "disk full", t).unwrap();
        }
        assert_eq!(c.lease(&a, 10).unwrap(), LeaseOutcome::Finished);
        let s = c.status(10);
        assert_eq!(s.quarantined, 1);
        assert_eq!(s.quarantine[0].1.len(), 3);
    }

    #[test]
    fn release_does_not_count_as_an_attempt_and_speculation_duplicates_stragglers() {
        let dir = tempfile::tempdir().unwrap();
        let spec = JobSpec {
            speculate: true,
            ..spec()
        };
        let mut c = Coordinator::open(&dir.path().join("s.redb"), spec, catalog(8), 0).unwrap();
        let a = c.register("a", 1, 0).unwrap();
        let b = c.register("b", 1, 0).unwrap();
        for _ in 0..5 {
            let l = lease(&mut c, &a, 0);
            c.release(&a, l.shard, l.attempt, 0).unwrap();
        }
        // Shard 0 takes 100 ms: the median. No shard is duplicated before one is known.
        let l0 = lease(&mut c, &a, 0);
        let l1 = lease(&mut c, &b, 0);
        assert_eq!(c.lease(&a, 50).unwrap(), LeaseOutcome::Wait);
        c.complete(&a, l0.shard, l0.attempt, done(), 100).unwrap();
        // b's shard, 150 ms old, is not yet 1.5 × the median; at 160 ms it is.
        assert_eq!(c.lease(&a, 150).unwrap(), LeaseOutcome::Wait);
        let dup = lease(&mut c, &a, 161);
        assert!(dup.duplicate && dup.shard == l1.shard && dup.attempt != l1.attempt);
        assert_eq!(c.lease(&a, 170).unwrap(), LeaseOutcome::Wait);
        c.complete(&a, dup.shard, dup.attempt, done(), 180).unwrap();
        assert!(matches!(
            c.complete(&b, l1.shard, l1.attempt, done(), 190),
            Err(CoordinatorError::StaleLease {
                reason: StaleReason::Done,
                ..
            })
        ));
        assert!(c.finished());
        assert_eq!(c.status(200).quarantined, 0);
    }

    #[test]
    fn a_coordinator_down_for_several_leases_counts_no_attempt() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("s.redb");
        let one_try = JobSpec {
            max_attempts: 1,
            ..spec()
        };
        let (a, l) = {
            let mut c = Coordinator::open(&path, one_try.clone(), catalog(4), 0).unwrap();
            let a = c.register("a", 1, 0).unwrap();
            (a.clone(), lease(&mut c, &a, 0))
        };
        // Down from 0 to 3.5 leases: the live lease gets a fresh deadline, nothing expires.
        let mut c = Coordinator::open(&path, one_try, catalog(4), 3500).unwrap();
        let b = c.register("b", 1, 3500).unwrap();
        assert_eq!(c.lease(&b, 3600).unwrap(), LeaseOutcome::Wait);
        c.check_current(&a, l.shard, l.attempt, 3600).unwrap();
        c.renew(&a, l.shard, l.attempt, 4000).unwrap();
        c.complete(&a, l.shard, l.attempt, done(), 4100).unwrap();
        let s = c.status(4100);
        assert_eq!((s.done, s.quarantined), (1, 0));
        // A committed shard's attempt is no longer current.
        assert!(c.check_current(&a, l.shard, l.attempt, 4200).is_err());
    }

    #[test]
    fn an_expiry_while_no_worker_got_through_counts_no_attempt() {
        let dir = tempfile::tempdir().unwrap();
        let one_try = JobSpec {
            max_attempts: 1,
            ..spec()
        };
        let mut c = Coordinator::open(&dir.path().join("s.redb"), one_try, catalog(8), 0).unwrap();
        let a = c.register("a", 1, 0).unwrap();
        let b = c.register("b", 1, 0).unwrap();
        let la = lease(&mut c, &a, 0);
        let lb = lease(&mut c, &b, 0);
        c.renew(&a, la.shard, la.attempt, 300).unwrap();
        c.renew(&b, lb.shard, lb.attempt, 300).unwrap();
        // The coordinator hears from nobody from 300 to 2500 (two lease times): both leases
        // lapse; the first call after that drops them without counting an attempt.
        let l = lease(&mut c, &a, 2500);
        let s = c.status(2500);
        assert_eq!((s.quarantined, s.leased), (0, 1), "{s:?}");
        assert!(l.shard == la.shard || l.shard == lb.shard);
        for k in [la.shard, lb.shard] {
            assert_eq!(c.shards[k as usize].failed, 0);
        }
        // A worker that goes silent while another keeps renewing is charged: with one
        // attempt allowed, its shard is quarantined.
        let lb2 = lease(&mut c, &b, 2500);
        for t in [2800, 3100, 3400, 3700] {
            c.renew(&a, l.shard, l.attempt, t).unwrap();
        }
        c.renew(&a, l.shard, l.attempt, 4000).unwrap();
        assert_eq!(c.shards[lb2.shard as usize].failed, 1);
        assert_eq!(c.status(4000).quarantined, 1);
    }

    #[test]
    fn committed_records_list_the_objects_written() {
        let dir = tempfile::tempdir().unwrap();
        let mut c = Coordinator::open(&dir.path().join("s.redb"), spec(), catalog(6), 0).unwrap();
        let a = c.register("a", 1, 0).unwrap();
        let l = lease(&mut c, &a, 0);
        let bad = l.objects[1].clone();
        let with_failure = Completion {
            failures: vec![ObjectFailure {
                object_id: bad.object_id.clone(),
                rel_path: bad.rel_path.clone(),
                reason: "no faces".into(),
                kind: "mesh".into(),
            }],
            objects: 3,
            ..done()
        };
        c.complete(&a, l.shard, l.attempt, with_failure, 10)
            .unwrap();
        let committed = c.committed(|k| format!("shard-{k}"));
        assert_eq!(committed.len(), 1);
        let want: Vec<String> = l
            .objects
            .iter()
            .filter(|e| e.object_id != bad.object_id)
            .map(|e| e.object_id.clone())
            .collect();
        assert_eq!(committed[0].object_ids, want);
        assert_eq!(committed[0].file, format!("shard-{}", l.shard));
    }

    #[test]
    fn worker_faults_fence_the_worker_and_spare_the_shard() {
        let dir = tempfile::tempdir().unwrap();
        let mut c = Coordinator::open(&dir.path().join("s.redb"), spec(), catalog(4), 0).unwrap();
        let bad = c.register(&"x".repeat(5 << 20), 1, 0).unwrap();
        let good = c.register("good", 1, 0).unwrap();
        assert!(c
            .status(0)
            .workers
            .iter()
            .all(|w| w.name.len() <= MAX_NAME_BYTES));
        // Far more faults than max_attempts (3): the shard is never quarantined by one worker.
        let mut t = 0;
        for round in 1..=FENCE_AFTER {
            let l = lease(&mut c, &bad, t);
            c.worker_fault(&bad, l.shard, l.attempt, &"disk full ".repeat(1000), t)
                .unwrap();
            let s = c.status(t);
            assert_eq!((s.pending, s.quarantined), (1, 0), "round {round}");
            t += 10;
        }
        let w = c
            .status(t)
            .workers
            .into_iter()
            .find(|w| w.id == bad)
            .unwrap();
        assert_eq!(w.faults, FENCE_AFTER);
        assert!(w.last_fault.contains("disk full") && w.last_fault.len() <= MAX_REASON_BYTES + 16);
        assert!(w.fenced_until_ms > t, "{w:?}");
        // Fenced: no lease for it; the healthy worker gets the shard and its attempt counts 0
        // failures.
        assert_eq!(c.lease(&bad, t).unwrap(), LeaseOutcome::Wait);
        let l = lease(&mut c, &good, t);
        c.complete(&good, l.shard, l.attempt, done(), t + 1)
            .unwrap();
        assert_eq!(c.lease(&bad, t + 2).unwrap(), LeaseOutcome::Finished);
        assert_eq!(c.status(t + 2).quarantined, 0);
    }

    #[test]
    fn a_shard_that_faults_on_max_attempts_different_workers_is_quarantined() {
        let dir = tempfile::tempdir().unwrap();
        let mut c = Coordinator::open(&dir.path().join("s.redb"), spec(), catalog(4), 0).unwrap();
        for (i, name) in ["a", "b", "c"].iter().enumerate() {
            let w = c.register(name, 1, 0).unwrap();
            let l = lease(&mut c, &w, i as u64);
            c.worker_fault(&w, l.shard, l.attempt, "labeller panicked", i as u64)
                .unwrap();
        }
        let s = c.status(10);
        assert_eq!(s.quarantined, 1);
        assert_eq!(s.quarantine[0].1.len(), 3);
        assert!(c.finished());
    }

    #[test]
    fn output_faults_on_any_number_of_workers_never_quarantine_the_shard() {
        let dir = tempfile::tempdir().unwrap();
        let mut c = Coordinator::open(&dir.path().join("s.redb"), spec(), catalog(8), 0).unwrap();
        // Twice max_attempts (3) workers, each (as a restarted container would) under a new id.
        for i in 0..6u64 {
            let w = c.register("unshared", 1, i).unwrap();
            let l = lease(&mut c, &w, i);
            c.output_fault(&w, l.shard, l.attempt, "output: no shard at /out/x", i)
                .unwrap();
            let s = c.status(i);
            assert_eq!((s.pending, s.leased, s.quarantined), (2, 0, 0), "round {i}");
            let me = s.workers.iter().find(|x| x.id == w).unwrap();
            assert_eq!(me.faults, 1);
            assert!(me.last_fault.contains("no shard at /out/x"), "{me:?}");
        }
        let good = c.register("good", 1, 10).unwrap();
        for t in 10..12 {
            let l = lease(&mut c, &good, t);
            // No expiry or failure was counted against the shard, and no worker fault either.
            let rec = &c.shards[l.shard as usize];
            assert_eq!(rec.failed, 0);
            assert!(rec.fault_workers.is_empty() && rec.errors.is_empty());
            c.complete(&good, l.shard, l.attempt, done(), t).unwrap();
        }
        let s = c.status(20);
        assert_eq!((s.done, s.quarantined), (2, 0));
        assert!(s.quarantine.is_empty());
    }

    #[test]
    fn meshes_are_served_only_within_a_live_lease() {
        let dir = tempfile::tempdir().unwrap();
        let mut c = Coordinator::open(&dir.path().join("s.redb"), spec(), catalog(10), 0).unwrap();
        let a = c.register("a", 1, 0).unwrap();
        let b = c.register("b", 1, 0).unwrap();
        let l = lease(&mut c, &a, 0);
        let mine = &l.objects[0].object_id;
        let other = &c.plan().objects(c.catalog(), l.shard + 1)[0]
            .object_id
            .clone();
        assert_eq!(&c.leased_object(&a, mine, 10).unwrap().object_id, mine);
        for (w, o, t) in [
            (&b, mine, 10),
            (&a, other, 10),
            (&a, mine, 5000),
            (&a, &"0".repeat(16), 10),
        ] {
            assert!(
                matches!(
                    c.leased_object(w, o, t),
                    Err(CoordinatorError::NotLeased { .. })
                ),
                "{w} {o} at {t}"
            );
        }
    }

    #[test]
    fn status_lists_the_first_failures_and_counts_all_by_kind() {
        let dir = tempfile::tempdir().unwrap();
        let mut c = Coordinator::open(&dir.path().join("s.redb"), spec(), catalog(8), 0).unwrap();
        let a = c.register("a", 1, 0).unwrap();
        for t in 0..2 {
            let l = lease(&mut c, &a, t);
            let failures = l
                .objects
                .iter()
                .enumerate()
                .map(|(i, o)| ObjectFailure {
                    object_id: o.object_id.clone(),
                    rel_path: o.rel_path.clone(),
                    reason: "bad".into(),
                    kind: if i == 0 { "timeout" } else { "" }.into(),
                })
                .collect();
            let done = Completion { failures, ..done() };
            c.complete(&a, l.shard, l.attempt, done, t).unwrap();
        }
        let (first, counts) = c.failures(Some(3));
        assert_eq!(first.len(), 3);
        assert_eq!(counts.get("timeout"), Some(&2));
        assert_eq!(counts.get("mesh"), Some(&6));
        assert_eq!(c.failures(None).0.len(), 8);
    }
}
