//! The chunk cursor: walks the chunks of a shard that may hold the wanted topics, one chunk per
//! step, through the chunk indexes of a sound summary or by a linear walk of the data section,
//! and hands every wanted message to a visitor. All damage met on the way is collected, never
//! raised, so the walk goes on past a bad chunk.
//!
//! As in the `mcap` crate's `sans_io` reader, the walk itself ([`Walk`]) does no I/O: it says
//! which byte range it needs next ([`Walk::next_read`]) and is fed those bytes
//! ([`Walk::feed_chunk`]); a linear walk is fed the whole file once. [`Cursor`] is the thin file
//! adapter that does the reads.

use super::damage::{self, Damage};
use super::file::read_at;
use super::{Mode, ShardReader};
use crate::reader::raw::{self, op, ChunkDecoder, Item, FOOTER_TAIL, MAGIC};
use crate::{DatasetError, Topic};
use std::collections::{HashMap, VecDeque};
use std::fs::File;
use std::path::Path;

/// The visitor of [`Cursor::step`]: `(topic, log_time, data, chunk_offset, damage)`.
pub(crate) type Visit<'v> = dyn FnMut(Topic, u64, &[u8], u64, &mut Vec<Damage>) + 'v;

/// The file adapter: a [`Walk`] and the reads it asks for.
pub(crate) struct Cursor<'r> {
    walk: Walk<'r>,
    file: &'r File,
    buf: Vec<u8>,
}

impl<'r> Cursor<'r> {
    /// A cursor over the chunks of `reader` that may hold `wanted` topics and, if `window` is
    /// given, messages logged in that inclusive time range.
    pub(super) fn new(
        reader: &'r ShardReader,
        wanted: &[Topic],
        window: Option<(u64, u64)>,
    ) -> Self {
        Cursor {
            walk: Walk::new(&reader.mode, &reader.path, reader.file_len, wanted, window),
            file: &reader.file,
            buf: Vec::new(),
        }
    }

    /// Reads the next chunk, calling `visit(topic, log_time, data, chunk_offset, damage)` for
    /// every message of a wanted topic. Returns false once there is nothing left.
    pub fn step(&mut self, visit: &mut Visit<'_>) -> bool {
        match self.walk.next_read() {
            Next::Done => false,
            Next::Walked => true,
            Next::Read { offset, len } => {
                self.buf.resize(len, 0);
                match read_at(self.file, offset, &mut self.buf) {
                    Ok(()) => self.walk.feed_chunk(offset, &self.buf, visit),
                    Err(e) => self
                        .walk
                        .damage
                        .push(Damage::corrupt(offset, format!("reading chunk: {e}"))),
                }
                true
            }
            Next::Linear => self.walk.step_linear(visit),
        }
    }

    /// The walk, for what it found (damage, channel and schema records).
    pub(crate) fn walk(&self) -> &Walk<'r> {
        &self.walk
    }

    /// The walk, to add damage found above it.
    pub(crate) fn walk_mut(&mut self) -> &mut Walk<'r> {
        &mut self.walk
    }

    /// Whether the walk found the file cut short.
    pub(crate) fn is_cut(&self) -> bool {
        self.walk.is_cut()
    }

    /// See [`Walk::finish_error`].
    pub fn finish_error(&mut self, complete: usize, incomplete: usize) -> Option<DatasetError> {
        self.walk.finish_error(complete, incomplete)
    }
}

/// What a [`Walk`] needs before its next step.
pub(crate) enum Next {
    /// Nothing: the walk is over.
    Done,
    /// The bytes `offset..offset + len` of the file, for [`Walk::feed_chunk`].
    Read { offset: u64, len: usize },
    /// A step over the in-memory file: [`Walk::step_linear`].
    Linear,
    /// Nothing more this step (what went wrong is in the damage); step again.
    Walked,
}

/// Walks the chunks of a shard that may hold the wanted topics, one chunk per step, fed the
/// bytes it asks for: the I/O-free core of [`Cursor`].
pub(crate) struct Walk<'r> {
    mode: &'r Mode,
    path: &'r Path,
    file_len: u64,
    decoder: ChunkDecoder,
    wanted: Vec<Topic>,
    // Indexed mode: chunk indexes still to read.
    selected: VecDeque<usize>,
    // Linear mode: next record and the channels defined so far.
    pos: usize,
    channels: HashMap<u16, Topic>,
    data_end: bool,
    /// What was found wrong so far.
    pub damage: Vec<Damage>,
    /// Channel and schema records met on the way (schema: id, name, encoding).
    pub defined_channels: Vec<raw::ChannelInfo>,
    pub defined_schemas: Vec<(u16, String, String)>,
    done: bool,
}

impl<'r> Walk<'r> {
    /// A walk over the chunks of the shard at `path` (`file_len` bytes, read as `mode` says)
    /// that may hold `wanted` topics and, if `window` is given, messages logged in that
    /// inclusive time range.
    fn new(
        mode: &'r Mode,
        path: &'r Path,
        file_len: u64,
        wanted: &[Topic],
        window: Option<(u64, u64)>,
    ) -> Self {
        let mut selected = VecDeque::new();
        if let Mode::Indexed(index) = mode {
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
        Walk {
            mode,
            path,
            file_len,
            decoder: ChunkDecoder::new(),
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

    /// Whether the walk found the file cut short.
    pub(crate) fn is_cut(&self) -> bool {
        self.damage.iter().any(Damage::is_cut)
    }

    /// The file's length, as the walk was told it.
    pub(crate) fn file_len(&self) -> u64 {
        self.file_len
    }

    fn topic_of(&self, channel_id: u16) -> Option<Topic> {
        match self.mode {
            Mode::Indexed(index) => index.channels.get(&channel_id).copied(),
            Mode::Linear { .. } => self.channels.get(&channel_id).copied(),
        }
        .or_else(|| Topic::from_channel_id(channel_id))
    }

    /// What the walk needs before its next step; [`Next::Done`] once there is nothing left.
    pub fn next_read(&mut self) -> Next {
        if self.done {
            return Next::Done;
        }
        let Mode::Indexed(index) = self.mode else {
            return Next::Linear;
        };
        let Some(i) = self.selected.pop_front() else {
            self.done = true;
            return Next::Done;
        };
        let c = &index.chunks[i];
        match usize::try_from(c.chunk_length) {
            Ok(len) => Next::Read {
                offset: c.chunk_start_offset,
                len,
            },
            Err(_) => {
                self.damage
                    .push(Damage::corrupt(c.chunk_start_offset, "chunk too large"));
                Next::Walked
            }
        }
    }

    /// Visits the chunk record `bytes`, read from `offset` as [`Next::Read`] asked.
    pub fn feed_chunk(&mut self, offset: u64, bytes: &[u8], visit: &mut Visit<'_>) {
        match raw::record_at(bytes, 0) {
            Ok(r) if r.op == op::CHUNK && r.end == bytes.len() => {
                self.visit_chunk_records(&bytes[r.start + 9..r.end], offset, visit)
            }
            _ => self.damage.push(Damage::corrupt(
                offset,
                "chunk index does not point at a whole chunk record",
            )),
        }
    }

    fn visit_chunk_records(&mut self, body: &[u8], offset: u64, visit: &mut Visit<'_>) {
        // Split borrows: the decoded records live in `decoder` while the callback updates the
        // other fields, so messages are visited as they are parsed, with no copy or list.
        let Walk {
            mode,
            decoder,
            wanted,
            channels,
            damage,
            defined_channels,
            defined_schemas,
            ..
        } = self;
        let records = match decoder.decode(body) {
            Ok(r) => r,
            Err(reason) => {
                damage.push(Damage::corrupt(offset, reason.to_string()));
                return;
            }
        };
        let indexed = match mode {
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
            damage.push(Damage::corrupt(offset, reason.to_string()));
        }
    }

    /// One step of a linear walk over the in-memory file: the next chunk or loose message.
    /// Returns false once there is nothing left.
    pub fn step_linear(&mut self, visit: &mut Visit<'_>) -> bool {
        let more = self.linear(visit);
        if !more {
            self.done = true;
        }
        more
    }

    fn linear(&mut self, visit: &mut Visit<'_>) -> bool {
        let Mode::Linear { bytes, why } = self.mode else {
            return false;
        };
        loop {
            if self.data_end {
                return false;
            }
            if self.pos > bytes.len() || (self.pos == MAGIC.len() && bytes.len() < MAGIC.len()) {
                self.damage.push(Damage::Cut {
                    offset: 0,
                    reason: "file shorter than the MCAP magic".into(),
                });
                return false;
            }
            let r = match raw::record_at(bytes, self.pos) {
                Ok(r) => r,
                Err(raw::Framing::Short) => {
                    // A sound footer means the file has its full length, so the overrun is a
                    // damaged length field rather than a cut.
                    let reason = if self.pos == bytes.len() {
                        "file ends before the data-end record".into()
                    } else {
                        format!("record at byte {} runs past the end of the file", self.pos)
                    };
                    let offset = self.pos as u64;
                    self.damage.push(if has_footer(bytes) {
                        Damage::Corrupt { offset, reason }
                    } else {
                        Damage::Cut { offset, reason }
                    });
                    return false;
                }
            };
            self.pos = r.end;
            match r.op {
                op::CHUNK => {
                    self.visit_chunk_records(&bytes[r.start + 9..r.end], r.start as u64, visit);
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
                        // The data is whole. Without a footer the file was cut inside the
                        // summary; with one, the summary itself is damaged.
                        self.damage.push(Damage::Summary {
                            offset: r.end as u64,
                            file_cut: !has_footer(bytes),
                            reason: why.clone(),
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
    /// partial objects left over. Takes the damage collected so far.
    pub fn finish_error(&mut self, complete: usize, incomplete: usize) -> Option<DatasetError> {
        damage::into_error(
            std::mem::take(&mut self.damage),
            self.path.to_path_buf(),
            self.file_len,
            complete,
            incomplete,
        )
    }
}

/// Whether `bytes` end in a well-formed footer, i.e. the file has its full length.
fn has_footer(bytes: &[u8]) -> bool {
    bytes.len() >= FOOTER_TAIL && raw::parse_footer(&bytes[bytes.len() - FOOTER_TAIL..]).is_ok()
}
