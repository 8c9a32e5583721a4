//! What the calls ask of all shards at once, kept up to date shard by shard: which shards are
//! pending, leased and quarantined, the counts a status shows, and the earliest moment a lease
//! can run out. Without it every call scanned every shard (a lease's search for a pending
//! shard, the expiry, `finished`, each second's status): fine for a thousand shards, a
//! millisecond or more per call at a million.
//!
//! Every change to a shard is stored, so the shards a change touched are exactly those handed
//! to `Coordinator::persist`; that is where the index follows them (and `expire`, whose
//! touched shards are looked at before the call goes on). A shard's place in the index is
//! recomputed from its record, never patched, so the index cannot drift from the records.

use super::shard::{ShardRecord, ShardState};
use std::collections::{BTreeMap, BTreeSet};
use uop_proto::farm::v1::LabelAudit;

/// A shard's state, as the index counts it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub(super) enum Class {
    Pending = 0,
    Leased = 1,
    Done = 2,
    Quarantined = 3,
}

impl Class {
    fn of(s: &ShardRecord) -> Class {
        match s.state {
            ShardState::Pending => Class::Pending,
            ShardState::Leased(_) => Class::Leased,
            ShardState::Done(_) => Class::Done,
            ShardState::Quarantined => Class::Quarantined,
        }
    }
}

/// What a committed shard adds to the status's object counts.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
struct Counted {
    objects: u32,
    failed: u32,
    /// Committed since this coordinator opened the job (the rate's window).
    recent: bool,
}

/// The shards by state, the counts, and the next expiry.
#[derive(Debug, Default)]
pub(super) struct Index {
    class: Vec<Class>,
    counted: Vec<Counted>,
    pub(super) pending: BTreeSet<u32>,
    pub(super) leased: BTreeSet<u32>,
    pub(super) quarantined: BTreeSet<u32>,
    pub(super) objects_done: u64,
    pub(super) objects_failed: u64,
    pub(super) objects_recent: u64,
    /// Failed objects of committed shards by kind's name (an unspecified kind counts as a bad
    /// mesh), the committed shards with failures, and with a label audit, and the audits
    /// summed. Added to as a shard is committed: a commit is final (nothing leads a shard out
    /// of `Done`; should anything ever, the index is rebuilt from the records).
    pub(super) failure_kinds: BTreeMap<String, u64>,
    pub(super) failed_shards: BTreeSet<u32>,
    pub(super) audited: BTreeSet<u32>,
    pub(super) audit_sum: Option<LabelAudit>,
    /// A shard left `Done`: the accumulators above are stale and the index must be rebuilt.
    pub(super) stale: bool,
    /// No lease ends (by its deadline or its lifetime) before this: an expiry scan earlier
    /// than it finds nothing. Only ever lowered between scans, so it is never late.
    pub(super) next_expiry_ms: u64,
}

impl Index {
    /// The index of `shards`; `objects(k)` is the number of objects shard `k` holds, `opened_ms`
    /// when this coordinator opened the job and `max_life_ms` the leases' lifetime (0: none).
    pub(super) fn build(
        shards: &[ShardRecord],
        objects: impl Fn(u32) -> u32,
        opened_ms: u64,
        max_life_ms: u64,
    ) -> Index {
        let mut ix = Index {
            class: vec![Class::Pending; shards.len()],
            counted: vec![Counted::default(); shards.len()],
            next_expiry_ms: u64::MAX,
            ..Index::default()
        };
        ix.pending = (0..shards.len() as u32).collect();
        for (k, s) in shards.iter().enumerate() {
            ix.update(k as u32, s, objects(k as u32), opened_ms, max_life_ms);
        }
        ix
    }

    /// Follows shard `k`, whose record is now `s`.
    pub(super) fn update(
        &mut self,
        k: u32,
        s: &ShardRecord,
        objects: u32,
        opened_ms: u64,
        max_life_ms: u64,
    ) {
        let Some(&was) = self.class.get(k as usize) else {
            return;
        };
        let now = Class::of(s);
        if was != now {
            if was == Class::Done {
                self.stale = true;
            }
            if now == Class::Done {
                self.committed(k, s);
            }
            self.set(was, k, false);
            self.set(now, k, true);
            self.class[k as usize] = now;
        }
        let old = self.counted[k as usize];
        let new = match s.commit() {
            Some(c) => Counted {
                objects,
                failed: c.failures.len() as u32,
                recent: c.at_ms >= opened_ms,
            },
            None => Counted::default(),
        };
        if old != new {
            self.objects_done = self.objects_done - old.objects as u64 + new.objects as u64;
            self.objects_failed = self.objects_failed - old.failed as u64 + new.failed as u64;
            let recent = |c: Counted| if c.recent { c.objects as u64 } else { 0 };
            self.objects_recent = self.objects_recent - recent(old) + recent(new);
            self.counted[k as usize] = new;
        }
        for l in s.leases() {
            let mut end = l.deadline_ms;
            if max_life_ms > 0 {
                end = end.min(l.started_ms.saturating_add(max_life_ms));
            }
            self.next_expiry_ms = self.next_expiry_ms.min(end);
        }
    }

    /// Adds what shard `k`, committed just now (or found committed), holds to the accumulators.
    fn committed(&mut self, k: u32, s: &ShardRecord) {
        let Some(c) = s.commit() else { return };
        for f in &c.failures {
            *self
                .failure_kinds
                .entry(f.kind().counted().name().to_string())
                .or_default() += 1;
        }
        if !c.failures.is_empty() {
            self.failed_shards.insert(k);
        }
        if let Some(a) = &c.summary.audit {
            self.audit_sum.get_or_insert_with(Default::default).add(a);
            self.audited.insert(k);
        }
    }

    fn set(&mut self, class: Class, k: u32, member: bool) {
        let set = match class {
            Class::Pending => &mut self.pending,
            Class::Leased => &mut self.leased,
            Class::Quarantined => &mut self.quarantined,
            Class::Done => return,
        };
        if member {
            set.insert(k);
        } else {
            set.remove(&k);
        }
    }

    /// Shards in `class`.
    pub(super) fn count(&self, class: Class) -> u32 {
        let n = match class {
            Class::Pending => self.pending.len(),
            Class::Leased => self.leased.len(),
            Class::Quarantined => self.quarantined.len(),
            Class::Done => {
                self.class.len() - self.pending.len() - self.leased.len() - self.quarantined.len()
            }
        };
        n as u32
    }

    /// Whether every shard is done or quarantined.
    pub(super) fn finished(&self) -> bool {
        self.pending.is_empty() && self.leased.is_empty()
    }
}
