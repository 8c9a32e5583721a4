//! The run's record, made once the job is finished: the manifest of the committed shards,
//! written entry by entry to a local file as the store gives the commits back, with the
//! totals, sources and failures beside it.
//!
//! Memory keeps only a stripped copy of each commit (see `Commit::strip`), so the manifest's
//! entries are read back from the store, where each commit was stored whole when it was made.
//! At a million shards the entries are about a gigabyte of JSON: held together (as a list of
//! summaries, then as text) they doubled the coordinator's memory at the end of a run; read
//! and written one at a time they cost the file's write buffer.

use super::coordinator::Coordinator;
use super::index::Class;
use super::shard::{Commit, ShardRecord};
use crate::commit::{ManifestFile, RunRecord};
use crate::error::CoordinatorError;
use std::collections::BTreeMap;
use std::io::Write as _;
use std::path::Path;
use uop_proto::farm::v1::{ObjectFailure, ShardSummary};
use uop_proto::manifest::{write_manifest, ManifestTally};

impl Coordinator {
    /// What the finished run leaves beside its shards (see
    /// [`crate::CommitStore::write_record`]), its manifest written to `manifest` (replaced if
    /// there). `file_name` names a shard whose summary lacks its file (a commit stored before
    /// summaries).
    ///
    /// The store is read twice: once in its own order for the totals, the sources and each
    /// shard's file name, then shard by shard in file-name order (the manifest's, which is not
    /// the store's past shard 99,999) for the entries. With commits deferred, the caller waits
    /// until every commit is durable first.
    pub fn run_record(
        &self,
        file_name: impl Fn(u32) -> String,
        manifest: &Path,
    ) -> Result<RunRecord, CoordinatorError> {
        let mut tally = ManifestTally::default();
        let mut sources = BTreeMap::<String, u64>::new();
        let mut order = Vec::with_capacity(self.index.count(Class::Done) as usize);
        self.each_summary(&file_name, |k, s| {
            tally.add(&s);
            for id in &s.object_ids {
                let source = self
                    .catalog
                    .find(id)
                    .map_or("unknown", |i| self.catalog.source(i));
                match sources.get_mut(source) {
                    Some(n) => *n += 1,
                    None => {
                        sources.insert(source.to_string(), 1);
                    }
                }
            }
            order.push((s.file, k));
        })?;
        order.sort_unstable();
        let totals = tally.finish();
        let bytes = self.write_entries(&file_name, &order, &totals, manifest)?;
        drop(order);

        let (failures, mut failures_by_kind) = self.failures(None);
        let quarantined = self.quarantined_shards();
        let lost: u64 = quarantined.iter().map(|q| q.objects.len() as u64).sum();
        if lost > 0 {
            failures_by_kind.insert("quarantined".into(), lost);
        }
        Ok(RunRecord {
            manifest: ManifestFile {
                path: manifest.to_path_buf(),
                bytes,
                totals,
            },
            failures,
            failures_by_kind,
            quarantined,
            sources,
            params_json: self.spec.params_json.clone(),
            seed: self.spec.seed,
        })
    }

    /// Where [`Self::run_record`] writes the manifest by default: beside the job state, on the
    /// volume that holds it (about a kilobyte a shard, for the moment of the record).
    pub fn manifest_path(&self) -> std::path::PathBuf {
        let mut name = self.store.file().as_os_str().to_owned();
        name.push(".manifest.json");
        name.into()
    }

    /// Writes the manifest of the shards in `order` (by file name) to `path`; returns its size.
    fn write_entries(
        &self,
        file_name: &impl Fn(u32) -> String,
        order: &[(String, u32)],
        totals: &uop_proto::manifest::ManifestTotals,
        path: &Path,
    ) -> Result<u64, CoordinatorError> {
        let io = |source| CoordinatorError::Io {
            path: path.display().to_string(),
            source,
        };
        let reader = self.store.shard_reader()?;
        // An entry's error, kept whole to be returned as it is (the writer only says it).
        let failed = std::cell::RefCell::new(None);
        let entry = |k: u32| {
            let rec: Option<ShardRecord> = reader.get(k)?;
            match rec.as_ref().and_then(ShardRecord::commit) {
                Some(c) => Ok(self.summary_of(k, c, file_name)),
                // Read from one snapshot of a store only this coordinator writes: a commit
                // seen on the first pass is there on the second.
                None => Err(CoordinatorError::store(
                    self.store.path(),
                    format!("shard {k} was committed and is not any more"),
                )),
            }
        };
        let entries = order.iter().map(|&(_, k)| {
            entry(k).map_err(|e| {
                let said = e.to_string();
                failed.borrow_mut().get_or_insert(e);
                said
            })
        });
        let file = std::fs::File::create(path).map_err(io)?;
        let mut out = std::io::BufWriter::with_capacity(1 << 20, file);
        let written = write_manifest(&mut out, totals, entries);
        if let Some(e) = failed.into_inner() {
            return Err(e);
        }
        written.map_err(|e| match e {
            uop_proto::manifest::ManifestWriteError::Io(source) => io(source),
            other => CoordinatorError::store(self.store.path(), other),
        })?;
        out.flush().map_err(io)?;
        let file = out.into_inner().map_err(|e| io(e.into_error()))?;
        Ok(file.metadata().map_err(io)?.len())
    }

    /// Calls `f` with every committed shard's summary as the manifest lists it, in the store's
    /// order, one at a time.
    pub(super) fn each_summary(
        &self,
        file_name: &impl Fn(u32) -> String,
        mut f: impl FnMut(u32, ShardSummary),
    ) -> Result<(), CoordinatorError> {
        self.store.each_shard::<ShardRecord>(|k, s| {
            if let Some(c) = s.commit() {
                f(k, self.summary_of(k, c, file_name));
            }
        })
    }

    /// A committed shard's summary as the manifest lists it: its writer's, as checked at
    /// commit.
    ///
    /// A commit stored by a coordinator older than `ShardSummary` has no summary of its own
    /// (its `file` is empty): only for those, the file name comes from `file_name` and the
    /// object ids from the plan less the failures, as that version listed them.
    fn summary_of(&self, k: u32, c: &Commit, file_name: &impl Fn(u32) -> String) -> ShardSummary {
        if c.summary.file.is_empty() {
            ShardSummary {
                file: file_name(k),
                object_ids: self.planned_ids(k, &c.failures),
                shard_index: k as u64,
                params_sha256: self.spec.params_sha256.clone(),
                ..c.summary.clone()
            }
        } else if c.ids_planned {
            ShardSummary {
                object_ids: self.planned_ids(k, &c.failures),
                params_sha256: self.spec.params_sha256.clone(),
                ..c.summary.clone()
            }
        } else {
            c.summary.clone()
        }
    }

    /// Every committed shard's summary, in the store's order (tests: a run's record streams
    /// them instead).
    #[cfg(test)]
    pub(crate) fn summaries(
        &self,
        file_name: impl Fn(u32) -> String,
    ) -> Result<Vec<ShardSummary>, CoordinatorError> {
        let mut out = Vec::new();
        self.each_summary(&file_name, |_, s| out.push(s))?;
        Ok(out)
    }

    /// The ids of `shard`'s planned objects less `failures`, in plan order.
    fn planned_ids(&self, shard: u32, failures: &[ObjectFailure]) -> Vec<String> {
        let failed: std::collections::HashSet<&str> =
            failures.iter().map(|f| f.object_id.as_str()).collect();
        self.plan
            .objects(&self.catalog, shard)
            .into_iter()
            .map(|e| e.object_id)
            .filter(|id| !failed.contains(id.as_str()))
            .collect()
    }
}
