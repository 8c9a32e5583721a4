//! The job's state machine: the shards, the workers and what the straggler and expiry rules
//! need, kept in the store before a call is answered; opening (and resuming) it.
//!
//! The calls are spread by concept over the sibling modules (`lease`, `workers`, `commits`,
//! `status`), each an `impl Coordinator` of its own.

use super::index::Index;
use super::secrets::LeaseKey;
use super::shard::ShardRecord;
use super::spec::{JobRecord, JobSpec};
use super::workers::WorkerInfo;
use crate::catalog::Catalog;
use crate::error::CoordinatorError;
use crate::plan::ShardPlan;
use crate::store::{Batch, Store};
use std::collections::{BTreeMap, VecDeque};
use std::path::Path;
use std::sync::Arc;

/// Shard times kept for the straggler rule's median: the latest ones, a bound on memory and on
/// the cost of the median.
pub(super) const SHARD_TIMES_KEPT: usize = 1024;

/// The run-metadata key of the heartbeat: the latest time (on the coordinator's clock) at which
/// the coordinator that wrote it was alive, written by every stored change and by the ticker
/// (every second). The next coordinator measures its predecessor's downtime from it.
pub(super) const ALIVE_KEY: &str = "alive_ms";

/// The deadline a live lease gets from a coordinator that resumes the job at `now_ms`, when the
/// one before was last alive at `last_alive_ms`: its deadline moved on by the downtime, as if
/// the lease's clock had stopped while nobody could renew it, but by at most one lease time.
///
/// Only the downtime: a fixed grace added on every open would keep a crash-looping
/// coordinator (up for less than that grace each time) from ever expiring the lease of a
/// worker that died. Capped: after a downtime longer than the lease the holder has seen its
/// own deadline pass and dropped the shard, so the lease ends soon after (without an attempt
/// counted when no worker got through in its last half lease, see `Coordinator::expire`). Never
/// more than a lease from now, whatever the wall clock did between the two processes; a store
/// from before the heartbeat gets one full lease from now.
pub fn resumed_deadline(
    deadline_ms: u64,
    last_alive_ms: Option<u64>,
    now_ms: u64,
    lease_ms: u64,
) -> u64 {
    let fresh = now_ms.saturating_add(lease_ms);
    match last_alive_ms {
        Some(alive) => {
            let downtime = now_ms.saturating_sub(alive);
            deadline_ms
                .saturating_add(downtime.min(lease_ms))
                .min(fresh)
        }
        None => fresh,
    }
}

/// The job's state machine: shards, leases, workers, all kept in the store before a call is
/// answered.
pub struct Coordinator {
    pub(super) store: Arc<Store>,
    /// When set, changes are gathered here for the caller to commit (see
    /// [`crate::group_commit`]) instead of being committed by each call.
    pub(super) deferred: Option<Batch>,
    /// The shards by state, the counts and the next expiry (see `index`).
    pub(super) index: Index,
    pub(super) spec: JobSpec,
    pub(super) catalog: Catalog,
    pub(super) plan: ShardPlan,
    pub(super) shards: Vec<ShardRecord>,
    pub(super) workers: BTreeMap<String, WorkerInfo>,
    /// Each worker's record as last stored: its last call then, and a fingerprint of the rest
    /// (see `persist`).
    pub(super) worker_stored: std::collections::HashMap<String, (u64, u64)>,
    /// When this coordinator opened the job: the start of the window its rate is measured over.
    pub(super) opened_ms: u64,
    /// How long the latest shards committed since then took, lease to commit (at most
    /// [`SHARD_TIMES_KEPT`]): what a straggler is measured against.
    pub(super) shard_ms: VecDeque<u64>,
    /// When workers reached this coordinator (any call of a registered worker) over the last
    /// two lease times, oldest first: whether the coordinator itself was reachable while a
    /// lease ran out (see `Coordinator::expire`).
    pub(super) heard_ms: VecDeque<u64>,
    /// The key lease secrets are made with (see `secrets`).
    pub(super) lease_key: LeaseKey,
    /// Registrations so far (stored): the number in the next worker's id.
    pub(super) registered: u64,
    /// Workers kept registered ([`super::workers::MAX_WORKERS`]; smaller in tests).
    pub(super) max_workers: usize,
    /// The latest time this coordinator was told (a call or a tick): stored with every change
    /// as the heartbeat ([`ALIVE_KEY`]).
    pub(super) alive_ms: u64,
}

// The whole job state would be megabytes at scale; a debug print says which job and how big.
impl std::fmt::Debug for Coordinator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Coordinator")
            .field("store", &self.store)
            .field("shards", &self.shards.len())
            .field("workers", &self.workers.len())
            .finish_non_exhaustive()
    }
}

impl Coordinator {
    /// Opens the job state at `state`, creating the job if the store is new. A store that holds
    /// another job (other catalog, parameters, seed, shard size, output, mesh size cap or object
    /// time budget) is refused rather than mixed; the lease time, attempts and speculation may
    /// change.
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
        let opening = std::time::Instant::now();
        let store = Store::open(state)?;
        let digest = catalog.digest();
        let digest_s = opening.elapsed().as_secs_f64();
        let plan = ShardPlan::new(&catalog, spec.shard_size);
        let existing: Option<JobRecord> = store.get_meta("job")?;
        let (shards, workers) = match existing {
            Some(job) => {
                let mismatch = |reason: String| CoordinatorError::JobMismatch {
                    path: store.path().to_string(),
                    reason,
                };
                let was = |what: &str, old: &dyn std::fmt::Display, new: &dyn std::fmt::Display| {
                    mismatch(format!("{what}: the stored job has {old}, this one {new}"))
                };
                if job.catalog_digest != digest {
                    return Err(mismatch("different catalog".into()));
                }
                if job.spec.params_sha256 != spec.params_sha256 {
                    return Err(mismatch("different labelling parameters".into()));
                }
                if job.spec.seed != spec.seed {
                    return Err(was("seed", &job.spec.seed, &spec.seed));
                }
                if job.spec.shard_size != spec.shard_size {
                    return Err(was("shard size", &job.spec.shard_size, &spec.shard_size));
                }
                // The manifest lists the shards of this output: resumed into another, it would
                // list shards that are not there.
                if !super::spec::same_output(&job.spec.output, &spec.output) {
                    return Err(was("output", &job.spec.output, &spec.output));
                }
                // Both decide which objects fail, so the committed shards would follow other
                // rules than the rest.
                if job.spec.max_mesh_bytes != spec.max_mesh_bytes {
                    return Err(was(
                        "mesh size cap (bytes, 0: none)",
                        &job.spec.max_mesh_bytes,
                        &spec.max_mesh_bytes,
                    ));
                }
                if job.spec.object_timeout_ms != spec.object_timeout_ms {
                    return Err(was(
                        "object time budget (ms, 0: none)",
                        &job.spec.object_timeout_ms,
                        &spec.object_timeout_ms,
                    ));
                }
                let mut shards: Vec<ShardRecord> = vec![ShardRecord::new(); plan.shards];
                store.each_shard::<ShardRecord>(|k, mut rec| {
                    if let Some(slot) = shards.get_mut(k as usize) {
                        // Stored whole; memory keeps what calls read (see `Commit::strip`).
                        if let super::shard::ShardState::Done(c) = &mut rec.state {
                            c.strip();
                        }
                        *slot = rec;
                    }
                })?;
                let records_s = opening.elapsed().as_secs_f64() - digest_s;
                // Workers could not renew while this coordinator was down: every live lease
                // gets its deadline moved on by the measured downtime (capped at a lease), so
                // the downtime costs no attempt and a worker that died meanwhile is still
                // noticed (see `resumed_deadline`).
                let last_alive: Option<u64> = store.get_meta(ALIVE_KEY)?;
                let mut b = Batch::default();
                for (k, s) in shards.iter_mut().enumerate() {
                    let super::shard::ShardState::Leased(active) = &mut s.state else {
                        continue;
                    };
                    for l in active {
                        l.deadline_ms =
                            resumed_deadline(l.deadline_ms, last_alive, now_ms, spec.lease_ms);
                        // A lease does not start in the future, whatever the wall clock did.
                        l.started_ms = l.started_ms.min(now_ms);
                    }
                    b.shard(k as u32, &*s);
                }
                b.meta(ALIVE_KEY, &now_ms);
                for k in super::commits::reopen_taken(&mut shards) {
                    b.shard(k, &shards[k as usize]);
                }
                store.commit(b)?;
                if let Some(alive) = last_alive {
                    tracing::info!(
                        downtime_ms = now_ms.saturating_sub(alive),
                        "live leases extended by the downtime (at most one lease time)"
                    );
                }
                let workers = store.all_workers::<WorkerInfo>()?.into_iter().collect();
                tracing::info!(
                    shards = plan.shards,
                    created_unix_ms = job.created_ms,
                    catalog_digest_s = digest_s,
                    records_s,
                    "resumed job from {} in {:.2} s",
                    store.path(),
                    opening.elapsed().as_secs_f64()
                );
                (shards, workers)
            }
            None => {
                let shards = vec![ShardRecord::new(); plan.shards];
                let mut b = Batch::default();
                b.meta(
                    "job",
                    &JobRecord {
                        spec: spec.clone(),
                        catalog_digest: digest,
                        created_ms: now_ms,
                    },
                );
                // No record for a shard no worker has seen: a missing one opens as pending
                // (above), so a new job of a million shards writes none of them, and the
                // records written later are not spread over pages filled with pending ones.
                b.meta(ALIVE_KEY, &now_ms);
                store.commit(b)?;
                (shards, BTreeMap::new())
            }
        };
        let lease_key = LeaseKey::load_or_make(&store)?;
        // A state from before the count was kept never evicted: its workers are all there.
        let registered = store
            .get_meta::<u64>(super::workers::REGISTERED_KEY)?
            .unwrap_or(workers.len() as u64);
        let index = Index::build(
            &shards,
            |k| plan.count(&catalog, k) as u32,
            now_ms,
            spec.max_lease_ms,
        );
        Ok(Coordinator {
            lease_key,
            registered,
            max_workers: super::workers::MAX_WORKERS,
            store: Arc::new(store),
            deferred: None,
            index,
            spec,
            catalog,
            plan,
            worker_stored: workers
                .values()
                .map(|w: &WorkerInfo| (w.id.clone(), (w.last_seen_ms, w.fingerprint())))
                .collect(),
            shards,
            workers,
            opened_ms: now_ms,
            shard_ms: VecDeque::new(),
            heard_ms: VecDeque::new(),
            alive_ms: now_ms,
        })
    }

    /// From now on, changes are not committed by the call that makes them but gathered for
    /// [`take_batch`](Self::take_batch), which the caller commits before it answers (group
    /// commit: [`crate::group_commit`]).
    pub fn defer_commits(&mut self) {
        self.deferred.get_or_insert_with(Batch::default);
    }

    /// The changes gathered since the last call, when commits are deferred and there are any.
    pub fn take_batch(&mut self) -> Option<Batch> {
        let b = self.deferred.as_mut().map(std::mem::take)?;
        (!b.is_empty()).then_some(b)
    }

    /// The job's store (shared with the committing thread).
    pub fn store(&self) -> Arc<Store> {
        self.store.clone()
    }

    /// Writes `b`: committed now, or gathered when commits are deferred.
    pub(super) fn write(&mut self, b: Batch) -> Result<(), CoordinatorError> {
        match &mut self.deferred {
            Some(gathered) => {
                gathered.append(b);
                Ok(())
            }
            None => self.store.commit(b),
        }
    }

    /// Brings the index up to date with the records of `shards`, which a change touched.
    pub(super) fn reindex(&mut self, shards: &[u32]) {
        for &k in shards {
            let Some(s) = self.shards.get(k as usize) else {
                continue;
            };
            let n = self.plan.count(&self.catalog, k) as u32;
            self.index
                .update(k, s, n, self.opened_ms, self.spec.max_lease_ms);
        }
        if self.index.stale {
            tracing::warn!("a committed shard changed state: the index is rebuilt");
            self.index = Index::build(
                &self.shards,
                |k| self.plan.count(&self.catalog, k) as u32,
                self.opened_ms,
                self.spec.max_lease_ms,
            );
        }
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

    /// Whether every shard is done or quarantined.
    pub fn finished(&self) -> bool {
        self.index.finished()
    }

    /// Stores the records of `shards` and of `worker`, in one transaction (or gathers them,
    /// when commits are deferred), and brings the index up to date with those shards.
    pub(super) fn persist(
        &mut self,
        shards: &[u32],
        worker: Option<&str>,
    ) -> Result<(), CoordinatorError> {
        self.reindex(shards);
        let mut b = Batch::default();
        for &k in shards {
            let s = &self.shards[k as usize];
            // A commit is final, stored whole once when it was made; what memory keeps of it
            // after that is not the record (see `Commit::strip`).
            if s.commit().is_some_and(|c| c.stripped) {
                continue;
            }
            b.shard(k, s);
        }
        for &k in shards {
            if let super::shard::ShardState::Done(c) = &mut self.shards[k as usize].state {
                c.strip();
            }
        }
        if let Some(w) = worker.and_then(|w| self.workers.get(w)) {
            // Every call moves the worker's last call on; storing the record for that alone
            // would double the writes of a busy farm. It is stored when anything else in it
            // changed, or once the stored time is half a lease behind: a restart then sees
            // every live worker's last call no older than that (what liveness and eviction
            // read).
            let print = w.fingerprint();
            let stale = self.worker_stored.get(&w.id).is_none_or(|&(seen, p)| {
                p != print || w.last_seen_ms.saturating_sub(seen) >= self.spec.lease_ms / 2
            });
            if stale {
                b.worker(&w.id, w);
                self.worker_stored
                    .insert(w.id.clone(), (w.last_seen_ms, print));
            }
        }
        b.meta(ALIVE_KEY, &self.alive_ms);
        self.write(b)
    }

    /// Notes that the coordinator is alive at `now_ms` (stored with the next change).
    pub(super) fn alive(&mut self, now_ms: u64) {
        self.alive_ms = self.alive_ms.max(now_ms);
    }
}
