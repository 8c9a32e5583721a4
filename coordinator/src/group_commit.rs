//! Group commit: the job's changes are made durable many calls at a time, and a call is
//! answered only once every change it saw is durable.
//!
//! One redb transaction per call capped the coordinator at its disk's fsync rate (a few
//! hundred calls per second). Here a call changes the state in memory under the coordinator's
//! lock and queues its batch of writes, numbered, before the lock is let go; one thread commits
//! whatever has queued as one transaction, and a call waits until the number it saw is
//! committed. Since any change a call could have seen was queued before its own number, no
//! answer ever rests on a change that a crash could take back: the guarantee of one transaction
//! per call, at the cost of one fsync per group.
//!
//! A failed commit is final: memory then holds changes the store lacks, so every waiting and
//! later call is refused as UNAVAILABLE and the server stops (a restart resumes from what is
//! stored, which every answer given agreed with).

use crate::store::{Batch, Store};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{mpsc, Arc};
use tokio::sync::watch;

/// How long a group gathers batches after its first (see `commit_loop`).
const GATHER: std::time::Duration = std::time::Duration::from_millis(2);

/// How far the store has got.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Durable {
    /// Every batch numbered up to this one is committed.
    Upto(u64),
    /// A commit failed, with the store's error: nothing more is committed.
    Failed(String),
}

/// The queue of batches to commit and how far commits have got.
#[derive(Debug)]
pub struct GroupCommit {
    /// `None` only while being dropped.
    queue: Option<mpsc::Sender<(u64, Batch)>>,
    /// The number of the latest batch queued.
    last: AtomicU64,
    durable: watch::Receiver<Durable>,
    /// Groups committed and batches in them, for the benchmark's report.
    stats: Arc<GroupStats>,
    thread: Option<std::thread::JoinHandle<()>>,
}

/// How many groups the committer made of how many batches, and how long their commits took.
#[derive(Debug, Default)]
pub struct GroupStats {
    /// Transactions committed.
    pub groups: AtomicU64,
    /// Batches they held.
    pub batches: AtomicU64,
    /// Microseconds spent in the commits, in all and at most in one.
    pub commit_us: AtomicU64,
    /// See [`GroupStats::commit_us`].
    pub commit_us_max: AtomicU64,
    /// Commits that took longer than [`SLOW_COMMIT`]: a call waits for up to two commits (the
    /// one under way when it queued and its own), so these make the latency's tail.
    pub slow_commits: AtomicU64,
}

/// A commit slower than this counts in [`GroupStats::slow_commits`].
pub const SLOW_COMMIT: std::time::Duration = std::time::Duration::from_millis(20);

/// A reading of [`GroupStats`].
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct GroupTally {
    /// Transactions committed.
    pub groups: u64,
    /// Calls' batches they held.
    pub batches: u64,
    /// Microseconds spent committing, in all and at most in one.
    pub commit_us: u64,
    /// See [`GroupTally::commit_us`].
    pub commit_us_max: u64,
    /// Commits slower than [`SLOW_COMMIT`].
    pub slow_commits: u64,
}

impl GroupCommit {
    /// Starts the committing thread over `store`.
    pub fn start(store: Arc<Store>) -> GroupCommit {
        let (queue, batches) = mpsc::channel::<(u64, Batch)>();
        let (tell, durable) = watch::channel(Durable::Upto(0));
        let stats = Arc::new(GroupStats::default());
        let counted = stats.clone();
        let failed_start = tell.clone();
        let thread = std::thread::Builder::new()
            .name("group-commit".into())
            .spawn(move || commit_loop(&store, &batches, &tell, &counted))
            .inspect_err(|e| {
                // Without the thread nothing would ever be durable: every call is told so.
                failed_start.send_replace(Durable::Failed(format!(
                    "the commit thread did not start: {e}"
                )));
            })
            .ok();
        GroupCommit {
            queue: Some(queue),
            last: AtomicU64::new(0),
            durable,
            stats,
            thread,
        }
    }

    /// Queues `batch` (if it writes anything) and returns the number every change seen so far
    /// is durable under. Called with the coordinator's lock held, so numbers follow the order
    /// the changes were made in.
    pub fn enqueue(&self, batch: Option<Batch>) -> u64 {
        let Some(batch) = batch.filter(|b| !b.is_empty()) else {
            return self.last.load(Ordering::SeqCst);
        };
        let seq = self.last.fetch_add(1, Ordering::SeqCst) + 1;
        // A closed queue means the committer stopped after a failure, which `wait` reports.
        if let Some(q) = &self.queue {
            let _ = q.send((seq, batch));
        }
        seq
    }

    /// The store's failure, if a commit failed.
    pub fn failed(&self) -> Option<String> {
        match &*self.durable.borrow() {
            Durable::Failed(e) => Some(e.clone()),
            Durable::Upto(_) => None,
        }
    }

    /// Waits until batch `seq` and every one before it is committed; the store's error if a
    /// commit failed.
    pub async fn wait(&self, seq: u64) -> Result<(), String> {
        let mut rx = self.durable.clone();
        let reached = rx
            .wait_for(|d| match d {
                Durable::Upto(n) => *n >= seq,
                Durable::Failed(_) => true,
            })
            .await;
        match reached.as_deref() {
            Ok(Durable::Upto(_)) => Ok(()),
            Ok(Durable::Failed(e)) => Err(e.clone()),
            Err(_) => Err("the commit thread stopped".into()),
        }
    }

    /// A receiver of the committed number, to notice a failure.
    pub fn watch(&self) -> watch::Receiver<Durable> {
        self.durable.clone()
    }

    /// Groups committed so far, the batches they held and the time their commits took.
    pub fn stats(&self) -> GroupTally {
        let s = &self.stats;
        GroupTally {
            groups: s.groups.load(Ordering::Relaxed),
            batches: s.batches.load(Ordering::Relaxed),
            commit_us: s.commit_us.load(Ordering::Relaxed),
            commit_us_max: s.commit_us_max.load(Ordering::Relaxed),
            slow_commits: s.slow_commits.load(Ordering::Relaxed),
        }
    }
}

impl Drop for GroupCommit {
    /// Commits what is queued and lets the store go, so that the job can be opened again at
    /// once (redb holds its file while open).
    fn drop(&mut self) {
        drop(self.queue.take());
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn commit_loop(
    store: &Store,
    batches: &mpsc::Receiver<(u64, Batch)>,
    tell: &watch::Sender<Durable>,
    stats: &GroupStats,
) {
    while let Ok((mut seq, mut group)) = batches.recv() {
        let mut n = 1;
        // Whatever queued while the previous group was being written goes in this one, and
        // what comes within GATHER of the first: a transaction costs about the same for one
        // batch as for a dozen (its fsync, its copied pages), and every one of its callers is
        // waiting for the disk anyway.
        let until = std::time::Instant::now() + GATHER;
        loop {
            let left = until.saturating_duration_since(std::time::Instant::now());
            match batches.recv_timeout(left) {
                Ok((s, b)) => {
                    seq = s;
                    group.append(b);
                    n += 1;
                }
                Err(_) => break,
            }
        }
        let t = std::time::Instant::now();
        let committed = store.commit(group);
        let took = t.elapsed();
        if let Err(e) = committed {
            tracing::error!("the job state could not be stored: {e}; the coordinator stops");
            tell.send_replace(Durable::Failed(e.to_string()));
            return;
        }
        stats.groups.fetch_add(1, Ordering::Relaxed);
        stats.batches.fetch_add(n, Ordering::Relaxed);
        let us = took.as_micros() as u64;
        stats.commit_us.fetch_add(us, Ordering::Relaxed);
        stats.commit_us_max.fetch_max(us, Ordering::Relaxed);
        if took > SLOW_COMMIT {
            stats.slow_commits.fetch_add(1, Ordering::Relaxed);
        }
        tell.send_replace(Durable::Upto(seq));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn a_wait_returns_once_its_batch_is_stored() {
        let dir = tempfile::tempdir().unwrap();
        let store = Arc::new(Store::open(&dir.path().join("s.redb")).unwrap());
        let log = GroupCommit::start(store.clone());
        assert_eq!(log.enqueue(None), 0, "nothing queued: nothing to wait for");
        let mut seqs = Vec::new();
        for i in 0..50u32 {
            let mut b = Batch::default();
            b.meta(&format!("k{i}"), &i);
            seqs.push(log.enqueue(Some(b)));
        }
        assert_eq!(seqs, (1..=50).collect::<Vec<u64>>());
        log.wait(50).await.unwrap();
        for i in 0..50u32 {
            assert_eq!(store.get_meta::<u32>(&format!("k{i}")).unwrap(), Some(i));
        }
        let t = log.stats();
        assert_eq!(t.batches, 50);
        assert!((1..=50).contains(&t.groups));
        assert!(t.commit_us_max <= t.commit_us && t.slow_commits <= t.groups);
    }
}
