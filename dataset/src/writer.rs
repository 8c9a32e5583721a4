//! Writing one shard: an MCAP file built under a temporary name and renamed into place only
//! once it is complete and on disk, so a shard is never half-visible.

use crate::foxglove;
use crate::record::{check_record, ObjectRecord, ShardMetadata};
use crate::{DatasetError, Result, Topic, OBJECT_TIME_NS, SHARD_FORMAT, SHARD_METADATA_NAME};
use mcap::records::{MessageHeader, Metadata};
use prost::Message;
use serde::Serialize;
use sha2::{Digest, Sha256};
use std::collections::{BTreeMap, HashSet};
use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Read, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use uop_proto::farm::v1::ShardSummary;

/// The conventional file name of shard `index`.
pub fn shard_file_name(index: u64) -> String {
    format!("shard-{index:05}.mcap")
}

/// Where a shard comes from (program, parameters, seed, place in the run): what all its objects
/// share, written into its `uop.shard` metadata beside the counts of [`ShardMetadata`].
#[derive(Debug, Clone, PartialEq, Default, Serialize)]
pub struct ShardProvenance {
    /// The shard's index in the run (`shard-K`).
    pub shard_index: u64,
    /// e.g. "uop-farm 0.1.0".
    pub generator_version: String,
    /// The labelling parameters, as JSON.
    pub params_json: String,
    /// Hash of those parameters.
    pub params_sha256: String,
    /// The labelling seed.
    pub seed: u64,
}

/// Writes one shard. Call [`finish`](Self::finish); a writer dropped before that removes its
/// temporary file and leaves nothing behind.
pub struct ShardWriter {
    final_path: PathBuf,
    tmp_path: PathBuf,
    mcap: Option<mcap::Writer<BufWriter<File>>>,
    meta: ShardMetadata,
    ids: HashSet<String>,
    sequence: u32,
    validate: bool,
}

impl std::fmt::Debug for ShardWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ShardWriter")
            .field("final_path", &self.final_path)
            .field("objects", &self.meta.objects)
            .field("validate", &self.validate)
            .finish_non_exhaustive()
    }
}

static TMP_COUNTER: AtomicU64 = AtomicU64::new(0);

fn unique_suffix() -> String {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos())
        .unwrap_or(0);
    // The name only has to be unique among concurrent writers; it never reaches the file's bytes.
    format!(
        "{}-{}-{nanos:x}",
        std::process::id(),
        TMP_COUNTER.fetch_add(1, Ordering::Relaxed)
    )
}

fn write_options() -> mcap::WriteOptions {
    mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        // Chunks end only where `write` flushes them, at object boundaries: a chunk never spans
        // two objects, so a cut file loses at most the object being written.
        .chunk_size(None)
        // Multi-threaded zstd would spawn threads inside every rayon worker, and its output is
        // not guaranteed to match single-threaded output across machines with different core
        // counts; one thread keeps the bytes a function of the records alone.
        .compression_threads(0)
        .library(concat!("uop-dataset/", env!("CARGO_PKG_VERSION")))
}

impl ShardWriter {
    /// Starts `dir/file_name` (e.g. [`shard_file_name`]); nothing appears under that name until
    /// [`finish`](Self::finish).
    pub fn create(dir: &Path, file_name: &str, meta: ShardProvenance) -> Result<Self> {
        let final_path = dir.join(file_name);
        let tmp_path = dir.join(format!("{file_name}.tmp-{}", unique_suffix()));
        let file = OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&tmp_path)
            .map_err(|e| DatasetError::io(&tmp_path, e))?;
        let mcap_err = |source| DatasetError::Mcap {
            path: tmp_path.clone(),
            source,
        };
        let mut w = write_options()
            .create(BufWriter::with_capacity(1 << 20, file))
            .map_err(mcap_err)?;
        for topic in Topic::ALL {
            let schema = uop_proto::message_schema(topic.schema_name()).ok_or_else(|| {
                DatasetError::InvalidRecord {
                    object_id: String::new(),
                    reason: format!("no schema for {}", topic.schema_name()),
                }
            })?;
            let id = topic.channel_id();
            w.add_schema_with_id(id, topic.schema_name(), "protobuf", &schema)
                .map_err(mcap_err)?;
            w.add_channel_with_id(id, id, topic.name(), "protobuf", &BTreeMap::new())
                .map_err(mcap_err)?;
        }
        // Schemas and channels get a chunk of their own, so no object's chunk depends on them.
        w.flush().map_err(mcap_err)?;
        Ok(ShardWriter {
            final_path,
            tmp_path,
            mcap: Some(w),
            meta: ShardMetadata {
                format: SHARD_FORMAT.into(),
                generator_version: meta.generator_version,
                shard_index: meta.shard_index,
                params_json: meta.params_json,
                params_sha256: meta.params_sha256,
                seed: meta.seed,
                ..Default::default()
            },
            ids: HashSet::new(),
            sequence: 0,
            validate: true,
        })
    }

    /// Turns the label sanity check of [`write`](Self::write) off, for tests that need a shard
    /// `verify` must reject.
    pub fn set_validate(&mut self, on: bool) {
        self.validate = on;
    }

    /// Objects written so far.
    pub fn objects(&self) -> u64 {
        self.meta.objects
    }

    /// Where [`finish`](Self::finish) puts the shard (its final name; nothing is there before).
    pub fn path(&self) -> &Path {
        &self.final_path
    }

    fn put(&mut self, topic: Topic, time: u64, data: &[u8]) -> Result<()> {
        let header = MessageHeader {
            channel_id: topic.channel_id(),
            sequence: self.sequence,
            log_time: time,
            publish_time: time,
        };
        self.sequence = self.sequence.wrapping_add(1);
        let w = self.mcap.as_mut().ok_or_else(|| finished(&self.tmp_path))?;
        w.write_to_known_channel(&header, data)
            .map_err(|source| DatasetError::Mcap {
                path: self.tmp_path.clone(),
                source,
            })
    }

    fn end_chunk(&mut self) -> Result<()> {
        let w = self.mcap.as_mut().ok_or_else(|| finished(&self.tmp_path))?;
        w.flush().map_err(|source| DatasetError::Mcap {
            path: self.tmp_path.clone(),
            source,
        })
    }

    /// Appends one object: the annotation in one chunk; plane arrows, clouds and views in the next.
    pub fn write(&mut self, r: &ObjectRecord) -> Result<()> {
        let id = r.annotation.object_id.clone();
        let invalid = |reason: String| DatasetError::InvalidRecord {
            object_id: id.clone(),
            reason,
        };
        // Structural consistency is checked even without validation: the reader reassembles
        // objects by id and view count.
        if id.is_empty() {
            return Err(invalid("object_id is empty".into()));
        }
        if r.surface.object_id != id || r.views.iter().any(|v| v.object_id != id) {
            return Err(invalid(
                "surface or view object_id differs from the annotation's".into(),
            ));
        }
        if r.views.len() != r.annotation.num_views as usize {
            return Err(invalid(format!(
                "{} views, annotation says num_views = {}",
                r.views.len(),
                r.annotation.num_views
            )));
        }
        if self.ids.contains(&id) {
            return Err(invalid("written twice to this shard".into()));
        }
        if self.validate {
            let problems = check_record(r);
            if !problems.is_empty() {
                return Err(invalid(problems.join("; ")));
            }
        }

        let base = self.meta.objects * OBJECT_TIME_NS;
        let a = &r.annotation;
        // The annotation has a chunk to itself: annotation-only readers then decompress nothing
        // else.
        self.put(Topic::Annotation, base, &a.encode_to_vec())?;
        self.end_chunk()?;

        let t = base + Topic::FoxglovePlanes.time_offset();
        self.put(
            Topic::FoxglovePlanes,
            t,
            &foxglove::plane_arrows(a, t).encode_to_vec(),
        )?;
        self.put(
            Topic::Surface,
            base + Topic::Surface.time_offset(),
            &r.surface.encode_to_vec(),
        )?;
        let t = base + Topic::FoxgloveSurface.time_offset();
        self.put(
            Topic::FoxgloveSurface,
            t,
            &foxglove::surface_cloud(&r.surface, t).encode_to_vec(),
        )?;
        for (i, v) in r.views.iter().enumerate() {
            self.put(
                Topic::View,
                base + Topic::View.time_offset() + i as u64,
                &v.encode_to_vec(),
            )?;
        }
        self.end_chunk()?;

        let m = &mut self.meta;
        m.objects += 1;
        m.views += r.views.len() as u64;
        m.planes += a.planes.len() as u64;
        m.stable_planes += a.planes.iter().filter(|p| p.stable).count() as u64;
        m.surface_points += (r.surface.points.len() / 3) as u64;
        m.object_ids.push(id.clone());
        *m.sources.entry(a.source.clone()).or_insert(0) += 1;
        // The labeler counted the object's audit where it made the labels; here it is only added.
        if let Some(audit) = &r.audit {
            m.audit.get_or_insert_with(Default::default).add(audit);
        }
        self.ids.insert(id);
        Ok(())
    }

    /// Writes the metadata and summary, syncs the file, renames it to its final name and syncs
    /// the directory, so the shard is either absent or whole even across a power cut.
    ///
    /// Returns the shard's [`ShardSummary`]: what the worker reports, the coordinator keeps and
    /// the manifest lists, so no one downstream rebuilds any of it.
    pub fn finish(mut self) -> Result<ShardSummary> {
        let tmp = self.tmp_path.clone();
        let mcap_err = |source| DatasetError::Mcap {
            path: tmp.clone(),
            source,
        };
        let mut w = self.mcap.take().ok_or_else(|| finished(&tmp))?;
        w.write_metadata(&Metadata {
            name: SHARD_METADATA_NAME.into(),
            metadata: self.meta.to_map(),
        })
        .map_err(mcap_err)?;
        w.finish().map_err(mcap_err)?;
        let file = w
            .into_inner()
            .into_inner()
            .map_err(|e| DatasetError::io(&tmp, e.into_error()))?;
        file.sync_all().map_err(|e| DatasetError::io(&tmp, e))?;
        drop(file);

        let (sha256, bytes) = sha256_file(&tmp)?;
        std::fs::rename(&tmp, &self.final_path)
            .map_err(|e| DatasetError::io(&self.final_path, e))?;
        sync_parent(&self.final_path)?;
        let m = std::mem::take(&mut self.meta);
        Ok(ShardSummary {
            file: file_name(&self.final_path),
            sha256,
            bytes,
            objects: m.objects,
            views: m.views,
            object_ids: m.object_ids,
            shard_index: m.shard_index,
            params_sha256: m.params_sha256,
            generator_version: m.generator_version,
            audit: m.audit,
        })
    }
}

/// The last component of `path`, as the manifest names shards.
pub(crate) fn file_name(path: &Path) -> String {
    path.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
}

impl Drop for ShardWriter {
    fn drop(&mut self) {
        if let Some(w) = self.mcap.take() {
            // Unfinished: close the file first (Windows cannot remove an open file), then remove
            // it. Errors are ignored because nothing can be reported from a drop and the name is
            // recognisably temporary.
            drop(w);
            let _ = std::fs::remove_file(&self.tmp_path);
        }
    }
}

fn finished(path: &Path) -> DatasetError {
    DatasetError::Io {
        path: path.to_path_buf(),
        source: std::io::Error::other("shard writer already finished"),
    }
}

/// SHA-256 (hex) and size of a file, read in 1 MiB blocks: how shards are checksummed
/// everywhere (manifest, verification, the coordinator's check of a committed shard).
pub fn sha256_file(path: &Path) -> Result<(String, u64)> {
    let mut f = File::open(path).map_err(|e| DatasetError::io(path, e))?;
    let mut h = Sha256::new();
    let mut buf = vec![0u8; 1 << 20];
    let mut total = 0u64;
    loop {
        let n = f.read(&mut buf).map_err(|e| DatasetError::io(path, e))?;
        if n == 0 {
            break;
        }
        h.update(&buf[..n]);
        total += n as u64;
    }
    Ok((hex::encode(h.finalize()), total))
}

/// Fsyncs the directory holding `path`, making a rename in it durable.
pub(crate) fn sync_parent(path: &Path) -> Result<()> {
    #[cfg(unix)]
    {
        let dir = match path.parent() {
            Some(p) if !p.as_os_str().is_empty() => p,
            _ => Path::new("."),
        };
        File::open(dir)
            .and_then(|d| d.sync_all())
            .map_err(|e| DatasetError::io(dir, e))?;
    }
    #[cfg(not(unix))]
    let _ = path;
    Ok(())
}

/// Writes `bytes` to `path` atomically (temporary file, fsync, rename, directory fsync).
pub(crate) fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "file".into());
    let tmp = path.with_file_name(format!("{name}.tmp-{}", unique_suffix()));
    let result = (|| {
        let mut f = OpenOptions::new().write(true).create_new(true).open(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(DatasetError::io(path, e));
    }
    sync_parent(path)
}
