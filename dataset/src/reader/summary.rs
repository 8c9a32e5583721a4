//! The summary section and what it indexes: the footer, the channels, the chunk indexes, the
//! statistics and the `uop.shard` metadata record. Everything is checked before it is trusted;
//! a summary that fails a check sends the reader to a linear walk instead.

use super::file::read_vec;
use crate::reader::raw::{self, op, ChunkIndex, FormatError, FOOTER_TAIL, MAGIC};
use crate::record::ShardMetadata;
use crate::{Topic, SHARD_METADATA_NAME};
use std::collections::HashMap;
use std::fs::File;

/// What a sound summary section tells about a shard.
pub(super) struct Index {
    /// Offset and length of the `uop.shard` metadata record, from the metadata index.
    shard_metadata: Option<(u64, u64)>,
    /// The shard's topics by channel id.
    pub channels: HashMap<u16, Topic>,
    /// Every chunk, by offset.
    pub chunks: Vec<ChunkIndex>,
    /// The Statistics record, if the summary has one.
    pub stats: Option<raw::Statistics>,
}

/// Parses and checks the summary section; `Err` says why it cannot be trusted.
pub(super) fn read_index(file: &File, file_len: u64) -> Result<Index, FormatError> {
    let min = (MAGIC.len() + FOOTER_TAIL) as u64;
    if file_len < min {
        return Err(FormatError::ShortFile);
    }
    let tail =
        read_vec(file, file_len - FOOTER_TAIL as u64, FOOTER_TAIL as u64).map_err(|source| {
            FormatError::Read {
                what: "footer",
                source,
            }
        })?;
    let footer = raw::parse_footer(&tail)?;
    let footer_start = file_len - FOOTER_TAIL as u64;
    if footer.summary_start == 0 {
        return Err(FormatError::NoSummary);
    }
    if footer.summary_start < MAGIC.len() as u64 || footer.summary_start > footer_start {
        return Err(FormatError::SummaryOutside(footer.summary_start));
    }
    let summary = read_vec(
        file,
        footer.summary_start,
        footer_start - footer.summary_start,
    )
    .map_err(|source| FormatError::Read {
        what: "summary",
        source,
    })?;
    if footer.summary_crc != 0 {
        // The summary CRC covers the summary and the footer up to (not including) the CRC field.
        let mut h = crc32fast::Hasher::new();
        h.update(&summary);
        h.update(&tail[..1 + 8 + 8 + 8]);
        let crc = h.finalize();
        if crc != footer.summary_crc {
            return Err(FormatError::Crc {
                what: "summary",
                stored: footer.summary_crc,
                computed: crc,
            });
        }
    }
    let mut channels = HashMap::new();
    let mut chunks = Vec::new();
    let mut stats = None;
    let mut shard_metadata = None;
    let mut pos = 0;
    while pos < summary.len() {
        let r =
            raw::record_at(&summary, pos).map_err(|_| FormatError::SummaryRecordOverrun(pos))?;
        match r.op {
            op::CHANNEL => {
                let c = raw::parse_channel(r.body)
                    .ok_or(FormatError::Malformed("channel in summary"))?;
                if let Some(t) = Topic::from_name(&c.topic) {
                    channels.insert(c.id, t);
                }
            }
            op::CHUNK_INDEX => {
                let ci = raw::parse_chunk_index(r.body)
                    .ok_or(FormatError::Malformed("chunk index in summary"))?;
                let end = ci.chunk_start_offset.checked_add(ci.chunk_length);
                if ci.chunk_start_offset < MAGIC.len() as u64
                    || ci.chunk_length < 9
                    || end.is_none_or(|e| e > footer.summary_start)
                {
                    return Err(FormatError::ChunkIndexOutside {
                        start: ci.chunk_start_offset,
                        length: ci.chunk_length,
                    });
                }
                chunks.push(ci);
            }
            op::STATISTICS => {
                stats = Some(
                    raw::parse_statistics(r.body)
                        .ok_or(FormatError::Malformed("statistics in summary"))?,
                )
            }
            op::METADATA_INDEX => {
                let (offset, length, name) = raw::parse_metadata_index(r.body)
                    .ok_or(FormatError::Malformed("metadata index in summary"))?;
                if name == SHARD_METADATA_NAME {
                    if length < 9
                        || offset
                            .checked_add(length)
                            .is_none_or(|e| e > footer.summary_start)
                    {
                        return Err(FormatError::MetadataIndex(
                            "points outside the data section",
                        ));
                    }
                    shard_metadata = Some((offset, length));
                }
            }
            op::SCHEMA | op::ATTACHMENT_INDEX | op::SUMMARY_OFFSET => {}
            other => {
                return Err(FormatError::UnexpectedRecord {
                    op: other,
                    place: "in summary",
                })
            }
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
pub(super) fn read_metadata_indexed(
    file: &File,
    index: &Index,
) -> Result<Option<ShardMetadata>, FormatError> {
    let Some((offset, length)) = index.shard_metadata else {
        return Ok(None);
    };
    let bytes = read_vec(file, offset, length).map_err(|source| FormatError::Read {
        what: "metadata",
        source,
    })?;
    let rec = raw::record_at(&bytes, 0)
        .map_err(|_| FormatError::Malformed("metadata record (it overruns)"))?;
    if rec.op != op::METADATA {
        return Err(FormatError::MetadataIndex(
            "does not point at a metadata record",
        ));
    }
    let (_, map) =
        raw::parse_metadata(rec.body).ok_or(FormatError::Malformed("metadata record"))?;
    ShardMetadata::from_map(&map).map(Some)
}

/// The `uop.shard` metadata found by a linear walk of the data section.
pub(super) fn read_metadata_linear(bytes: &[u8]) -> Result<Option<ShardMetadata>, FormatError> {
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
