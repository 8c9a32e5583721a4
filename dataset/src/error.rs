//! The errors of the shard format: each names the file it concerns.

use std::path::PathBuf;
use thiserror::Error;

/// Every failure of this crate. Variants that concern a file name it, so a message on its own
/// tells which shard to look at.
#[derive(Debug, Error)]
pub enum DatasetError {
    /// A file could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What the operating system said.
        #[source]
        source: std::io::Error,
    },

    /// The file is not MCAP at all (no magic), so nothing can be recovered from it.
    #[error("{}: not an MCAP file ({reason})", path.display())]
    NotMcap {
        /// The file.
        path: PathBuf,
        /// What was found instead.
        reason: String,
    },

    /// The shard ends early (an interrupted write, a partial copy). Everything before the cut
    /// that forms whole objects was returned alongside this error.
    #[error(
        "{}: truncated: {valid_bytes} of {file_bytes} bytes readable, \
         {complete_objects} complete records recovered{}",
        path.display(),
        detail_suffix(detail)
    )]
    Truncated {
        /// The shard.
        path: PathBuf,
        /// Records (objects, or annotations for annotation-only reads) returned before the error.
        complete_objects: usize,
        /// Bytes from the start of the file up to the end of the last whole record.
        valid_bytes: u64,
        /// The file's size.
        file_bytes: u64,
        /// Further damage found besides the cut, if any.
        detail: String,
    },

    /// The shard has its full length but some bytes are wrong (a CRC mismatch, an undecodable
    /// message, a broken index, an incomplete object). Every undamaged object was returned
    /// alongside this error.
    #[error(
        "{}: corrupt at byte {offset}: {reason} ({complete_objects} complete records recovered)",
        path.display()
    )]
    Corrupt {
        /// The shard.
        path: PathBuf,
        /// Records returned before the error.
        complete_objects: usize,
        /// Byte offset of the first damage found.
        offset: u64,
        /// What the first damage is (and how many more were found).
        reason: String,
    },

    /// [`ShardReader::get`](crate::ShardReader::get) found no object with that id.
    #[error("{}: object {object_id} not found", path.display())]
    NotFound {
        /// The shard.
        path: PathBuf,
        /// The id asked for.
        object_id: String,
    },

    /// A record handed to the writer contradicts itself (ids, counts, label ranges).
    #[error("object {object_id}: {reason}")]
    InvalidRecord {
        /// The record's object id.
        object_id: String,
        /// What contradicts what.
        reason: String,
    },

    /// The `mcap` crate failed while writing a shard.
    #[error("{}: writing MCAP: {source}", path.display())]
    Mcap {
        /// The shard being written.
        path: PathBuf,
        /// The `mcap` crate's error.
        #[source]
        source: mcap::McapError,
    },

    /// A JSON file (manifest, split) does not parse.
    #[error("{}: {source}", path.display())]
    Json {
        /// The file.
        path: PathBuf,
        /// The parser's error.
        #[source]
        source: serde_json::Error,
    },

    /// A manifest disagrees with the shards beside it, or has an unknown format.
    #[error("{}: {reason}", path.display())]
    Manifest {
        /// The manifest file.
        path: PathBuf,
        /// What disagrees.
        reason: String,
    },

    /// A split configuration that cannot be used (a ratio outside 0–1).
    #[error("invalid split configuration: {0}")]
    Split(String),
}

fn detail_suffix(detail: &str) -> String {
    if detail.is_empty() {
        String::new()
    } else {
        format!("; also {detail}")
    }
}

impl DatasetError {
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        DatasetError::Io {
            path: path.into(),
            source,
        }
    }

    /// Records recovered before a [`Truncated`](Self::Truncated) or
    /// [`Corrupt`](Self::Corrupt) error; `None` for other errors.
    pub fn complete_objects(&self) -> Option<usize> {
        match self {
            DatasetError::Truncated {
                complete_objects, ..
            }
            | DatasetError::Corrupt {
                complete_objects, ..
            } => Some(*complete_objects),
            _ => None,
        }
    }
}

/// The result of this crate's operations.
pub type Result<T, E = DatasetError> = std::result::Result<T, E>;
