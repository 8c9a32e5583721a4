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
use std::collections::BTreeMap;
use std::path::Path;

/// What every worker needs to label a shard the same way.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct JobSpec {
    /// The labelling parameters as JSON (the labeler's `Params`).
    pub params_json: String,
    pub params_sha256: String,
    pub seed: u64,
    pub shard_size: usize,
    /// How long a lease lasts without renewal.
    pub lease_ms: u64,
    /// Attempts after which a failing shard is quarantined.
    pub max_attempts: u32,
    /// Hand idle workers a duplicate of a straggling shard near the end.
    pub speculate: bool,
    /// Where shards go: a directory or an object-store URL.
    pub output: String,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ShardState {
    Pending,
    Leased,
    Done,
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
}

#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct WorkerInfo {
    pub id: String,
    pub name: String,
    pub threads: u32,
    pub registered_ms: u64,
    pub last_seen_ms: u64,
    pub shards_done: u32,
}

#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
struct JobRecord {
    spec: JobSpec,
    catalog_digest: String,
    created_ms: u64,
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Lease {
    pub shard: u32,
    pub attempt: u32,
    pub deadline_ms: u64,
    pub objects: Vec<CatalogEntry>,
    /// A second copy of a straggling shard: the first valid completion wins.
    pub duplicate: bool,
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub enum LeaseOutcome {
    Lease(Lease),
    /// Nothing to hand out now, but shards are still running: ask again later.
    Wait,
    /// Every shard is done or quarantined.
    Finished,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Status {
    pub shards_total: u32,
    pub pending: u32,
    pub leased: u32,
    pub done: u32,
    pub quarantined: u32,
    pub objects_total: u64,
    pub objects_done: u64,
    pub objects_failed: u64,
    /// Objects committed per second since this coordinator opened the job (shards a resumed job
    /// brought along are not counted).
    pub objects_per_sec: f64,
    /// Seconds to finish at that rate; `None` until this coordinator has seen a commit.
    pub eta_secs: Option<f64>,
    pub finished: bool,
    pub workers: Vec<WorkerInfo>,
    pub quarantine: Vec<(u32, Vec<String>)>,
}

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
}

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
        })
    }

    pub fn spec(&self) -> &JobSpec {
        &self.spec
    }

    pub fn catalog(&self) -> &Catalog {
        &self.catalog
    }

    pub fn plan(&self) -> &ShardPlan {
        &self.plan
    }

    pub fn register(
        &mut self,
        name: &str,
        threads: u32,
        now_ms: u64,
    ) -> Result<String, CoordinatorError> {
        let id = format!("{}-{}", sanitize(name), self.workers.len() + 1);
        let info = WorkerInfo {
            id: id.clone(),
            name: name.to_string(),
            threads,
            registered_ms: now_ms,
            last_seen_ms: now_ms,
            shards_done: 0,
        };
        let mut b = Batch::default();
        b.worker(&id, &info);
        self.store.commit(b)?;
        self.workers.insert(id.clone(), info);
        Ok(id)
    }

    fn touch(&mut self, worker: &str, now_ms: u64) -> Result<(), CoordinatorError> {
        match self.workers.get_mut(worker) {
            Some(w) => {
                w.last_seen_ms = now_ms;
                Ok(())
            }
            None => Err(CoordinatorError::UnknownWorker(worker.to_string())),
        }
    }

    /// Drops expired leases; a shard left without one is pending again. Returns touched shards.
    fn expire(&mut self, now_ms: u64) -> Vec<u32> {
        let mut touched = Vec::new();
        for (k, s) in self.shards.iter_mut().enumerate() {
            if s.state != ShardState::Leased {
                continue;
            }
            let before = s.active.len();
            s.active.retain(|l| l.deadline_ms > now_ms);
            if s.active.len() != before {
                if s.active.is_empty() {
                    s.state = ShardState::Pending;
                    s.failed += 1;
                    s.errors
                        .push(format!("lease expired at attempt {}", s.attempts));
                    if s.failed >= self.spec.max_attempts {
                        s.state = ShardState::Quarantined;
                        tracing::warn!(shard = k, "quarantined after {} failed attempts", s.failed);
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

    pub fn lease(&mut self, worker: &str, now_ms: u64) -> Result<LeaseOutcome, CoordinatorError> {
        self.touch(worker, now_ms)?;
        let mut touched = self.expire(now_ms);
        let deadline_ms = now_ms + self.spec.lease_ms;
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
            });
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

    pub fn finished(&self) -> bool {
        self.shards
            .iter()
            .all(|s| matches!(s.state, ShardState::Done | ShardState::Quarantined))
    }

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
    }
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
}
