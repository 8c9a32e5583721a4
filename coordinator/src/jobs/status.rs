//! The run at a glance: counts of shards and objects, the rate and ETA, the workers, the
//! quarantine, and the failed objects by kind.

use super::commits::ObjectFailure;
use super::coordinator::Coordinator;
use super::index::Class;
use super::workers::WorkerInfo;
use serde::Serialize;
use std::collections::BTreeMap;

/// Failed objects a status lists unless asked for another number.
pub const DEFAULT_FAILURES_LISTED: usize = 20;

/// Workers, quarantined shards and shard audits a status lists unless asked for another
/// number: a status's size must not grow with the fleet or the plan.
pub const DEFAULT_LISTED: usize = 100;

/// Which part of the status's lists (workers, quarantined shards, shard audits) to return:
/// `limit` items of each from `offset` on; the totals are always counted.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Page {
    /// Items skipped at the start of each list.
    pub offset: usize,
    /// Items listed at most, per list.
    pub limit: usize,
}

impl Page {
    /// Every item.
    pub const ALL: Page = Page {
        offset: 0,
        limit: usize::MAX,
    };
    /// No item: the counts alone (what the metrics need).
    pub const NONE: Page = Page {
        offset: 0,
        limit: 0,
    };

    /// The items of the page, taken before anything is made of them (skipped items are not
    /// cloned).
    pub(super) fn of<I: Iterator>(self, items: I) -> impl Iterator<Item = I::Item> {
        items.skip(self.offset).take(self.limit)
    }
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
    /// The page of registered workers asked for, by id.
    pub workers: Vec<WorkerInfo>,
    /// Registered workers, in all.
    pub workers_total: u32,
    /// The page of quarantined shards asked for, with their errors, in shard order.
    pub quarantine: Vec<(u32, Vec<String>)>,
}

impl Coordinator {
    /// The failed objects of committed shards, in shard order: the first `limit` of them (all
    /// when `None`), and how many there are of each kind, by the kind's name (an unspecified
    /// kind counts as a bad mesh).
    pub fn failures(&self, limit: Option<usize>) -> (Vec<ObjectFailure>, BTreeMap<String, u64>) {
        let listed = self
            .index
            .failed_shards
            .iter()
            .filter_map(|&k| self.shards[k as usize].commit())
            .flat_map(|c| c.failures.iter())
            .take(limit.unwrap_or(usize::MAX))
            .cloned()
            .collect();
        (listed, self.index.failure_kinds.clone())
    }

    /// Every quarantined shard with its objects and errors, in shard order.
    pub fn quarantined_shards(&self) -> Vec<crate::commit::QuarantinedShard> {
        self.index
            .quarantined
            .iter()
            .map(|&k| crate::commit::QuarantinedShard {
                shard: k,
                objects: self.plan.objects(&self.catalog, k),
                errors: self.shards[k as usize].errors.clone(),
            })
            .collect()
    }

    /// The run's counts, rate, every worker and the whole quarantine at `now_ms`.
    pub fn status(&self, now_ms: u64) -> Status {
        self.status_page(now_ms, Page::ALL)
    }

    /// The run's counts and rate at `now_ms`, with `page` of its workers and quarantine.
    pub fn status_page(&self, now_ms: u64, page: Page) -> Status {
        // Counted as shards change (see `index`): a status costs the same at any job size.
        let ix = &self.index;
        let (objects_done, objects_failed) = (ix.objects_done, ix.objects_failed);
        let done_since_open = ix.objects_recent;
        let elapsed = (now_ms.saturating_sub(self.opened_ms)) as f64 / 1000.0;
        let rate = if elapsed > 0.0 {
            done_since_open as f64 / elapsed
        } else {
            0.0
        };
        let total = self.catalog.len() as u64;
        let remaining = total.saturating_sub(objects_done);
        Status {
            shards_total: self.shards.len() as u32,
            pending: ix.count(Class::Pending),
            leased: ix.count(Class::Leased),
            done: ix.count(Class::Done),
            quarantined: ix.count(Class::Quarantined),
            objects_total: total,
            objects_done,
            objects_failed,
            objects_per_sec: rate,
            eta_secs: (rate > 0.0).then(|| remaining as f64 / rate),
            finished: self.finished(),
            workers: page.of(self.workers.values()).cloned().collect(),
            workers_total: self.workers.len() as u32,
            quarantine: page
                .of(ix.quarantined.iter())
                .map(|&k| (k, self.shards[k as usize].errors.clone()))
                .collect(),
        }
    }
}
