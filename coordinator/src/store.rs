//! Durable job state in redb: every change is one committed transaction before it is answered.

use crate::error::CoordinatorError;
use redb::{Database, ReadableDatabase, ReadableTable, TableDefinition};
use serde::{de::DeserializeOwned, Serialize};
use std::path::Path;

const META: TableDefinition<&str, &[u8]> = TableDefinition::new("meta");
const SHARDS: TableDefinition<u32, &[u8]> = TableDefinition::new("shards");
const WORKERS: TableDefinition<&str, &[u8]> = TableDefinition::new("workers");

/// redb's page cache. Its default (1 GiB) was the largest part of a coordinator's memory at a
/// million shards, for pages it mostly writes once: the calls read the job from memory, and
/// the store is read whole only when the job is opened and when the run's record is made.
const CACHE_BYTES: usize = 128 << 20;

/// The coordinator's durable state: a redb database of run metadata and worker records, each a
/// JSON value, and shard records in their own layout ([`ShardBytes`]).
pub struct Store {
    db: Database,
    path: String,
    file: std::path::PathBuf,
}

impl std::fmt::Debug for Store {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Store")
            .field("path", &self.path)
            .finish_non_exhaustive()
    }
}

/// A shard record as the store keeps it: bytes of its own layout (the job's is
/// `jobs::shard_binary`'s), so the store need not know it.
pub trait ShardBytes: Sized {
    /// The record's stored bytes.
    fn to_stored(&self) -> Vec<u8>;
    /// The record of stored bytes, or why they are not one.
    fn from_stored(bytes: &[u8]) -> Result<Self, String>;
}

/// One batch of writes, committed atomically by [`Store::commit`].
#[derive(Debug, Default)]
pub struct Batch {
    meta: Vec<(String, Vec<u8>)>,
    shards: Vec<(u32, Vec<u8>)>,
    workers: Vec<(String, Vec<u8>)>,
    workers_removed: Vec<String>,
}

impl Batch {
    /// Whether it writes nothing.
    pub fn is_empty(&self) -> bool {
        self.meta.is_empty()
            && self.shards.is_empty()
            && self.workers.is_empty()
            && self.workers_removed.is_empty()
    }
    /// Adds `later`'s writes after this batch's: where both write a record, `later`'s lands.
    pub fn append(&mut self, later: Batch) {
        self.meta.extend(later.meta);
        self.shards.extend(later.shards);
        // A worker written after its removal is written; one removed after a write is removed.
        for (id, v) in later.workers {
            self.workers_removed.retain(|w| *w != id);
            self.workers.push((id, v));
        }
        for id in later.workers_removed {
            self.workers.retain(|(w, _)| *w != id);
            self.workers_removed.push(id);
        }
    }
    /// Sets the run-metadata record `key`.
    pub fn meta<T: Serialize>(&mut self, key: &str, v: &T) -> &mut Self {
        self.meta
            .push((key.to_string(), serde_json::to_vec(v).unwrap_or_default()));
        self
    }
    /// Sets the record of shard `k`.
    pub fn shard<T: ShardBytes>(&mut self, k: u32, v: &T) -> &mut Self {
        self.shards.push((k, v.to_stored()));
        self
    }
    /// Sets the record of worker `id`.
    pub fn worker<T: Serialize>(&mut self, id: &str, v: &T) -> &mut Self {
        self.workers
            .push((id.to_string(), serde_json::to_vec(v).unwrap_or_default()));
        self
    }
    /// Removes the record of worker `id`.
    pub fn remove_worker(&mut self, id: &str) -> &mut Self {
        self.workers_removed.push(id.to_string());
        self
    }
}

impl Store {
    /// Opens the database at `path`, creating it (and its directory) when missing.
    pub fn open(path: &Path) -> Result<Store, CoordinatorError> {
        let p = path.display().to_string();
        if let Some(parent) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(parent).map_err(|source| CoordinatorError::Io {
                path: parent.display().to_string(),
                source,
            })?;
        }
        let db = Database::builder()
            .set_cache_size(CACHE_BYTES)
            .create(path)
            .map_err(|e| CoordinatorError::store(&p, e))?;
        // Create the tables so reads of a fresh store find them.
        let tx = db
            .begin_write()
            .map_err(|e| CoordinatorError::store(&p, e))?;
        {
            tx.open_table(META)
                .map_err(|e| CoordinatorError::store(&p, e))?;
            tx.open_table(SHARDS)
                .map_err(|e| CoordinatorError::store(&p, e))?;
            tx.open_table(WORKERS)
                .map_err(|e| CoordinatorError::store(&p, e))?;
        }
        tx.commit().map_err(|e| CoordinatorError::store(&p, e))?;
        Ok(Store {
            db,
            path: p,
            file: path.to_path_buf(),
        })
    }

    /// Compacts the file (pages packed, free space at its end given back); returns whether
    /// anything moved. Needs the store to itself.
    pub fn compact(&mut self) -> Result<bool, CoordinatorError> {
        let mut moved = false;
        while self
            .db
            .compact(redb::CompactionMode::Maximum)
            .map_err(|e| CoordinatorError::store(&self.path, e))?
        {
            moved = true;
        }
        Ok(moved)
    }

    /// The database file, as errors name it.
    pub fn path(&self) -> &str {
        &self.path
    }

    /// The database file.
    pub fn file(&self) -> &Path {
        &self.file
    }

    fn err(&self, e: impl std::fmt::Display) -> CoordinatorError {
        CoordinatorError::store(&self.path, e)
    }

    /// Writes every record of `batch` in one transaction: all of it lands, or none.
    pub fn commit(&self, batch: Batch) -> Result<(), CoordinatorError> {
        let tx = self.db.begin_write().map_err(|e| self.err(e))?;
        {
            let mut meta = tx.open_table(META).map_err(|e| self.err(e))?;
            for (k, v) in &batch.meta {
                meta.insert(k.as_str(), v.as_slice())
                    .map_err(|e| self.err(e))?;
            }
            let mut shards = tx.open_table(SHARDS).map_err(|e| self.err(e))?;
            for (k, v) in &batch.shards {
                shards.insert(*k, v.as_slice()).map_err(|e| self.err(e))?;
            }
            let mut workers = tx.open_table(WORKERS).map_err(|e| self.err(e))?;
            for (k, v) in &batch.workers {
                workers
                    .insert(k.as_str(), v.as_slice())
                    .map_err(|e| self.err(e))?;
            }
            for k in &batch.workers_removed {
                workers.remove(k.as_str()).map_err(|e| self.err(e))?;
            }
        }
        tx.commit().map_err(|e| self.err(e))
    }

    /// The run-metadata record `key`, if set.
    pub fn get_meta<T: DeserializeOwned>(&self, key: &str) -> Result<Option<T>, CoordinatorError> {
        let tx = self.db.begin_read().map_err(|e| self.err(e))?;
        let t = tx.open_table(META).map_err(|e| self.err(e))?;
        let value = t.get(key).map_err(|e| self.err(e))?;
        let out = match value {
            Some(v) => serde_json::from_slice(v.value())
                .map(Some)
                .map_err(|e| self.err(format!("corrupt `{key}` record: {e}"))),
            None => Ok(None),
        };
        out
    }

    /// Calls `f` with every shard record in shard order, one decoded at a time (a run's record
    /// reads a million of them without holding them all).
    pub fn each_shard<T: ShardBytes>(
        &self,
        mut f: impl FnMut(u32, T),
    ) -> Result<(), CoordinatorError> {
        let tx = self.db.begin_read().map_err(|e| self.err(e))?;
        let t = tx.open_table(SHARDS).map_err(|e| self.err(e))?;
        for row in t.iter().map_err(|e| self.err(e))? {
            let (k, v) = row.map_err(|e| self.err(e))?;
            let rec = T::from_stored(v.value())
                .map_err(|e| self.err(format!("corrupt shard {} record: {e}", k.value())))?;
            f(k.value(), rec);
        }
        Ok(())
    }

    /// A reader of single shard records, all of one snapshot (the run's record reads the
    /// committed shards back in the manifest's order, which is not the store's).
    pub fn shard_reader(&self) -> Result<ShardReader<'_>, CoordinatorError> {
        let tx = self.db.begin_read().map_err(|e| self.err(e))?;
        let table = tx.open_table(SHARDS).map_err(|e| self.err(e))?;
        Ok(ShardReader { store: self, table })
    }

    /// Every worker record, by worker id.
    pub fn all_workers<T: DeserializeOwned>(&self) -> Result<Vec<(String, T)>, CoordinatorError> {
        let tx = self.db.begin_read().map_err(|e| self.err(e))?;
        let t = tx.open_table(WORKERS).map_err(|e| self.err(e))?;
        let mut out = Vec::new();
        for row in t.iter().map_err(|e| self.err(e))? {
            let (k, v) = row.map_err(|e| self.err(e))?;
            let rec = serde_json::from_slice(v.value())
                .map_err(|e| self.err(format!("corrupt worker record: {e}")))?;
            out.push((k.value().to_string(), rec));
        }
        Ok(out)
    }
}

/// Shard records read one at a time from one snapshot of the store: see
/// [`Store::shard_reader`].
pub struct ShardReader<'a> {
    store: &'a Store,
    table: redb::ReadOnlyTable<u32, &'static [u8]>,
}

impl std::fmt::Debug for ShardReader<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ShardReader")
            .field("store", self.store)
            .finish_non_exhaustive()
    }
}

impl ShardReader<'_> {
    /// Shard `k`'s record, if one is stored.
    pub fn get<T: ShardBytes>(&self, k: u32) -> Result<Option<T>, CoordinatorError> {
        let s = self.store;
        let Some(v) = self.table.get(k).map_err(|e| s.err(e))? else {
            return Ok(None);
        };
        T::from_stored(v.value())
            .map(Some)
            .map_err(|e| s.err(format!("corrupt shard {k} record: {e}")))
    }
}
