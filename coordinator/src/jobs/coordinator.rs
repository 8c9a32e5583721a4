//! The job's state machine: the shards, the workers and what the straggler and expiry rules
//! need, kept in the store before a call is answered; opening (and resuming) it.
//!
//! The calls are spread by concept over the sibling modules (`lease`, `workers`, `commits`,
//! `status`), each an `impl Coordinator` of its own.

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
    pub(super) store: Store,
    pub(super) spec: JobSpec,
    pub(super) catalog: Catalog,
    pub(super) plan: ShardPlan,
    pub(super) shards: Vec<ShardRecord>,
    pub(super) workers: BTreeMap<String, WorkerInfo>,
    /// When this coordinator opened the job: the start of the window its rate is measured over.
    pub(super) opened_ms: u64,
    /// How long each shard committed since then took, lease to commit: what a straggler is
    /// measured against.
    pub(super) shard_ms: Vec<u64>,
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
        let store = Store::open(state)?;
        let digest = catalog.digest();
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
                for (k, rec) in store.all_shards::<ShardRecord>()? {
                    if let Some(slot) = shards.get_mut(k as usize) {
                        *slot = rec;
                    }
                }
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
                    "resumed job from {}",
                    store.path()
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
                for (k, s) in shards.iter().enumerate() {
                    b.shard(k as u32, s);
                }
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
        Ok(Coordinator {
            lease_key,
            registered,
            max_workers: super::workers::MAX_WORKERS,
            store,
            spec,
            catalog,
            plan,
            shards,
            workers,
            opened_ms: now_ms,
            shard_ms: Vec::new(),
            heard_ms: VecDeque::new(),
            alive_ms: now_ms,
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

    /// Whether every shard is done or quarantined.
    pub fn finished(&self) -> bool {
        self.shards.iter().all(ShardRecord::is_settled)
    }

    /// Stores the records of `shards` and of `worker`, in one transaction.
    pub(super) fn persist(
        &self,
        shards: &[u32],
        worker: Option<&str>,
    ) -> Result<(), CoordinatorError> {
        let mut b = Batch::default();
        for &k in shards {
            b.shard(k, &self.shards[k as usize]);
        }
        if let Some(w) = worker.and_then(|w| self.workers.get(w)) {
            b.worker(&w.id, w);
        }
        b.meta(ALIVE_KEY, &self.alive_ms);
        self.store.commit(b)
    }

    /// Notes that the coordinator is alive at `now_ms` (stored with the next change).
    pub(super) fn alive(&mut self, now_ms: u64) {
        self.alive_ms = self.alive_ms.max(now_ms);
    }
}
