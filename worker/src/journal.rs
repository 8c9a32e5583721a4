//! The worker's scratch slot and its journal: what a worker process that dies mid-shard (an
//! abort, an out-of-memory kill) leaves for the next one to report.
//!
//! Every worker process takes a slot, `<scratch>/slot-N`, by an exclusive lock on its `lock`
//! file, so workers sharing a scratch directory never share files, and a process started after
//! one died takes over the dead one's slot (the lock died with it). In the slot, the journal
//! records the lease being worked on and every object as its labelling begins and ends. A
//! process that ends normally empties it; one that died leaves the lease and the objects begun
//! and not ended, which its successor sends to the coordinator when it registers.
//!
//! Journal lines are written with one `write` each on a file opened for appending: they reach
//! the page cache at once, which outlives the process (a machine that goes down takes the lease
//! with it, and the lease expires as usual). A torn last line is ignored.

use crate::error::WorkerError;
use serde::{Deserialize, Serialize};
use std::fs::{File, OpenOptions, TryLockError};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use uop_proto::farm::v1 as pb;

/// Slots tried in a scratch directory: more workers than this on one scratch directory is a
/// misconfiguration, said as one.
pub const MAX_SLOTS: usize = 256;

const LOCK_FILE: &str = "lock";
const JOURNAL_FILE: &str = "journal";

/// One line of the journal.
#[derive(Debug, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
enum Entry {
    Lease {
        worker_id: String,
        shard: u32,
        attempt: u32,
        /// The lease's secret: the coordinator believes a report only with it.
        secret: String,
    },
    Begin(String),
    End(String),
}

/// This process's slot of the scratch directory: its own directory, held by a lock for as long
/// as the process lives, and its journal.
#[derive(Debug)]
pub struct Slot {
    dir: PathBuf,
    _lock: File,
    journal: Mutex<Option<File>>,
    /// Set only by the tests, to leave the journal as a killed process does.
    keep_journal: bool,
}

impl Slot {
    /// Takes the first free slot under `scratch` (created when missing), and reads what a
    /// process that died in it left: the crash to report, if any. Files an earlier process left
    /// in the slot (a half-written shard) are removed; the journal is kept until
    /// [`clear`](Self::clear), so a report survives this process failing to deliver it.
    pub fn claim(scratch: &Path) -> Result<(Slot, Option<pb::CrashReport>), WorkerError> {
        let scratch_err = |path: &Path, source: std::io::Error| WorkerError::Scratch {
            path: path.display().to_string(),
            source,
        };
        for n in 0..MAX_SLOTS {
            let dir = scratch.join(format!("slot-{n}"));
            std::fs::create_dir_all(&dir).map_err(|e| scratch_err(&dir, e))?;
            let lock_path = dir.join(LOCK_FILE);
            let lock = OpenOptions::new()
                .create(true)
                .truncate(false)
                .write(true)
                .open(&lock_path)
                .map_err(|e| scratch_err(&lock_path, e))?;
            match lock.try_lock() {
                Ok(()) => {}
                Err(TryLockError::WouldBlock) => continue,
                Err(TryLockError::Error(e)) => return Err(scratch_err(&lock_path, e)),
            }
            let report = read_report(&dir.join(JOURNAL_FILE));
            clear_leftovers(&dir).map_err(|e| scratch_err(&dir, e))?;
            return Ok((
                Slot {
                    dir,
                    _lock: lock,
                    journal: Mutex::new(None),
                    keep_journal: false,
                },
                report,
            ));
        }
        Err(WorkerError::ScratchFull {
            path: scratch.display().to_string(),
            slots: MAX_SLOTS,
        })
    }

    /// Where this process writes its shards.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Empties the journal: nothing is being worked on.
    pub fn clear(&self) {
        let mut j = self.lock();
        *j = None;
        if let Err(e) = File::create(self.dir.join(JOURNAL_FILE)) {
            tracing::warn!("cannot empty the journal in {}: {e}", self.dir.display());
        }
    }

    /// Starts the journal of a lease, replacing what was there.
    pub fn begin_lease(&self, worker_id: &str, shard: u32, attempt: u32, secret: &str) {
        let path = self.dir.join(JOURNAL_FILE);
        let opened = File::create(&path)
            .and_then(|_| OpenOptions::new().append(true).open(&path))
            .map_err(|e| tracing::warn!("journal {}: {e}", path.display()))
            .ok();
        *self.lock() = opened;
        self.write(&Entry::Lease {
            worker_id: worker_id.to_string(),
            shard,
            attempt,
            secret: secret.to_string(),
        });
    }

    /// The labelling of `object_id` begins.
    pub fn begin(&self, object_id: &str) {
        self.write(&Entry::Begin(object_id.to_string()));
    }

    /// The labelling of `object_id` ended (labelled or failed).
    pub fn end(&self, object_id: &str) {
        self.write(&Entry::End(object_id.to_string()));
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Option<File>> {
        self.journal.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Appends one line. A journal that cannot be written costs only the crash report it
    /// would have made, so the error is logged and the journal given up until the next lease.
    fn write(&self, e: &Entry) {
        let mut j = self.lock();
        let Some(f) = j.as_mut() else { return };
        let mut line = serde_json::to_vec(e).unwrap_or_default();
        line.push(b'\n');
        if let Err(err) = f.write_all(&line) {
            tracing::warn!(
                "journal in {}: {err}; given up for this lease",
                self.dir.display()
            );
            *j = None;
        }
    }
}

impl Drop for Slot {
    /// A process that ends (returns, or unwinds) was not killed by what it was labelling.
    fn drop(&mut self) {
        if !self.keep_journal {
            self.clear();
        }
    }
}

/// The lease and unfinished objects a dead process's journal names, if it names a lease.
fn read_report(path: &Path) -> Option<pb::CrashReport> {
    let text = std::fs::read(path).ok()?;
    let mut report: Option<pb::CrashReport> = None;
    // Only whole lines: the last may have been cut by the crash.
    for line in text.split(|&b| b == b'\n').filter(|l| !l.is_empty()) {
        let Ok(e) = serde_json::from_slice::<Entry>(line) else {
            continue;
        };
        match (e, report.as_mut()) {
            (
                Entry::Lease {
                    worker_id,
                    shard,
                    attempt,
                    secret,
                },
                _,
            ) => {
                report = Some(pb::CrashReport {
                    worker_id,
                    shard,
                    attempt,
                    object_ids: Vec::new(),
                    lease_secret: secret,
                })
            }
            (Entry::Begin(id), Some(r)) => r.object_ids.push(id),
            (Entry::End(id), Some(r)) => r.object_ids.retain(|o| *o != id),
            _ => {}
        }
    }
    report
}

/// Removes what an earlier process left in its slot, but the lock and the journal.
fn clear_leftovers(dir: &Path) -> std::io::Result<()> {
    for entry in std::fs::read_dir(dir)? {
        let entry = entry?;
        let name = entry.file_name();
        if name == LOCK_FILE || name == JOURNAL_FILE {
            continue;
        }
        let path = entry.path();
        if entry.file_type()?.is_dir() {
            std::fs::remove_dir_all(&path)?;
        } else {
            std::fs::remove_file(&path)?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slots_are_exclusive_and_a_dead_process_leaves_its_unfinished_objects() {
        let scratch = tempfile::tempdir().unwrap();
        let (a, none) = Slot::claim(scratch.path()).unwrap();
        assert!(none.is_none());
        let (b, _) = Slot::claim(scratch.path()).unwrap();
        assert_ne!(a.dir(), b.dir(), "two live processes never share a slot");
        a.begin_lease("w-1", 4, 2, "s3cr3t");
        a.begin("o1");
        a.begin("o2");
        a.end("o1");
        a.begin("o3");
        std::fs::write(a.dir().join("shard-00004.mcap.tmp"), b"half").unwrap();
        // A killed process: the lock goes with it, the journal stays.
        let dir = a.dir().to_path_buf();
        let mut a = a;
        a.keep_journal = true;
        drop(a);
        let (c, report) = Slot::claim(scratch.path()).unwrap();
        assert_eq!(c.dir(), dir, "the successor takes the dead process's slot");
        let r = report.unwrap();
        assert_eq!((r.worker_id.as_str(), r.shard, r.attempt), ("w-1", 4, 2));
        assert_eq!(r.object_ids, ["o2", "o3"]);
        assert_eq!(r.lease_secret, "s3cr3t");
        assert!(
            !dir.join("shard-00004.mcap.tmp").exists(),
            "leftovers removed"
        );
        // A torn last line is ignored; an emptied journal reports nothing.
        std::fs::write(
            dir.join(JOURNAL_FILE),
            b"{\"lease\":{\"worker_id\":\"w\",\"shard\":1,\"attempt\":1,\"secret\":\"s\"}}\n{\"begin\":\"x\"}\n{\"beg",
        )
        .unwrap();
        assert_eq!(
            read_report(&dir.join(JOURNAL_FILE)).unwrap().object_ids,
            ["x"]
        );
        c.clear();
        assert!(read_report(&dir.join(JOURNAL_FILE)).is_none());
        drop(b);
    }

    #[test]
    fn a_process_that_ends_leaves_no_report() {
        let scratch = tempfile::tempdir().unwrap();
        let (a, _) = Slot::claim(scratch.path()).unwrap();
        a.begin_lease("w-1", 0, 1, "s");
        a.begin("o1");
        drop(a);
        let (_, report) = Slot::claim(scratch.path()).unwrap();
        assert!(report.is_none());
    }
}
