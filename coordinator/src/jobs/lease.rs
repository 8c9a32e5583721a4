//! Leases: handing shards out (speculative duplicates of stragglers included), renewing them,
//! taking them back on release, and expiring them, charging an attempt only when the
//! coordinator was reachable.

use super::coordinator::Coordinator;
use super::shard::{ActiveLease, ShardState};
use crate::catalog::CatalogEntry;
use crate::error::CoordinatorError;
use uop_proto::rpc::{cap, MAX_NAME_BYTES};

/// Most worker calls remembered in [`Coordinator`]'s `heard_ms` (a bound on its memory).
const MAX_HEARD: usize = 1 << 16;

/// A shard is duplicated onto an idle worker only once its lease is this many times older than
/// the median shard time: earlier, the duplicate would mostly burn a core on work that is about
/// to arrive.
pub const SPECULATE_AFTER_MEDIAN: f64 = 1.5;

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
    /// The secret issued with it (see `secrets`): every call about the lease must carry it.
    pub secret: String,
    /// Its objects that crashed the labeller before, by id: with the failure's reason once
    /// isolated (not to be labelled), else `None` (to be labelled alone).
    pub suspects: Vec<(String, Option<String>)>,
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

impl Coordinator {
    /// A worker reached the coordinator at `now_ms`.
    pub(super) fn heard(&mut self, now_ms: u64) {
        self.alive(now_ms);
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
    ///
    /// A lease held for the job's maximum lease lifetime ends too, renewed or not, with its
    /// reason in the shard's errors, and counts as a failed attempt whether or not workers got
    /// through: its holder kept renewing without finishing (a stalled fetch, a labeller stuck
    /// past every budget), which says nothing about the coordinator's reachability.
    pub(super) fn expire(&mut self, now_ms: u64) -> Vec<u32> {
        self.alive(now_ms);
        // Until the earliest deadline (or lifetime) no lease can end: most calls stop here, and
        // the others look at the leased shards alone.
        if now_ms < self.index.next_expiry_ms {
            return Vec::new();
        }
        let mut touched = Vec::new();
        let (heard, lease_ms) = (&self.heard_ms, self.spec.lease_ms);
        let max_life = self.spec.max_lease_ms;
        let reachable_before = |deadline: u64| {
            let from = deadline.saturating_sub(lease_ms / 2);
            heard.iter().rev().any(|&t| t > from && t <= deadline)
        };
        let leased: Vec<u32> = self.index.leased.iter().copied().collect();
        for k in leased {
            let Some(s) = self.shards.get_mut(k as usize) else {
                continue;
            };
            let before = s.leases().len();
            let mut charged = false;
            let mut too_old = Vec::new();
            let emptied = s.drop_leases(|l| {
                if max_life > 0 && now_ms.saturating_sub(l.started_ms) >= max_life {
                    too_old.push(format!(
                        "attempt {} on {} held the lease for its maximum lifetime of {} s \
                         without completing it",
                        l.attempt,
                        l.worker,
                        max_life.div_ceil(1000)
                    ));
                    charged = true;
                    return true;
                }
                let expired = l.deadline_ms <= now_ms;
                if expired && reachable_before(l.deadline_ms) {
                    charged = true;
                }
                expired
            });
            if s.leases().len() == before {
                continue;
            }
            let lived_too_long = !too_old.is_empty();
            for e in too_old {
                tracing::warn!(shard = k, "{e}");
                s.push_error(e);
            }
            if emptied {
                if charged {
                    s.failed += 1;
                    if !lived_too_long {
                        s.errors
                            .push(format!("lease expired at attempt {}", s.attempts));
                    }
                    if s.failed >= self.spec.max_attempts {
                        s.state = ShardState::Quarantined;
                        tracing::warn!(shard = k, "quarantined after {} failed attempts", s.failed);
                    }
                } else {
                    tracing::warn!(
                        shard = k,
                        "lease expired while no worker reached this coordinator: \
                         not counted as an attempt"
                    );
                }
            }
            touched.push(k);
        }
        // The next expiry is found again among the leases left.
        self.reindex(&touched);
        self.index.next_expiry_ms = u64::MAX;
        let still: Vec<u32> = self.index.leased.iter().copied().collect();
        self.reindex(&still);
        touched
    }

    /// Lets time pass with no call: expired leases are dropped (and counted, as in every call)
    /// and stored, so a run whose last shards end by expiry ends even when no worker calls
    /// again.
    ///
    /// Stored even when nothing expired: the heartbeat is what the next coordinator measures
    /// this one's downtime from.
    pub fn tick(&mut self, now_ms: u64) -> Result<(), CoordinatorError> {
        let touched = self.expire(now_ms);
        self.persist(&touched, None)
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
        // A worker that crashed on a shard's suspect leaves it to another, when there is one,
        // so that a second crash is another worker's. (The registry is counted only for such a
        // shard: most leases never meet one.)
        let pick = self
            .index
            .pending
            .iter()
            .map(|&k| k as usize)
            .find(|&k| {
                let s = &self.shards[k];
                !(s.crashed_on(worker) && self.live_workers(now_ms) > 1)
            })
            .map(|k| (k, false))
            .or_else(|| {
                if !self.spec.speculate {
                    return None;
                }
                // The straggler: the single-leased shard whose lease began first, once it is
                // clearly late against the shards seen so far.
                let late_after = self.median_shard_ms()? as f64 * SPECULATE_AFTER_MEDIAN;
                self.index
                    .leased
                    .iter()
                    .map(|&k| k as usize)
                    .filter_map(|k| match self.shards[k].leases() {
                        [only] => Some((k, only)),
                        _ => None,
                    })
                    .filter(|(_, l)| {
                        l.worker != worker
                            && now_ms.saturating_sub(l.started_ms) as f64 > late_after
                    })
                    .min_by_key(|(k, l)| (l.started_ms, *k))
                    .map(|(k, _)| (k, true))
            })
            // A fenced worker kept failing by its own fault: it waits out the fence.
            .filter(|_| !fenced);
        let outcome = match pick {
            Some((k, duplicate)) => {
                let s = &mut self.shards[k];
                s.attempts += 1;
                s.add_lease(ActiveLease {
                    attempt: s.attempts,
                    worker: worker.to_string(),
                    started_ms: now_ms,
                    deadline_ms,
                });
                touched.push(k as u32);
                LeaseOutcome::Lease(Lease {
                    secret: self.lease_key.secret(worker, k as u32, s.attempts),
                    shard: k as u32,
                    attempt: s.attempts,
                    deadline_ms,
                    objects: self.plan.objects(&self.catalog, k as u32),
                    duplicate,
                    suspects: s
                        .suspects
                        .iter()
                        .map(|x| (x.object_id.clone(), x.isolated.clone()))
                        .collect(),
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
        let mut v: Vec<u64> = self.shard_ms.iter().copied().collect();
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
            .leases()
            .iter()
            .any(|l| l.attempt == attempt && l.worker == worker && l.deadline_ms > now_ms);
        if live {
            return Ok(());
        }
        Err(CoordinatorError::StaleLease {
            shard,
            attempt,
            reason: s.stale_reason(),
        })
    }

    /// The lease of `attempt` by `worker` on `shard`, or why there is none.
    pub(super) fn active_mut(
        &mut self,
        shard: u32,
        attempt: u32,
        worker: &str,
    ) -> Result<&mut ActiveLease, CoordinatorError> {
        let s = self
            .shards
            .get_mut(shard as usize)
            .ok_or(CoordinatorError::UnknownShard(shard))?;
        let stale = CoordinatorError::StaleLease {
            shard,
            attempt,
            reason: s.stale_reason(),
        };
        match &mut s.state {
            ShardState::Leased(active) => active
                .iter_mut()
                .find(|l| l.attempt == attempt && l.worker == worker)
                .ok_or(stale),
            _ => Err(stale),
        }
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
        // Asked before `expire` ends it, so the refusal says why rather than "expired".
        let max_life = self.spec.max_lease_ms;
        let too_old = max_life > 0
            && self
                .active_mut(shard, attempt, worker)
                .is_ok_and(|l| now_ms.saturating_sub(l.started_ms) >= max_life);
        let touched = self.expire(now_ms);
        let deadline = now_ms + self.spec.lease_ms;
        let result = if too_old {
            Err(CoordinatorError::StaleLease {
                shard,
                attempt,
                reason: crate::error::StaleReason::LifetimeReached {
                    max_secs: max_life.div_ceil(1000),
                },
            })
        } else {
            self.active_mut(shard, attempt, worker).map(|l| {
                l.deadline_ms = deadline;
                deadline
            })
        };
        let mut all = touched;
        all.push(shard);
        if (shard as usize) < self.shards.len() {
            self.persist(&all, Some(worker))?;
        }
        result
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
        // A release is not the shard's fault: it does not count towards quarantine, and a shard
        // left without a lease is simply pending again.
        self.shards[shard as usize].drop_lease(attempt, worker);
        self.persist(&[shard], Some(worker))
    }

    /// The catalog entry of `object_id` if it belongs to `shard`, on which `worker` holds the
    /// live lease of `attempt`: meshes are served only to the workers labelling them.
    pub fn leased_object(
        &self,
        worker: &str,
        shard: u32,
        attempt: u32,
        object_id: &str,
        now_ms: u64,
    ) -> Result<CatalogEntry, CoordinatorError> {
        let not_leased = || CoordinatorError::NotLeased {
            worker: cap(worker, MAX_NAME_BYTES),
            object: cap(object_id, MAX_NAME_BYTES),
        };
        // Entries are sorted by id (then path); a shard is a run of them.
        let index = self.catalog.find(object_id).ok_or_else(not_leased)?;
        if index / self.plan.shard_size != shard as usize {
            return Err(not_leased());
        }
        let live = self.shards.get(shard as usize).is_some_and(|s| {
            s.leases()
                .iter()
                .any(|l| l.worker == worker && l.attempt == attempt && l.deadline_ms > now_ms)
        });
        if live {
            Ok(self.catalog.entry(index))
        } else {
            Err(not_leased())
        }
    }
}
