//! Reading shards: indexed (through the MCAP summary) when the shard is whole, and a linear
//! recovery scan when it is not, which gives back every complete object before or around the
//! damage together with a typed error.
//!
//! Laid out as the `mcap` crate lays out its reader, one concept per module:
//! - `file`: the byte-level core, positioned reads from the shard file;
//! - `summary`: the footer, the summary section and its indexes, checked before use;
//! - `cursor`: the chunk cursor, one chunk per step, indexed or linear;
//! - `damage`: what a read found wrong, and the error it becomes;
//! - `assemble`: objects put back together from their three topics;
//! - `iter`: the object and annotation iterators and [`Recovered`];
//! - `dir`: the shards of a directory, read in parallel.
//!
//! Record parsing itself lives in `raw`: a core fed bytes that does no I/O.

mod assemble;
mod cursor;
mod damage;
mod dir;
mod file;
mod iter;
pub(crate) mod raw;
mod summary;

pub(crate) use assemble::Assembler;
pub(crate) use cursor::Cursor;
pub use dir::{par_shards, read_annotations_dir, shard_paths, ShardResult};
pub use iter::{Annotations, Objects, Recovered};

use crate::record::{ObjectRecord, ShardMetadata};
use crate::{
    DatasetError, ObjectAnnotation, PartialView, Result, SurfaceCloud, Topic, OBJECT_TIME_NS,
};
use damage::Damage;
use file::read_at;
use prost::Message;
use raw::MAGIC;
use std::collections::HashMap;
use std::fs::File;
use std::path::{Path, PathBuf};
use summary::{read_index, read_metadata_indexed, read_metadata_linear, Index};

/// How reads find their chunks.
enum Mode {
    /// Through the chunk indexes of a sound summary.
    Indexed(Index),
    /// The whole file in memory; `why` tells why the summary could not be used (`None` when a
    /// linear walk was asked for).
    Linear { bytes: Vec<u8>, why: Option<String> },
}

/// An open shard.
pub struct ShardReader {
    path: PathBuf,
    file: File,
    file_len: u64,
    mode: Mode,
    metadata: Option<ShardMetadata>,
    metadata_problem: Option<String>,
}

impl std::fmt::Debug for ShardReader {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ShardReader")
            .field("path", &self.path)
            .field("file_len", &self.file_len)
            .field("metadata_problem", &self.metadata_problem)
            .finish_non_exhaustive()
    }
}

impl ShardReader {
    /// Opens a shard. Fails only when the file cannot be read or is not MCAP at all; a truncated
    /// or damaged shard opens (in recovery mode) and its reads report the damage.
    pub fn open(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref().to_path_buf();
        let file = File::open(&path).map_err(|e| DatasetError::io(&path, e))?;
        let file_len = file
            .metadata()
            .map_err(|e| DatasetError::io(&path, e))?
            .len();
        let head_len = file_len.min(MAGIC.len() as u64) as usize;
        let mut head = vec![0u8; head_len];
        read_at(&file, 0, &mut head).map_err(|e| DatasetError::io(&path, e))?;
        if head[..] != MAGIC[..head_len] {
            return Err(DatasetError::NotMcap {
                path,
                reason: "no MCAP magic at the start".into(),
            });
        }
        let (mode, metadata, metadata_problem) = match read_index(&file, file_len) {
            Ok(index) => match read_metadata_indexed(&file, &index) {
                Ok(m) => (Mode::Indexed(index), m, None),
                Err(e) => (Mode::Indexed(index), None, Some(e.to_string())),
            },
            Err(why) => {
                let bytes = std::fs::read(&path).map_err(|e| DatasetError::io(&path, e))?;
                let (m, p) = match read_metadata_linear(&bytes) {
                    Ok(m) => (m, None),
                    Err(e) => (None, Some(e.to_string())),
                };
                (
                    Mode::Linear {
                        bytes,
                        why: Some(why.to_string()),
                    },
                    m,
                    p,
                )
            }
        };
        Ok(ShardReader {
            path,
            file,
            file_len,
            mode,
            metadata,
            metadata_problem,
        })
    }

    /// Opens a shard for a full linear walk that ignores the summary, as verification needs.
    pub(crate) fn open_linear(path: &Path) -> Result<Self> {
        let mut r = Self::open(path)?;
        if let Mode::Indexed(_) = r.mode {
            let bytes = std::fs::read(path).map_err(|e| DatasetError::io(path, e))?;
            r.mode = Mode::Linear { bytes, why: None };
        }
        Ok(r)
    }

    /// The shard file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The shard's size in bytes when it was opened.
    pub fn file_len(&self) -> u64 {
        self.file_len
    }

    /// Whether the summary section was sound and reads go through its indexes. `false` means the
    /// shard is truncated or damaged and reads scan it linearly.
    pub fn is_indexed(&self) -> bool {
        matches!(self.mode, Mode::Indexed(_))
    }

    /// Why the summary is not used, when [`is_indexed`](Self::is_indexed) is false.
    pub fn summary_problem(&self) -> Option<&str> {
        match &self.mode {
            Mode::Linear { why, .. } => why.as_deref(),
            Mode::Indexed(_) => None,
        }
    }

    /// The shard's `uop.shard` metadata record, if present and readable.
    pub fn metadata(&self) -> Option<&ShardMetadata> {
        self.metadata.as_ref()
    }

    /// Why the metadata record could not be read, if it is present but unreadable.
    pub fn metadata_problem(&self) -> Option<&str> {
        self.metadata_problem.as_deref()
    }

    /// Message counts per topic from the MCAP Statistics record (indexed shards only).
    pub fn message_counts(&self) -> Option<HashMap<Topic, u64>> {
        let Mode::Indexed(index) = &self.mode else {
            return None;
        };
        let stats = index.stats.as_ref()?;
        let mut out = HashMap::new();
        for (id, n) in &stats.channel_message_counts {
            if let Some(t) = index.channels.get(id) {
                *out.entry(*t).or_insert(0) += n;
            }
        }
        Some(out)
    }

    /// Chunk count from the Statistics record (indexed shards only).
    pub fn chunk_count(&self) -> Option<u32> {
        match &self.mode {
            Mode::Indexed(i) => i.stats.as_ref().map(|s| s.chunk_count),
            Mode::Linear { .. } => None,
        }
    }

    /// A chunk cursor over `topics`, limited to the log-time `window` when given.
    pub(crate) fn cursor(&self, topics: &[Topic], window: Option<(u64, u64)>) -> Cursor<'_> {
        Cursor::new(self, topics, window)
    }

    /// Every complete object, in shard order. A damaged shard yields its whole objects and then
    /// one `Err` ([`DatasetError::Truncated`] or [`DatasetError::Corrupt`]) as the last item.
    pub fn objects(&self) -> Objects<'_> {
        Objects::new(self, None, None)
    }

    /// [`objects`](Self::objects), collected.
    pub fn read_objects(&self) -> Recovered<ObjectRecord> {
        Recovered::collect(self.objects())
    }

    /// Annotations only, decompressing only the small annotation chunks: the fast path for
    /// statistics, splits and manifests. A damaged shard yields every annotation in an intact
    /// chunk (including one whose clouds were cut off) and then one `Err`.
    pub fn annotations(&self) -> Annotations<'_> {
        Annotations::new(self)
    }

    /// [`annotations`](Self::annotations), collected.
    pub fn read_annotations(&self) -> Recovered<ObjectAnnotation> {
        Recovered::collect(self.annotations())
    }

    /// Every partial view, in shard order.
    pub fn read_views(&self) -> Recovered<PartialView> {
        self.read_topic(Topic::View)
    }

    /// Every surface cloud, in shard order.
    pub fn read_surfaces(&self) -> Recovered<SurfaceCloud> {
        self.read_topic(Topic::Surface)
    }

    /// Every message of one topic, decoded as `M`, in shard order.
    fn read_topic<M: Message + Default>(&self, want: Topic) -> Recovered<M> {
        let mut cursor = self.cursor(&[want], None);
        let mut items = Vec::new();
        while cursor.step(&mut |topic, _, data, offset, damage| {
            if topic == want {
                match M::decode(data) {
                    Ok(v) => items.push(v),
                    Err(e) => damage.push(Damage::undecodable(offset, topic, &e)),
                }
            }
        }) {}
        let error = cursor.finish_error(items.len(), 0);
        Recovered { items, error }
    }

    /// One object by id. Uses the metadata's object order and the chunk indexes to read only that
    /// object's chunks; falls back to a scan for shards without them.
    pub fn get(&self, object_id: &str) -> Result<ObjectRecord> {
        if let (Mode::Indexed(_), Some(meta)) = (&self.mode, &self.metadata) {
            if let Some(k) = meta.object_ids.iter().position(|id| id == object_id) {
                let start = k as u64 * OBJECT_TIME_NS;
                let window = (start, start + OBJECT_TIME_NS - 1);
                let mut it = Objects::new(self, Some(window), Some(object_id.to_string()));
                if let Some(found) = it.by_ref().find_map(|r| r.ok()) {
                    return Ok(found);
                }
            }
        }
        let mut first_error = None;
        for r in self.objects() {
            match r {
                Ok(o) if o.annotation.object_id == object_id => return Ok(o),
                Ok(_) => {}
                Err(e) => first_error = Some(e),
            }
        }
        Err(first_error.unwrap_or_else(|| DatasetError::NotFound {
            path: self.path.clone(),
            object_id: object_id.to_string(),
        }))
    }
}
