use std::path::PathBuf;
use thiserror::Error;

/// Every failure of this crate. Variants that concern a file name it, so a message on its own
/// tells which shard to look at.
#[derive(Debug, Error)]
pub enum DatasetError {
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },

    #[error("{}: not an MCAP file ({reason})", path.display())]
    NotMcap { path: PathBuf, reason: String },

    /// The shard ends early (an interrupted write, a partial copy). Everything before the cut
    /// that forms whole objects was returned alongside this error.
    #[error(
        "{}: truncated: {valid_bytes} of {file_bytes} bytes readable, \
         {complete_objects} complete records recovered{}",
        path.display(),
        detail_suffix(detail)
    )]
    Truncated {
        path: PathBuf,
        /// Records (objects, or annotations for annotation-only reads) returned before the error.
        complete_objects: usize,
        /// Bytes from the start of the file up to the end of the last whole record.
        valid_bytes: u64,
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
        path: PathBuf,
        complete_objects: usize,
        offset: u64,
        reason: String,
    },

    #[error("{}: object {object_id} not found", path.display())]
    NotFound { path: PathBuf, object_id: String },

    /// A record handed to the writer contradicts itself (ids, counts, label ranges).
    #[error("object {object_id}: {reason}")]
    InvalidRecord { object_id: String, reason: String },

    #[error("{}: writing MCAP: {source}", path.display())]
    Mcap {
        path: PathBuf,
        #[source]
        source: mcap::McapError,
    },

    #[error("{}: {source}", path.display())]
    Json {
        path: PathBuf,
        #[source]
        source: serde_json::Error,
    },

    #[error("{}: {reason}", path.display())]
    Manifest { path: PathBuf, reason: String },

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

pub type Result<T, E = DatasetError> = std::result::Result<T, E>;
