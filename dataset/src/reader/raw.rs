//! A small, strict MCAP record parser for reading shards.
//!
//! Writing goes through the `mcap` crate; reading does not, because a damaged shard must give
//! back every intact chunk and a typed error, never a panic, and the read path must be cheap
//! enough for 100K annotations per second per core. Every length in the file is untrusted here:
//! all slicing is checked, and chunk sizes are capped before anything is allocated.
//!
//! The `mcap` crate's sans-io `LinearReader` (0.26) was weighed as a replacement for the linear
//! walk here and not taken, because the recovery the damage tests check needs what it does not
//! give: it reports no byte offsets (a `Truncated` error says how many bytes are whole, a
//! `Corrupt` one where the damage is); after a chunk whose zstd stream fails it is left inside
//! that chunk, so the walk cannot go on to the next object; with `prevalidate_chunk_crcs` a CRC
//! mismatch repeats on every call instead of skipping the chunk, and without it a chunk's
//! records are handed out before its CRC is checked; and its record parsing accepts bytes left
//! over at the end of a record body, which this parser refuses as damage.

use std::collections::BTreeMap;
use thiserror::Error;

/// What is wrong with a shard's bytes, found while parsing its MCAP records or its `uop.shard`
/// metadata. The reader turns it into the reason of a [`crate::DatasetError`] with the file and
/// byte offset added, or keeps it as the reason the summary cannot be used (a linear walk then
/// reads the shard instead).
#[derive(Debug, Error)]
pub enum FormatError {
    /// The file is shorter than a footer.
    #[error("file too short for a footer")]
    ShortFile,
    /// The last 8 bytes are not the MCAP magic.
    #[error("no end magic")]
    NoEndMagic,
    /// A record whose fields do not parse (`what` names it and where it was found).
    #[error("malformed {0}")]
    Malformed(&'static str),
    /// Reading part of the file failed.
    #[error("reading {what}: {source}")]
    Read {
        /// The part being read.
        what: &'static str,
        /// What the operating system said.
        #[source]
        source: std::io::Error,
    },
    /// A chunk declares more uncompressed bytes than any shard chunk can hold.
    #[error("chunk claims {0} uncompressed bytes")]
    ChunkTooLarge(u64),
    /// zstd could not set up or decompress.
    #[error("zstd{}: {source}", if *.context { " context" } else { "" })]
    Zstd {
        /// Whether creating the decompression context failed (not the data).
        context: bool,
        /// zstd's error.
        #[source]
        source: std::io::Error,
    },
    /// A chunk's data is not the size its header declares.
    #[error("chunk {state} to {got} bytes, header says {expected}")]
    ChunkSize {
        /// "decompressed" or "holds".
        state: &'static str,
        /// Bytes found.
        got: usize,
        /// Bytes declared.
        expected: usize,
    },
    /// A compression this reader does not decode.
    #[error("unsupported chunk compression {0:?}")]
    Compression(String),
    /// A CRC stored in the file does not match its bytes.
    #[error("{what} CRC mismatch (stored {stored:08x}, computed {computed:08x})")]
    Crc {
        /// "chunk" or "summary".
        what: &'static str,
        /// The stored CRC.
        stored: u32,
        /// The CRC of the bytes.
        computed: u32,
    },
    /// A record's length runs past the end of the chunk holding it.
    #[error("record at chunk offset {0} overruns the chunk")]
    ChunkRecordOverrun(usize),
    /// A record's length runs past the end of the summary section.
    #[error("summary record at {0} overruns the summary")]
    SummaryRecordOverrun(usize),
    /// A record inside a chunk does not parse.
    #[error("malformed {what} at chunk offset {pos}")]
    MalformedInChunk {
        /// The record kind.
        what: &'static str,
        /// Its offset in the chunk.
        pos: usize,
    },
    /// A record kind that does not belong where it was found.
    #[error("unexpected record 0x{op:02x} {place}")]
    UnexpectedRecord {
        /// Its opcode.
        op: u8,
        /// "inside a chunk" or "in summary".
        place: &'static str,
    },
    /// The footer's summary start is 0.
    #[error("no summary section")]
    NoSummary,
    /// The footer points the summary outside the file.
    #[error("footer points to summary at {0}, outside the file")]
    SummaryOutside(u64),
    /// A chunk index points outside the data section.
    #[error("chunk index points outside the data section ({start}+{length})")]
    ChunkIndexOutside {
        /// The chunk's declared start.
        start: u64,
        /// Its declared length.
        length: u64,
    },
    /// The metadata index points outside the data section, or not at a metadata record.
    #[error("metadata index {0}")]
    MetadataIndex(&'static str),
    /// The `uop.shard` metadata lacks a key.
    #[error("metadata lacks {0:?}")]
    MetadataMissing(String),
    /// A `uop.shard` metadata value that should be a number is not.
    #[error("metadata {0:?} is not a number")]
    MetadataNotNumber(String),
    /// A `uop.shard` metadata value that should be JSON does not parse.
    #[error("metadata {key}: {source}")]
    MetadataJson {
        /// The key.
        key: &'static str,
        /// The parser's error.
        #[source]
        source: serde_json::Error,
    },
    /// The shard's format is not this reader's.
    #[error("unknown shard format {0:?}")]
    UnknownFormat(String),
}

pub(crate) const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";

pub(crate) mod op {
    pub const HEADER: u8 = 0x01;
    pub const FOOTER: u8 = 0x02;
    pub const SCHEMA: u8 = 0x03;
    pub const CHANNEL: u8 = 0x04;
    pub const MESSAGE: u8 = 0x05;
    pub const CHUNK: u8 = 0x06;
    pub const MESSAGE_INDEX: u8 = 0x07;
    pub const CHUNK_INDEX: u8 = 0x08;
    pub const ATTACHMENT: u8 = 0x09;
    pub const ATTACHMENT_INDEX: u8 = 0x0A;
    pub const STATISTICS: u8 = 0x0B;
    pub const METADATA: u8 = 0x0C;
    pub const METADATA_INDEX: u8 = 0x0D;
    pub const SUMMARY_OFFSET: u8 = 0x0E;
    pub const DATA_END: u8 = 0x0F;
}

/// Opcode, record length, then the footer's three fields, then the end magic.
pub(crate) const FOOTER_TAIL: usize = 1 + 8 + 8 + 8 + 4 + 8;

/// No single chunk of a shard comes near this; a larger declared size is damage, refused before
/// any allocation.
pub(crate) const MAX_CHUNK_BYTES: u64 = 1 << 30;

/// Little-endian cursor whose reads fail instead of panicking.
pub(crate) struct Cur<'a> {
    b: &'a [u8],
    p: usize,
}

impl<'a> Cur<'a> {
    pub fn new(b: &'a [u8]) -> Self {
        Cur { b, p: 0 }
    }
    pub fn take(&mut self, n: usize) -> Option<&'a [u8]> {
        let end = self.p.checked_add(n)?;
        let s = self.b.get(self.p..end)?;
        self.p = end;
        Some(s)
    }
    pub fn rest(&mut self) -> &'a [u8] {
        let s = self.b.get(self.p..).unwrap_or(&[]);
        self.p = self.b.len();
        s
    }
    pub fn u16(&mut self) -> Option<u16> {
        self.take(2)?.try_into().ok().map(u16::from_le_bytes)
    }
    pub fn u32(&mut self) -> Option<u32> {
        self.take(4)?.try_into().ok().map(u32::from_le_bytes)
    }
    pub fn u64(&mut self) -> Option<u64> {
        self.take(8)?.try_into().ok().map(u64::from_le_bytes)
    }
    pub fn bytes32(&mut self) -> Option<&'a [u8]> {
        let n = self.u32()? as usize;
        self.take(n)
    }
    pub fn bytes64(&mut self) -> Option<&'a [u8]> {
        let n = usize::try_from(self.u64()?).ok()?;
        self.take(n)
    }
    pub fn string(&mut self) -> Option<&'a str> {
        std::str::from_utf8(self.bytes32()?).ok()
    }
    pub fn done(&self) -> bool {
        self.p == self.b.len()
    }
}

/// One record: its opcode, body and where it sits.
#[derive(Clone, Copy)]
pub(crate) struct RecordRef<'a> {
    pub op: u8,
    pub body: &'a [u8],
    pub start: usize,
    pub end: usize,
}

/// Why a record could not be read at some position.
pub(crate) enum Framing {
    /// The bytes end before the record does.
    Short,
}

/// The record starting at `pos` of `bytes`.
pub(crate) fn record_at(bytes: &[u8], pos: usize) -> Result<RecordRef<'_>, Framing> {
    let mut c = Cur::new(bytes.get(pos..).ok_or(Framing::Short)?);
    let op = c.take(1).ok_or(Framing::Short)?[0];
    let len = c.u64().ok_or(Framing::Short)?;
    let len = usize::try_from(len).map_err(|_| Framing::Short)?;
    let body = c.take(len).ok_or(Framing::Short)?;
    Ok(RecordRef {
        op,
        body,
        start: pos,
        end: pos + 9 + len,
    })
}

#[derive(Debug, Clone, Copy)]
pub(crate) struct Footer {
    pub summary_start: u64,
    pub summary_crc: u32,
}

const BAD_FOOTER: FormatError = FormatError::Malformed("footer record");

/// Parses the last [`FOOTER_TAIL`] bytes of a file.
pub(crate) fn parse_footer(tail: &[u8]) -> Result<Footer, FormatError> {
    if tail.len() != FOOTER_TAIL {
        return Err(FormatError::ShortFile);
    }
    if &tail[FOOTER_TAIL - 8..] != MAGIC {
        return Err(FormatError::NoEndMagic);
    }
    let mut c = Cur::new(tail);
    let opcode = c.take(1).map(|b| b[0]);
    let len = c.u64();
    if opcode != Some(op::FOOTER) || len != Some(20) {
        return Err(BAD_FOOTER);
    }
    let summary_start = c.u64().ok_or(BAD_FOOTER)?;
    let _summary_offset_start = c.u64().ok_or(BAD_FOOTER)?;
    let summary_crc = c.u32().ok_or(BAD_FOOTER)?;
    Ok(Footer {
        summary_start,
        summary_crc,
    })
}

pub(crate) struct ChunkHeader<'a> {
    pub uncompressed_size: u64,
    pub uncompressed_crc: u32,
    pub compression: &'a str,
    pub data: &'a [u8],
}

pub(crate) fn parse_chunk(body: &[u8]) -> Result<ChunkHeader<'_>, FormatError> {
    let bad = || FormatError::Malformed("chunk record");
    let mut c = Cur::new(body);
    let _message_start_time = c.u64().ok_or_else(bad)?;
    let _message_end_time = c.u64().ok_or_else(bad)?;
    let uncompressed_size = c.u64().ok_or_else(bad)?;
    let uncompressed_crc = c.u32().ok_or_else(bad)?;
    let compression = c.string().ok_or_else(bad)?;
    let data = c.bytes64().ok_or_else(bad)?;
    Ok(ChunkHeader {
        uncompressed_size,
        uncompressed_crc,
        compression,
        data,
    })
}

/// Decompresses chunks, reusing one zstd context and one buffer across calls: creating a
/// context per chunk would cost more than decoding a small annotation chunk.
pub(crate) struct ChunkDecoder {
    dctx: Option<zstd::bulk::Decompressor<'static>>,
    buf: Vec<u8>,
}

impl ChunkDecoder {
    pub fn new() -> Self {
        ChunkDecoder {
            dctx: None,
            buf: Vec::new(),
        }
    }

    /// The uncompressed records of a chunk record body, CRC-checked.
    pub fn decode<'s>(&'s mut self, chunk_body: &'s [u8]) -> Result<&'s [u8], FormatError> {
        let h = parse_chunk(chunk_body)?;
        if h.uncompressed_size > MAX_CHUNK_BYTES {
            return Err(FormatError::ChunkTooLarge(h.uncompressed_size));
        }
        let size = h.uncompressed_size as usize;
        let out: &[u8] = match h.compression {
            "" => h.data,
            "zstd" => {
                if self.dctx.is_none() {
                    let d =
                        zstd::bulk::Decompressor::new().map_err(|source| FormatError::Zstd {
                            context: true,
                            source,
                        })?;
                    self.dctx = Some(d);
                }
                let Some(dctx) = self.dctx.as_mut() else {
                    return Err(FormatError::Zstd {
                        context: true,
                        source: std::io::Error::other("unavailable"),
                    });
                };
                self.buf.clear();
                self.buf.reserve(size);
                let n = dctx
                    .decompress_to_buffer(h.data, &mut self.buf)
                    .map_err(|source| FormatError::Zstd {
                        context: false,
                        source,
                    })?;
                if n != size {
                    return Err(FormatError::ChunkSize {
                        state: "decompressed",
                        got: n,
                        expected: size,
                    });
                }
                &self.buf
            }
            other => return Err(FormatError::Compression(other.to_string())),
        };
        if out.len() != size {
            return Err(FormatError::ChunkSize {
                state: "holds",
                got: out.len(),
                expected: size,
            });
        }
        if h.uncompressed_crc != 0 {
            let crc = crc32fast::hash(out);
            if crc != h.uncompressed_crc {
                return Err(FormatError::Crc {
                    what: "chunk",
                    stored: h.uncompressed_crc,
                    computed: crc,
                });
            }
        }
        Ok(out)
    }
}

/// What a chunk (or the data section) holds that the reader needs.
pub(crate) enum Item<'a> {
    Message {
        channel_id: u16,
        log_time: u64,
        data: &'a [u8],
    },
    Channel(ChannelInfo),
    Schema {
        id: u16,
        name: String,
        encoding: String,
    },
}

#[derive(Debug, Clone)]
pub(crate) struct ChannelInfo {
    pub id: u16,
    pub schema_id: u16,
    pub topic: String,
    pub message_encoding: String,
}

pub(crate) fn parse_message(body: &[u8]) -> Option<Item<'_>> {
    let mut c = Cur::new(body);
    let channel_id = c.u16()?;
    let _sequence = c.u32()?;
    let log_time = c.u64()?;
    let _publish_time = c.u64()?;
    Some(Item::Message {
        channel_id,
        log_time,
        data: c.rest(),
    })
}

pub(crate) fn parse_channel(body: &[u8]) -> Option<ChannelInfo> {
    let mut c = Cur::new(body);
    let id = c.u16()?;
    let schema_id = c.u16()?;
    let topic = c.string()?.to_string();
    let message_encoding = c.string()?.to_string();
    let _metadata = c.bytes32()?;
    c.done().then_some(ChannelInfo {
        id,
        schema_id,
        topic,
        message_encoding,
    })
}

pub(crate) fn parse_schema(body: &[u8]) -> Option<Item<'_>> {
    let mut c = Cur::new(body);
    let id = c.u16()?;
    let name = c.string()?.to_string();
    let encoding = c.string()?.to_string();
    let _data = c.bytes32()?;
    c.done().then_some(Item::Schema { id, name, encoding })
}

/// Calls `f` for the messages, channels and schemas of an uncompressed chunk.
pub(crate) fn for_each_in_chunk<'a>(
    records: &'a [u8],
    mut f: impl FnMut(Item<'a>),
) -> Result<(), FormatError> {
    let mut pos = 0;
    while pos < records.len() {
        let r = record_at(records, pos).map_err(|_| FormatError::ChunkRecordOverrun(pos))?;
        let bad = |what| FormatError::MalformedInChunk { what, pos };
        match r.op {
            op::MESSAGE => f(parse_message(r.body).ok_or_else(|| bad("message"))?),
            op::CHANNEL => f(Item::Channel(
                parse_channel(r.body).ok_or_else(|| bad("channel"))?,
            )),
            op::SCHEMA => f(parse_schema(r.body).ok_or_else(|| bad("schema"))?),
            other => {
                return Err(FormatError::UnexpectedRecord {
                    op: other,
                    place: "inside a chunk",
                })
            }
        }
        pos = r.end;
    }
    Ok(())
}

pub(crate) fn parse_string_map(bytes: &[u8]) -> Option<BTreeMap<String, String>> {
    let mut c = Cur::new(bytes);
    let mut map = BTreeMap::new();
    while !c.done() {
        let k = c.string()?.to_string();
        let v = c.string()?.to_string();
        map.insert(k, v);
    }
    Some(map)
}

/// A Metadata record body: its name and key/value map.
pub(crate) fn parse_metadata(body: &[u8]) -> Option<(String, BTreeMap<String, String>)> {
    let mut c = Cur::new(body);
    let name = c.string()?.to_string();
    let map = parse_string_map(c.bytes32()?)?;
    c.done().then_some((name, map))
}

#[derive(Debug, Clone)]
pub(crate) struct ChunkIndex {
    pub message_start_time: u64,
    pub message_end_time: u64,
    pub chunk_start_offset: u64,
    pub chunk_length: u64,
    pub channels: Vec<u16>,
}

pub(crate) fn parse_chunk_index(body: &[u8]) -> Option<ChunkIndex> {
    let mut c = Cur::new(body);
    let message_start_time = c.u64()?;
    let message_end_time = c.u64()?;
    let chunk_start_offset = c.u64()?;
    let chunk_length = c.u64()?;
    let mut offsets = Cur::new(c.bytes32()?);
    let mut channels = Vec::new();
    while !offsets.done() {
        channels.push(offsets.u16()?);
        offsets.u64()?;
    }
    let _message_index_length = c.u64()?;
    let _compression = c.string()?;
    let _compressed = c.u64()?;
    let _uncompressed = c.u64()?;
    c.done().then_some(ChunkIndex {
        message_start_time,
        message_end_time,
        chunk_start_offset,
        chunk_length,
        channels,
    })
}

#[derive(Debug, Clone, Default)]
pub(crate) struct Statistics {
    pub chunk_count: u32,
    pub channel_message_counts: BTreeMap<u16, u64>,
}

pub(crate) fn parse_statistics(body: &[u8]) -> Option<Statistics> {
    let mut c = Cur::new(body);
    let _message_count = c.u64()?;
    let _schema_count = c.u16()?;
    let _channel_count = c.u32()?;
    let _attachment_count = c.u32()?;
    let _metadata_count = c.u32()?;
    let chunk_count = c.u32()?;
    let _start = c.u64()?;
    let _end = c.u64()?;
    let mut m = Cur::new(c.bytes32()?);
    let mut channel_message_counts = BTreeMap::new();
    while !m.done() {
        let id = m.u16()?;
        channel_message_counts.insert(id, m.u64()?);
    }
    c.done().then_some(Statistics {
        chunk_count,
        channel_message_counts,
    })
}

pub(crate) fn parse_metadata_index(body: &[u8]) -> Option<(u64, u64, String)> {
    let mut c = Cur::new(body);
    let offset = c.u64()?;
    let length = c.u64()?;
    let name = c.string()?.to_string();
    c.done().then_some((offset, length, name))
}

/// The data-end record body: the data section CRC.
pub(crate) fn parse_data_end(body: &[u8]) -> Option<u32> {
    let mut c = Cur::new(body);
    let crc = c.u32()?;
    c.done().then_some(crc)
}
