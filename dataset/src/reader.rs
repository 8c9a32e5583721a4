//! Reading shards: indexed (through the MCAP summary) when the shard is whole, and a linear
//! recovery scan when it is not, which gives back every complete object before or around the
//! damage together with a typed error.

use crate::raw::{self, op, ChunkDecoder, ChunkIndex, Item, FOOTER_TAIL, MAGIC};
use crate::record::{ObjectRecord, ShardMetadata};
use crate::{
    DatasetError, ObjectAnnotation, PartialView, Result, SurfaceCloud, Topic, OBJECT_TIME_NS,
    SHARD_METADATA_NAME,
};
use prost::Message;
use rayon::prelude::*;
use std::collections::{HashMap, VecDeque};
use std::fs::File;
use std::path::{Path, PathBuf};

/// Items read from a shard, and the error that stopped or marred the read, if any. A damaged
/// shard gives `items` = everything that was whole, and `error` = what was wrong.
#[derive(Debug)]
pub struct Recovered<T> {
    pub items: Vec<T>,
    pub error: Option<DatasetError>,
}

impl<T> Recovered<T> {
    /// The items, or the error if there was one (the items are then dropped).
    pub fn into_result(self) -> Result<Vec<T>> {
        match self.error {
            Some(e) => Err(e),
            None => Ok(self.items),
        }
    }

    fn collect(iter: impl Iterator<Item = Result<T>>) -> Self {
        let mut items = Vec::new();
        let mut error = None;
        for r in iter {
            match r {
                Ok(t) => items.push(t),
                Err(e) => error = Some(e),
            }
        }
        Recovered { items, error }
    }
}

/// Something wrong found while reading, before it is turned into the final error.
#[derive(Debug, Clone)]
pub(crate) struct Damage {
    pub offset: u64,
    pub truncated: bool,
    pub reason: String,
}

impl Damage {
    fn corrupt(offset: u64, reason: impl Into<String>) -> Self {
        Damage {
            offset,
            truncated: false,
            reason: reason.into(),
        }
    }
}

struct Index {
    /// Offset and length of the `uop.shard` metadata record, from the metadata index.
    shard_metadata: Option<(u64, u64)>,
    channels: HashMap<u16, Topic>,
    chunks: Vec<ChunkIndex>,
    stats: Option<raw::Statistics>,
}

enum Mode {
    Indexed(Index),
    /// The whole file in memory; `why` tells why the summary could not be used (`None` when a
    /// linear walk was asked for).
    Linear {
        bytes: Vec<u8>,
        why: Option<String>,
    },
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

fn read_at(file: &File, offset: u64, buf: &mut [u8]) -> std::io::Result<()> {
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileExt;
        file.read_exact_at(buf, offset)
    }
    #[cfg(windows)]
    {
        use std::os::windows::fs::FileExt;
        let mut done = 0;
        while done < buf.len() {
            let n = file.seek_read(&mut buf[done..], offset + done as u64)?;
            if n == 0 {
                return Err(std::io::ErrorKind::UnexpectedEof.into());
            }
            done += n;
        }
        Ok(())
    }
}

fn read_vec(file: &File, offset: u64, len: u64) -> std::io::Result<Vec<u8>> {
    let len = usize::try_from(len).map_err(|_| std::io::Error::other("length overflows"))?;
    let mut v = vec![0u8; len];
    read_at(file, offset, &mut v)?;
    Ok(v)
}

/// Parses and checks the summary section; `Err` says why it cannot be trusted.
fn read_index(file: &File, file_len: u64) -> std::result::Result<Index, String> {
    let min = (MAGIC.len() + FOOTER_TAIL) as u64;
    if file_len < min {
        return Err("file too short for a footer".into());
    }
    let tail = read_vec(file, file_len - FOOTER_TAIL as u64, FOOTER_TAIL as u64)
        .map_err(|e| format!("reading footer: {e}"))?;
    let footer = raw::parse_footer(&tail)?;
    let footer_start = file_len - FOOTER_TAIL as u64;
    if footer.summary_start == 0 {
        return Err("no summary section".into());
    }
    if footer.summary_start < MAGIC.len() as u64 || footer.summary_start > footer_start {
        return Err(format!(
            "footer points to summary at {}, outside the file",
            footer.summary_start
        ));
    }
    let summary = read_vec(
        file,
        footer.summary_start,
        footer_start - footer.summary_start,
    )
    .map_err(|e| format!("reading summary: {e}"))?;
    if footer.summary_crc != 0 {
        // The summary CRC covers the summary and the footer up to (not including) the CRC field.
        let mut h = crc32fast::Hasher::new();
        h.update(&summary);
        h.update(&tail[..1 + 8 + 8 + 8]);
        let crc = h.finalize();
        if crc != footer.summary_crc {
            return Err(format!(
                "summary CRC mismatch (stored {:08x}, computed {crc:08x})",
                footer.summary_crc
            ));
        }
    }
    let mut channels = HashMap::new();
    let mut chunks = Vec::new();
    let mut stats = None;
    let mut shard_metadata = None;
    let mut pos = 0;
    while pos < summary.len() {
        let r = raw::record_at(&summary, pos)
            .map_err(|_| format!("summary record at {pos} overruns the summary"))?;
        let bad = |what: &str| format!("malformed {what} in summary");
        match r.op {
            op::CHANNEL => {
                let c = raw::parse_channel(r.body).ok_or_else(|| bad("channel"))?;
                if let Some(t) = Topic::from_name(&c.topic) {
                    channels.insert(c.id, t);
                }
            }
            op::CHUNK_INDEX => {
                let ci = raw::parse_chunk_index(r.body).ok_or_else(|| bad("chunk index"))?;
                let end = ci.chunk_start_offset.checked_add(ci.chunk_length);
                if ci.chunk_start_offset < MAGIC.len() as u64
                    || ci.chunk_length < 9
                    || end.is_none_or(|e| e > footer.summary_start)
                {
                    return Err(format!(
                        "chunk index points outside the data section ({}+{})",
                        ci.chunk_start_offset, ci.chunk_length
                    ));
                }
                chunks.push(ci);
            }
            op::STATISTICS => {
                stats = Some(raw::parse_statistics(r.body).ok_or_else(|| bad("statistics"))?)
            }
            op::METADATA_INDEX => {
                let (offset, length, name) =
                    raw::parse_metadata_index(r.body).ok_or_else(|| bad("metadata index"))?;
                if name == SHARD_METADATA_NAME {
                    if length < 9
                        || offset
                            .checked_add(length)
                            .is_none_or(|e| e > footer.summary_start)
                    {
                        return Err("metadata index points outside the data section".into());
                    }
                    shard_metadata = Some((offset, length));
                }
            }
            op::SCHEMA | op::ATTACHMENT_INDEX | op::SUMMARY_OFFSET => {}
            other => return Err(format!("unexpected record 0x{other:02x} in summary")),
        }
        pos = r.end;
    }
    chunks.sort_by_key(|c| c.chunk_start_offset);
    Ok(Index {
        shard_metadata,
        channels,
        chunks,
        stats,
    })
}

/// The `uop.shard` metadata via the summary's metadata index.
fn read_metadata_indexed(
    file: &File,
    index: &Index,
) -> std::result::Result<Option<ShardMetadata>, String> {
    let Some((offset, length)) = index.shard_metadata else {
        return Ok(None);
    };
    let bytes = read_vec(file, offset, length).map_err(|e| e.to_string())?;
    let rec = raw::record_at(&bytes, 0).map_err(|_| "metadata record overruns".to_string())?;
    if rec.op != op::METADATA {
        return Err("metadata index does not point at a metadata record".into());
    }
    let (_, map) = raw::parse_metadata(rec.body).ok_or("malformed metadata record")?;
    ShardMetadata::from_map(&map).map(Some)
}

/// The `uop.shard` metadata found by a linear walk of the data section.
fn read_metadata_linear(bytes: &[u8]) -> std::result::Result<Option<ShardMetadata>, String> {
    let mut pos = MAGIC.len();
    while let Ok(r) = raw::record_at(bytes, pos) {
        pos = r.end;
        match r.op {
            op::METADATA => {
                if let Some((name, map)) = raw::parse_metadata(r.body) {
                    if name == SHARD_METADATA_NAME {
                        return ShardMetadata::from_map(&map).map(Some);
                    }
                }
            }
            op::DATA_END => break,
            _ => {}
        }
    }
    Ok(None)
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
                Err(e) => (Mode::Indexed(index), None, Some(e)),
            },
            Err(why) => {
                let bytes = std::fs::read(&path).map_err(|e| DatasetError::io(&path, e))?;
                let (m, p) = match read_metadata_linear(&bytes) {
                    Ok(m) => (m, None),
                    Err(e) => (None, Some(e)),
                };
                (
                    Mode::Linear {
                        bytes,
                        why: Some(why),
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

    pub fn path(&self) -> &Path {
        &self.path
    }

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
        Annotations {
            cursor: self.cursor(&[Topic::Annotation], None),
            ready: VecDeque::new(),
            emitted: 0,
            done: false,
            error: None,
        }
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
                    Err(e) => damage.push(Damage::corrupt(
                        offset,
                        format!("{} message does not decode: {e}", topic.name()),
                    )),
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

type Visit<'v> = dyn FnMut(Topic, u64, &[u8], u64, &mut Vec<Damage>) + 'v;

/// Walks the chunks of a shard that may hold the wanted topics, one chunk per step.
pub(crate) struct Cursor<'r> {
    reader: &'r ShardReader,
    decoder: ChunkDecoder,
    buf: Vec<u8>,
    wanted: Vec<Topic>,
    // Indexed mode: chunk indexes still to read.
    selected: VecDeque<usize>,
    // Linear mode: next record and the channels defined so far.
    pos: usize,
    channels: HashMap<u16, Topic>,
    data_end: bool,
    pub damage: Vec<Damage>,
    /// Channel and schema records met on the way (schema: id, name, encoding).
    pub defined_channels: Vec<raw::ChannelInfo>,
    pub defined_schemas: Vec<(u16, String, String)>,
    done: bool,
}

impl<'r> Cursor<'r> {
    fn new(reader: &'r ShardReader, wanted: &[Topic], window: Option<(u64, u64)>) -> Self {
        let mut selected = VecDeque::new();
        if let Mode::Indexed(index) = &reader.mode {
            let wanted_ids: Vec<u16> = index
                .channels
                .iter()
                .filter(|(_, t)| wanted.contains(t))
                .map(|(id, _)| *id)
                .collect();
            for (i, c) in index.chunks.iter().enumerate() {
                // A chunk without message index offsets may hold anything.
                let topical =
                    c.channels.is_empty() || c.channels.iter().any(|id| wanted_ids.contains(id));
                let timely = window
                    .is_none_or(|(lo, hi)| c.message_start_time <= hi && c.message_end_time >= lo);
                if topical && timely {
                    selected.push_back(i);
                }
            }
        }
        Cursor {
            reader,
            decoder: ChunkDecoder::new(),
            buf: Vec::new(),
            wanted: wanted.to_vec(),
            selected,
            pos: MAGIC.len(),
            channels: HashMap::new(),
            data_end: false,
            damage: Vec::new(),
            defined_channels: Vec::new(),
            defined_schemas: Vec::new(),
            done: false,
        }
    }

    fn topic_of(&self, channel_id: u16) -> Option<Topic> {
        match &self.reader.mode {
            Mode::Indexed(index) => index.channels.get(&channel_id).copied(),
            Mode::Linear { .. } => self.channels.get(&channel_id).copied(),
        }
        .or_else(|| Topic::from_channel_id(channel_id))
    }

    /// Reads the next chunk, calling `visit(topic, log_time, data, chunk_offset, damage)` for
    /// every message of a wanted topic. Returns false once there is nothing left.
    pub fn step(&mut self, visit: &mut Visit<'_>) -> bool {
        if self.done {
            return false;
        }
        let more = match &self.reader.mode {
            Mode::Indexed(_) => self.step_indexed(visit),
            Mode::Linear { .. } => self.step_linear(visit),
        };
        if !more {
            self.done = true;
        }
        more
    }

    fn visit_chunk_records(&mut self, source: ChunkSource, offset: u64, visit: &mut Visit<'_>) {
        // Split borrows: the decoded records live in `decoder` while the callback updates the
        // other fields, so messages are visited as they are parsed, with no copy or list.
        let Cursor {
            reader,
            decoder,
            buf,
            wanted,
            channels,
            damage,
            defined_channels,
            defined_schemas,
            ..
        } = self;
        let bytes: &[u8] = match source {
            ChunkSource::Buf(start, end) => &buf[start..end],
            ChunkSource::File(start, end) => match &reader.mode {
                Mode::Linear { bytes, .. } => &bytes[start..end],
                Mode::Indexed(_) => return,
            },
        };
        let records = match decoder.decode(bytes) {
            Ok(r) => r,
            Err(reason) => {
                damage.push(Damage::corrupt(offset, reason));
                return;
            }
        };
        let indexed = match &reader.mode {
            Mode::Indexed(index) => Some(&index.channels),
            Mode::Linear { .. } => None,
        };
        let walked = raw::for_each_in_chunk(records, |item| match item {
            Item::Message {
                channel_id,
                log_time,
                data,
            } => {
                let topic = indexed
                    .unwrap_or(channels)
                    .get(&channel_id)
                    .copied()
                    .or_else(|| Topic::from_channel_id(channel_id));
                match topic {
                    Some(t) if wanted.contains(&t) => visit(t, log_time, data, offset, damage),
                    Some(_) => {}
                    None => damage.push(Damage::corrupt(
                        offset,
                        format!("message on unknown channel {channel_id}"),
                    )),
                }
            }
            Item::Channel(c) => {
                if let Some(t) = Topic::from_name(&c.topic) {
                    channels.insert(c.id, t);
                }
                defined_channels.push(c);
            }
            Item::Schema { id, name, encoding } => defined_schemas.push((id, name, encoding)),
        });
        if let Err(reason) = walked {
            damage.push(Damage::corrupt(offset, reason));
        }
    }

    fn step_indexed(&mut self, visit: &mut Visit<'_>) -> bool {
        let Mode::Indexed(index) = &self.reader.mode else {
            return false;
        };
        let Some(i) = self.selected.pop_front() else {
            return false;
        };
        let c = &index.chunks[i];
        let (start, len) = (c.chunk_start_offset, c.chunk_length);
        let Ok(len_usize) = usize::try_from(len) else {
            self.damage.push(Damage::corrupt(start, "chunk too large"));
            return true;
        };
        self.buf.resize(len_usize, 0);
        if let Err(e) = read_at(&self.reader.file, start, &mut self.buf) {
            self.damage
                .push(Damage::corrupt(start, format!("reading chunk: {e}")));
            return true;
        }
        let (body_start, body_end) = match raw::record_at(&self.buf, 0) {
            Ok(r) if r.op == op::CHUNK && r.end == self.buf.len() => (r.start + 9, r.end),
            _ => {
                self.damage.push(Damage::corrupt(
                    start,
                    "chunk index does not point at a whole chunk record",
                ));
                return true;
            }
        };
        self.visit_chunk_records(ChunkSource::Buf(body_start, body_end), start, visit);
        true
    }

    fn step_linear(&mut self, visit: &mut Visit<'_>) -> bool {
        let Mode::Linear { bytes, why } = &self.reader.mode else {
            return false;
        };
        loop {
            if self.data_end {
                return false;
            }
            if self.pos > bytes.len() || (self.pos == MAGIC.len() && bytes.len() < MAGIC.len()) {
                self.damage.push(Damage {
                    offset: 0,
                    truncated: true,
                    reason: "file shorter than the MCAP magic".into(),
                });
                return false;
            }
            let r = match raw::record_at(bytes, self.pos) {
                Ok(r) => r,
                Err(raw::Framing::Short) => {
                    // A sound footer means the file has its full length, so the overrun is a
                    // damaged length field rather than a cut.
                    let has_footer = bytes.len() >= FOOTER_TAIL
                        && raw::parse_footer(&bytes[bytes.len() - FOOTER_TAIL..]).is_ok();
                    self.damage.push(Damage {
                        offset: self.pos as u64,
                        truncated: !has_footer,
                        reason: if self.pos == bytes.len() {
                            "file ends before the data-end record".into()
                        } else {
                            format!("record at byte {} runs past the end of the file", self.pos)
                        },
                    });
                    return false;
                }
            };
            self.pos = r.end;
            match r.op {
                op::CHUNK => {
                    self.visit_chunk_records(
                        ChunkSource::File(r.start + 9, r.end),
                        r.start as u64,
                        visit,
                    );
                    return true;
                }
                op::MESSAGE => {
                    if let Some(Item::Message {
                        channel_id,
                        log_time,
                        data,
                    }) = raw::parse_message(r.body)
                    {
                        match self.topic_of(channel_id) {
                            Some(t) if self.wanted.contains(&t) => {
                                visit(t, log_time, data, r.start as u64, &mut self.damage)
                            }
                            _ => {}
                        }
                    } else {
                        self.damage
                            .push(Damage::corrupt(r.start as u64, "malformed message record"));
                    }
                    return true;
                }
                op::CHANNEL => match raw::parse_channel(r.body) {
                    Some(c) => {
                        if let Some(t) = Topic::from_name(&c.topic) {
                            self.channels.insert(c.id, t);
                        }
                        self.defined_channels.push(c);
                    }
                    None => self
                        .damage
                        .push(Damage::corrupt(r.start as u64, "malformed channel record")),
                },
                op::HEADER if r.start == MAGIC.len() => {}
                op::SCHEMA => match raw::parse_schema(r.body) {
                    Some(Item::Schema { id, name, encoding }) => {
                        self.defined_schemas.push((id, name, encoding))
                    }
                    _ => self
                        .damage
                        .push(Damage::corrupt(r.start as u64, "malformed schema record")),
                },
                op::MESSAGE_INDEX | op::METADATA | op::ATTACHMENT => {}
                op::DATA_END => {
                    self.data_end = true;
                    match raw::parse_data_end(r.body) {
                        Some(0) => {}
                        Some(stored) => {
                            let crc = crc32fast::hash(&bytes[..r.start]);
                            if crc != stored {
                                self.damage.push(Damage::corrupt(
                                    r.start as u64,
                                    format!(
                                        "data section CRC mismatch (stored {stored:08x}, computed {crc:08x})"
                                    ),
                                ));
                            }
                        }
                        None => self
                            .damage
                            .push(Damage::corrupt(r.start as u64, "malformed data-end record")),
                    }
                    if let Some(why) = why {
                        let has_footer = bytes.len() >= FOOTER_TAIL
                            && raw::parse_footer(&bytes[bytes.len() - FOOTER_TAIL..]).is_ok();
                        // The data is whole. Without a footer the file was cut inside the
                        // summary; with one, the summary itself is damaged.
                        self.damage.push(Damage {
                            offset: r.end as u64,
                            truncated: !has_footer,
                            reason: format!("summary: {why}"),
                        });
                    }
                    return false;
                }
                other => self.damage.push(Damage::corrupt(
                    r.start as u64,
                    format!("unexpected record 0x{other:02x} in the data section"),
                )),
            }
        }
    }

    /// The error to report after a walk that produced `complete` records, with `incomplete`
    /// partial objects left over.
    pub fn finish_error(&mut self, complete: usize, incomplete: usize) -> Option<DatasetError> {
        let path = self.reader.path.clone();
        let file_bytes = self.reader.file_len;
        let mut damage = std::mem::take(&mut self.damage);
        if let Some(i) = damage.iter().position(|d| d.truncated) {
            let cut = damage.remove(i);
            let mut detail: Vec<String> = damage
                .iter()
                .filter(|d| !d.reason.starts_with("summary:"))
                .map(|d| format!("{} (byte {})", d.reason, d.offset))
                .collect();
            if incomplete > 0 {
                detail.push(format!("{incomplete} incomplete object(s) dropped"));
            }
            return Some(DatasetError::Truncated {
                path,
                complete_objects: complete,
                valid_bytes: cut.offset,
                file_bytes,
                detail: detail.join("; "),
            });
        }
        let first = damage.first()?.clone();
        let mut reason = first.reason;
        if damage.len() > 1 {
            reason.push_str(&format!(" (and {} more problem(s))", damage.len() - 1));
        }
        Some(DatasetError::Corrupt {
            path,
            complete_objects: complete,
            offset: first.offset,
            reason,
        })
    }
}

enum ChunkSource {
    /// The body is `buf[start..end]` of the cursor's buffer.
    Buf(usize, usize),
    /// The body is `bytes[start..end]` of the in-memory file.
    File(usize, usize),
}

#[derive(Default)]
pub(crate) struct Partial {
    annotation: Option<ObjectAnnotation>,
    surface: Option<SurfaceCloud>,
    views: Vec<PartialView>,
}

impl Partial {
    fn is_complete(&self) -> bool {
        match &self.annotation {
            Some(a) => self.surface.is_some() && self.views.len() == a.num_views as usize,
            None => false,
        }
    }

    pub(crate) fn describe(&self) -> String {
        let mut missing = Vec::new();
        if self.annotation.is_none() {
            missing.push("annotation".to_string());
        }
        if self.surface.is_none() {
            missing.push("surface".to_string());
        }
        if let Some(a) = &self.annotation {
            if self.views.len() != a.num_views as usize {
                missing.push(format!("{} of {} views", self.views.len(), a.num_views));
            }
        }
        missing.join(", ")
    }
}

/// Reassembles objects from their three topics by object id.
#[derive(Default)]
pub(crate) struct Assembler {
    pub pending: Vec<(String, Partial)>,
}

impl Assembler {
    fn slot(&mut self, id: &str) -> &mut Partial {
        let i = match self.pending.iter().position(|(k, _)| k == id) {
            Some(i) => i,
            None => {
                self.pending.push((id.to_string(), Partial::default()));
                self.pending.len() - 1
            }
        };
        &mut self.pending[i].1
    }

    /// Adds one message; returns the object it completes, if any.
    pub(crate) fn push(
        &mut self,
        topic: Topic,
        data: &[u8],
        offset: u64,
        damage: &mut Vec<Damage>,
    ) -> Option<ObjectRecord> {
        let undecodable = |e: prost::DecodeError| {
            Damage::corrupt(
                offset,
                format!("{} message does not decode: {e}", topic.name()),
            )
        };
        let id = match topic {
            Topic::Annotation => match ObjectAnnotation::decode(data) {
                Ok(a) => {
                    let id = a.object_id.clone();
                    let slot = self.slot(&id);
                    if slot.annotation.is_some() {
                        damage.push(Damage::corrupt(
                            offset,
                            format!("object {id} appears twice"),
                        ));
                    }
                    slot.annotation = Some(a);
                    id
                }
                Err(e) => {
                    damage.push(undecodable(e));
                    return None;
                }
            },
            Topic::Surface => match SurfaceCloud::decode(data) {
                Ok(s) => {
                    let id = s.object_id.clone();
                    self.slot(&id).surface = Some(s);
                    id
                }
                Err(e) => {
                    damage.push(undecodable(e));
                    return None;
                }
            },
            Topic::View => match PartialView::decode(data) {
                Ok(v) => {
                    let id = v.object_id.clone();
                    self.slot(&id).views.push(v);
                    id
                }
                Err(e) => {
                    damage.push(undecodable(e));
                    return None;
                }
            },
            Topic::FoxgloveSurface | Topic::FoxglovePlanes => return None,
        };
        let i = self.pending.iter().position(|(k, _)| *k == id)?;
        if self.pending[i].1.is_complete() {
            let (_, p) = self.pending.remove(i);
            return Some(ObjectRecord {
                annotation: p.annotation?,
                surface: p.surface?,
                views: p.views,
            });
        }
        None
    }
}

/// Iterator over the complete objects of a shard; see [`ShardReader::objects`].
pub struct Objects<'r> {
    cursor: Cursor<'r>,
    asm: Assembler,
    ready: VecDeque<ObjectRecord>,
    emitted: usize,
    done: bool,
    error: Option<DatasetError>,
    only: Option<String>,
}

impl<'r> Objects<'r> {
    fn new(reader: &'r ShardReader, window: Option<(u64, u64)>, only: Option<String>) -> Self {
        Objects {
            cursor: reader.cursor(&[Topic::Annotation, Topic::Surface, Topic::View], window),
            asm: Assembler::default(),
            ready: VecDeque::new(),
            emitted: 0,
            done: false,
            error: None,
            only,
        }
    }

    fn final_error(&mut self) -> Option<DatasetError> {
        let leftovers = std::mem::take(&mut self.asm.pending);
        let truncated = self.cursor.damage.iter().any(|d| d.truncated);
        if !truncated {
            // In a full-length shard a partial object is damage; in a cut one the object being
            // written is expected to be partial and is only counted.
            let end = self.cursor.reader.file_len;
            for (id, p) in &leftovers {
                self.cursor.damage.push(Damage::corrupt(
                    end,
                    format!("object {id} incomplete: missing {}", p.describe()),
                ));
            }
        }
        // Objects completed in the last step are still handed out before the error.
        let complete = self.emitted + self.ready.len();
        let incomplete = if truncated { leftovers.len() } else { 0 };
        self.cursor.finish_error(complete, incomplete)
    }
}

impl Iterator for Objects<'_> {
    type Item = Result<ObjectRecord>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            if let Some(o) = self.ready.pop_front() {
                self.emitted += 1;
                return Some(Ok(o));
            }
            if self.done {
                return self.error.take().map(Err);
            }
            let asm = &mut self.asm;
            let ready = &mut self.ready;
            let only = self.only.as_deref();
            let more = self.cursor.step(&mut |topic, _, data, offset, damage| {
                if let Some(o) = asm.push(topic, data, offset, damage) {
                    if only.is_none_or(|id| id == o.annotation.object_id) {
                        ready.push_back(o);
                    }
                }
            });
            if !more {
                self.done = true;
                // A windowed lookup sees only some chunks, so what is missing there is not damage.
                if self.only.is_none() {
                    self.error = self.final_error();
                }
            }
        }
    }
}

/// Iterator over the annotations of a shard; see [`ShardReader::annotations`].
pub struct Annotations<'r> {
    cursor: Cursor<'r>,
    ready: VecDeque<ObjectAnnotation>,
    emitted: usize,
    done: bool,
    error: Option<DatasetError>,
}

impl Iterator for Annotations<'_> {
    type Item = Result<ObjectAnnotation>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            if let Some(a) = self.ready.pop_front() {
                self.emitted += 1;
                return Some(Ok(a));
            }
            if self.done {
                return self.error.take().map(Err);
            }
            let ready = &mut self.ready;
            let more = self.cursor.step(&mut |topic, _, data, offset, damage| {
                if topic == Topic::Annotation {
                    match ObjectAnnotation::decode(data) {
                        Ok(a) => ready.push_back(a),
                        Err(e) => damage.push(Damage::corrupt(
                            offset,
                            format!("{} message does not decode: {e}", topic.name()),
                        )),
                    }
                }
            });
            if !more {
                self.done = true;
                // Annotations of the last step are still handed out before the error.
                let complete = self.emitted + self.ready.len();
                self.error = self.cursor.finish_error(complete, 0);
            }
        }
    }
}

/// The shard files (`*.mcap`) of a directory, sorted by name. Temporary files of writers still
/// at work (`*.mcap.tmp-*`) are not shards and are left out.
pub fn shard_paths(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(|e| DatasetError::io(dir, e))? {
        let entry = entry.map_err(|e| DatasetError::io(dir, e))?;
        let path = entry.path();
        if path.extension().is_some_and(|e| e == "mcap") && path.is_file() {
            out.push(path);
        }
    }
    out.sort();
    Ok(out)
}

/// What one shard of a directory gave.
#[derive(Debug)]
pub struct ShardResult<T> {
    pub path: PathBuf,
    pub items: Vec<T>,
    /// Why the shard could not be opened, or the damage found reading it.
    pub error: Option<DatasetError>,
}

/// Runs `f` on every shard in parallel (rayon), one reader per shard; results in `paths` order.
pub fn par_shards<T, F>(paths: &[PathBuf], f: F) -> Vec<(PathBuf, Result<T>)>
where
    T: Send,
    F: Fn(&ShardReader) -> T + Sync + Send,
{
    paths
        .par_iter()
        .map(|p| (p.clone(), ShardReader::open(p).map(|r| f(&r))))
        .collect()
}

/// Annotations of every shard of a directory, read in parallel.
pub fn read_annotations_dir(dir: &Path) -> Result<Vec<ShardResult<ObjectAnnotation>>> {
    let paths = shard_paths(dir)?;
    Ok(par_shards(&paths, |r| r.read_annotations())
        .into_iter()
        .map(|(path, r)| match r {
            Ok(rec) => ShardResult {
                path,
                items: rec.items,
                error: rec.error,
            },
            Err(e) => ShardResult {
                path,
                items: Vec::new(),
                error: Some(e),
            },
        })
        .collect())
}
