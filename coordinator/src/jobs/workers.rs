//! The worker registry: registration, the calls that show a worker alive, and a worker's own
//! faults, which fence it after a few in a row and spare the shard.

use super::coordinator::Coordinator;
use super::shard::ShardState;
use crate::error::CoordinatorError;
use crate::store::Batch;
use serde::{Deserialize, Serialize};
use uop_proto::rpc::{cap, MAX_NAME_BYTES, MAX_REASON_BYTES};

/// A worker's own faults in a row after which it is fenced (given no lease for a while).
pub const FENCE_AFTER: u32 = 3;

/// Longest fence, however often a worker keeps failing.
const MAX_FENCE_MS: u64 = 10 * 60 * 1000;

/// Workers kept registered: past this, a registration evicts the workers silent the longest
/// that hold no lease (each restart of a worker registers a new one, so a long run would
/// otherwise grow the registry, and the state, without end).
pub const MAX_WORKERS: usize = 4096;

/// A worker is evicted only once silent for this many lease times: long past any lease it held.
const EVICT_AFTER_LEASES: u64 = 10;

/// The job state's key for the number of registrations so far: a worker's id carries it, so no
/// id is given out twice even after evictions.
pub(super) const REGISTERED_KEY: &str = "workers_registered";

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
    /// The SHA-256 of the client certificate it registered with (mutual TLS), empty without
    /// one: every call naming this worker must come with that certificate.
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub cert_sha256: String,
}

impl WorkerInfo {
    /// A hash of everything but the last call's time: whether the record changed otherwise.
    pub(super) fn fingerprint(&self) -> u64 {
        use std::hash::{Hash, Hasher};
        let mut h = std::collections::hash_map::DefaultHasher::new();
        (
            &self.id,
            &self.name,
            self.threads,
            self.registered_ms,
            self.shards_done,
            self.faults,
            &self.last_fault,
            self.fenced_until_ms,
            &self.cert_sha256,
        )
            .hash(&mut h);
        h.finish()
    }
}

impl Coordinator {
    /// Registers a worker (its name cut to [`MAX_NAME_BYTES`]) and returns its new id.
    pub fn register(
        &mut self,
        name: &str,
        threads: u32,
        now_ms: u64,
    ) -> Result<String, CoordinatorError> {
        self.register_with_cert(name, threads, None, now_ms)
    }

    /// [`register`](Self::register), bound to the SHA-256 of the client certificate the worker
    /// registered with, when it had one (see [`check_identity`](Self::check_identity)).
    pub fn register_with_cert(
        &mut self,
        name: &str,
        threads: u32,
        cert_sha256: Option<String>,
        now_ms: u64,
    ) -> Result<String, CoordinatorError> {
        self.registered += 1;
        let id = format!("{}-{}", sanitize(name), self.registered);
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
            cert_sha256: cert_sha256.unwrap_or_default(),
        };
        let mut b = Batch::default();
        b.worker(&id, &info);
        b.meta(REGISTERED_KEY, &self.registered);
        let evicted = self.stale_workers(now_ms);
        for w in &evicted {
            b.remove_worker(w);
        }
        self.write(b)?;
        for w in &evicted {
            self.workers.remove(w);
            self.worker_stored.remove(w);
        }
        self.worker_stored
            .insert(id.clone(), (info.last_seen_ms, info.fingerprint()));
        if !evicted.is_empty() {
            tracing::info!(
                evicted = evicted.len(),
                "stale workers evicted from the registry"
            );
        }
        self.workers.insert(id.clone(), info);
        self.heard(now_ms);
        Ok(id)
    }

    /// The workers to evict so that one more fits in [`MAX_WORKERS`]: the longest silent first,
    /// among those silent for [`EVICT_AFTER_LEASES`] lease times and holding no lease. Fewer (or
    /// none) when not enough are that stale: the registry then grows past the bound rather than
    /// forgetting a live worker.
    fn stale_workers(&self, now_ms: u64) -> Vec<String> {
        let max = self.max_workers;
        if self.workers.len() < max {
            return Vec::new();
        }
        let holding: std::collections::HashSet<&str> = self
            .index
            .leased
            .iter()
            .flat_map(|&k| self.shards[k as usize].leases())
            .map(|l| l.worker.as_str())
            .collect();
        let silent_since = now_ms.saturating_sub(EVICT_AFTER_LEASES * self.spec.lease_ms);
        let mut stale: Vec<(&u64, &String)> = self
            .workers
            .iter()
            .filter(|(id, w)| w.last_seen_ms < silent_since && !holding.contains(id.as_str()))
            .map(|(id, w)| (&w.last_seen_ms, id))
            .collect();
        stale.sort_unstable();
        // A tenth at a time, so eviction (a scan of the shards) is rare.
        let n = (self.workers.len() + 1 - max).max(max / 10);
        stale
            .into_iter()
            .take(n)
            .map(|(_, id)| id.clone())
            .collect()
    }

    /// Whether a caller with this client certificate (its SHA-256; `None` without one) may
    /// speak for `worker`: a worker that registered with a certificate is that certificate's.
    /// An unknown worker passes here and is refused by the call itself.
    pub fn check_identity(&self, worker: &str, cert: Option<&str>) -> Result<(), CoordinatorError> {
        match self.workers.get(worker) {
            Some(w) if !w.cert_sha256.is_empty() && cert != Some(w.cert_sha256.as_str()) => {
                Err(CoordinatorError::NotTheWorker {
                    worker: cap(worker, MAX_NAME_BYTES),
                })
            }
            _ => Ok(()),
        }
    }

    /// A call of `worker` at `now_ms`: it is alive, and the coordinator reachable.
    pub(super) fn touch(&mut self, worker: &str, now_ms: u64) -> Result<(), CoordinatorError> {
        match self.workers.get_mut(worker) {
            Some(w) => {
                w.last_seen_ms = now_ms;
                self.heard(now_ms);
                Ok(())
            }
            None => Err(CoordinatorError::UnknownWorker(worker.to_string())),
        }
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
        let emptied = s.drop_lease(attempt, worker);
        if may_be_the_shards {
            s.push_error(format!(
                "attempt {attempt} on {worker} (worker fault): {reason}"
            ));
            if !s.fault_workers.iter().any(|w| w == worker) {
                s.fault_workers.push(worker.to_string());
            }
        }
        if emptied && s.fault_workers.len() as u32 >= max {
            tracing::warn!(
                shard,
                "quarantined: {} different workers had a fault on it",
                s.fault_workers.len()
            );
            s.state = ShardState::Quarantined;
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
}

/// A worker name made fit for an id: ASCII letters, digits, `-` and `_`, at most 48 of them.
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
