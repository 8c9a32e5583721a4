//! Commits: what a worker reports when a shard is written and published (the wire's
//! `CompleteRequest`, with the writer's `ShardSummary` whole), recording it (the first valid
//! completion wins), a shard-level failure, and what the committed shards hold.

use super::coordinator::Coordinator;
use super::shard::{Commit, ShardRecord, ShardState};
use crate::error::CoordinatorError;
use uop_proto::farm::v1::{CompleteRequest, LabelAudit, ShardSummary};

/// An object a worker could not label (unreadable or unusable mesh), with the reason: the
/// message the worker sends, kept as it arrived.
pub use uop_proto::farm::v1::ObjectFailure;

impl Coordinator {
    /// Records a committed shard, as its worker reported it (`req`, already checked against
    /// the stored object). Only a current attempt may complete it; the first valid completion
    /// wins and later ones (a duplicate, a worker that was paused past its lease) are refused.
    /// A completion without a summary (a worker older than `ShardSummary`) is refused.
    pub fn complete(&mut self, req: CompleteRequest, now_ms: u64) -> Result<(), CoordinatorError> {
        let CompleteRequest {
            worker_id: worker,
            shard,
            attempt,
            location,
            failures,
            etag,
            summary,
            // Checked by the service before the stored shard is read.
            lease_secret: _,
        } = req;
        let mut summary = summary.ok_or(CoordinatorError::NoSummary { shard })?;
        let mut failures = failures;
        let ids_planned = self.check_contents(shard, &summary, &mut failures)?;
        // What the plan and the job say already is not stored again (see `Commit::ids_planned`).
        if ids_planned {
            summary.object_ids = Vec::new();
            summary.params_sha256 = String::new();
        }
        self.touch(&worker, now_ms)?;
        let mut touched = self.expire(now_ms);
        let started_ms = match self.active_mut(shard, attempt, &worker) {
            Ok(l) => l.started_ms,
            Err(e) => {
                // What expired is stored even though this completion is refused: otherwise
                // the store would keep leases this coordinator has already dropped (and
                // counted), and a restart would bring them back.
                self.persist(&touched, Some(&worker))?;
                return Err(e);
            }
        };
        if self.shard_ms.len() >= super::coordinator::SHARD_TIMES_KEPT {
            self.shard_ms.pop_front();
        }
        self.shard_ms.push_back(now_ms.saturating_sub(started_ms));
        if let Some(w) = self.workers.get_mut(&worker) {
            w.shards_done += 1;
            w.faults = 0;
        }
        // Every other lease on it (a speculative duplicate) goes with the state.
        self.shards[shard as usize].state = ShardState::Done(Box::new(Commit {
            attempt,
            worker: worker.clone(),
            at_ms: now_ms,
            location,
            etag,
            failures,
            summary,
            stripped: false,
            ids_planned,
        }));
        touched.push(shard);
        self.persist(&touched, Some(&worker))
    }

    /// Holds a completion to the shard's plan, so the manifest and the failure report list only
    /// what the shard was to hold: every planned object exactly once, written (the summary's
    /// ids) or failed, under the job's parameters. A failure's path is the catalog's, whatever
    /// the worker sent. Returns whether the written ids are the planned ones less the failed,
    /// in plan order (see `Commit::ids_planned`).
    fn check_contents(
        &self,
        shard: u32,
        summary: &ShardSummary,
        failures: &mut [ObjectFailure],
    ) -> Result<bool, CoordinatorError> {
        let refuse = |reason: String| Err(CoordinatorError::NotCommitted { shard, reason });
        if shard as usize >= self.shards.len() {
            return Err(CoordinatorError::UnknownShard(shard));
        }
        let planned = self.plan.objects(&self.catalog, shard);
        if summary.params_sha256 != self.spec.params_sha256 {
            return refuse(format!(
                "labelled with parameters {:?}, the job's are {}",
                summary.params_sha256, self.spec.params_sha256
            ));
        }
        if summary.objects != summary.object_ids.len() as u64 {
            return refuse(format!(
                "the summary counts {} objects but lists {}",
                summary.objects,
                summary.object_ids.len()
            ));
        }
        let mut left: std::collections::HashMap<&str, &str> = planned
            .iter()
            .map(|e| (e.object_id.as_str(), e.rel_path.as_str()))
            .collect();
        for id in &summary.object_ids {
            if left.remove(id.as_str()).is_none() {
                return refuse(format!(
                    "object {id:?} is written but not one of the shard's, or written twice"
                ));
            }
        }
        let record = &self.shards[shard as usize];
        for f in failures.iter_mut() {
            // Only the coordinator decides that an object crashed: a worker reports it for the
            // objects its lease said were isolated.
            let isolated = record
                .suspect(&f.object_id)
                .is_some_and(|x| x.isolated.is_some());
            if f.kind() == uop_proto::farm::v1::FailureKind::Crashed && !isolated {
                return refuse(format!(
                    "object {:?} is reported crashed, but this coordinator has not isolated it",
                    f.object_id
                ));
            }
            match left.remove(f.object_id.as_str()) {
                Some(path) => f.rel_path = path.to_string(),
                None => {
                    return refuse(format!(
                        "object {:?} is reported failed but is not one of the shard's, or is \
                         also written or failed twice",
                        f.object_id
                    ))
                }
            }
        }
        if !left.is_empty() {
            return refuse(format!(
                "{} of the shard's {} objects are neither written nor failed",
                left.len(),
                planned.len()
            ));
        }
        let failed: std::collections::HashSet<&str> =
            failures.iter().map(|f| f.object_id.as_str()).collect();
        let planned_less_failed = planned
            .iter()
            .map(|e| e.object_id.as_str())
            .filter(|id| !failed.contains(id));
        Ok(summary
            .object_ids
            .iter()
            .map(String::as_str)
            .eq(planned_less_failed))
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

    /// A shard whose name in the output holds a file that is not the shard (the worker
    /// labelled it, found the name taken and the file there no shard of this one's, and the
    /// service saw that something is stored there): since nothing is ever replaced, no attempt
    /// can publish it until an operator clears the name, so it is quarantined at once rather
    /// than handed to worker after worker. It is no fault of the worker (no fault is counted,
    /// nothing fences it) nor a failed attempt: `error`, which names the file and the way out,
    /// is the shard's last error, what the status and `failures.json` show. A speculative
    /// duplicate still holding a lease keeps the shard: its writer may be the one whose file
    /// is there (an exclusive copy under way), and its own publish decides. A resumed job puts
    /// the shard back in the queue (`reopen_taken`).
    pub fn name_taken(
        &mut self,
        worker: &str,
        shard: u32,
        attempt: u32,
        error: &str,
        now_ms: u64,
    ) -> Result<(), CoordinatorError> {
        self.touch(worker, now_ms)?;
        self.active_mut(shard, attempt, worker)?;
        let s = &mut self.shards[shard as usize];
        let emptied = s.drop_lease(attempt, worker);
        s.push_error(format!(
            "{NAME_TAKEN}attempt {attempt} on {worker}: {error}"
        ));
        if emptied {
            tracing::warn!(shard, "quarantined: {error}");
            s.state = ShardState::Quarantined;
        }
        self.persist(&[shard], Some(worker))
    }

    /// The label audits of the committed shards whose worker reported one, summed, and `page`
    /// of them by shard with their number: without copying the commits' failure lists or
    /// object ids (status asks for it on every poll).
    pub fn audits(
        &self,
        page: super::status::Page,
    ) -> (Option<LabelAudit>, Vec<(u32, LabelAudit)>, u32) {
        let ix = &self.index;
        let listed = page
            .of(ix.audited.iter())
            .filter_map(|&k| Some((k, self.shards[k as usize].commit()?.summary.audit?)))
            .collect();
        (ix.audit_sum, listed, ix.audited.len() as u32)
    }
}

/// How the error of a shard quarantined by [`Coordinator::name_taken`] starts, so that a
/// resumed job knows the shard (the stored record has no field of its own for it).
const NAME_TAKEN: &str = "name taken in the output: ";

/// Puts back in the queue every shard quarantined because its name in the output was taken
/// (its last error is [`Coordinator::name_taken`]'s; nothing is recorded on a quarantined
/// shard after that), and returns them. Called when a job is resumed: the way out an operator
/// was given is to clear the name and resume. A name still taken costs the shard one more
/// labelling and the same quarantine, once per resume.
pub(super) fn reopen_taken(shards: &mut [ShardRecord]) -> Vec<u32> {
    let mut reopened = Vec::new();
    for (k, s) in shards.iter_mut().enumerate() {
        let taken = s.errors.last().is_some_and(|e| e.starts_with(NAME_TAKEN));
        if matches!(s.state, ShardState::Quarantined) && taken {
            s.state = ShardState::Pending;
            reopened.push(k as u32);
        }
    }
    if !reopened.is_empty() {
        tracing::info!(
            ?reopened,
            "shards quarantined because their names in the output were taken are queued again"
        );
    }
    reopened
}
