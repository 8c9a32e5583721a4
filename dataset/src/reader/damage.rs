//! What a read found wrong, kept as it is found and turned into one [`DatasetError`] when the
//! read ends, so a damaged shard still gives back everything whole before the error.

use crate::{DatasetError, Topic};
use std::path::PathBuf;

/// Something wrong found while reading, before it is turned into the final error.
#[derive(Debug, Clone)]
pub(crate) enum Damage {
    /// Bytes at `offset` are wrong (a CRC mismatch, a malformed record, an undecodable message).
    Corrupt { offset: u64, reason: String },
    /// The file ends early: the bytes before `offset` are whole, the rest is missing.
    Cut { offset: u64, reason: String },
    /// The data section ends whole at `offset` but the summary after it cannot be used.
    /// `file_cut` tells a file cut inside the summary (no footer) from a damaged summary.
    Summary {
        offset: u64,
        file_cut: bool,
        reason: String,
    },
}

impl Damage {
    /// Wrong bytes at `offset`.
    pub(crate) fn corrupt(offset: u64, reason: impl Into<String>) -> Self {
        Damage::Corrupt {
            offset,
            reason: reason.into(),
        }
    }

    /// A `topic` message at `offset` that does not decode.
    pub(crate) fn undecodable(offset: u64, topic: Topic, e: &prost::DecodeError) -> Self {
        Damage::corrupt(
            offset,
            format!("{} message does not decode: {e}", topic.name()),
        )
    }

    /// Where the damage is (for a cut, where the readable bytes end).
    pub(crate) fn offset(&self) -> u64 {
        match self {
            Damage::Corrupt { offset, .. }
            | Damage::Cut { offset, .. }
            | Damage::Summary { offset, .. } => *offset,
        }
    }

    /// Whether the file is shorter than it was written, rather than wrong at full length.
    pub(crate) fn is_cut(&self) -> bool {
        matches!(
            self,
            Damage::Cut { .. } | Damage::Summary { file_cut: true, .. }
        )
    }

    /// The reason as the error shows it.
    fn reason(&self) -> String {
        match self {
            Damage::Corrupt { reason, .. } | Damage::Cut { reason, .. } => reason.clone(),
            Damage::Summary { reason, .. } => format!("summary: {reason}"),
        }
    }
}

/// The error to report for `damage` after a read of the shard at `path` (`file_bytes` long)
/// that produced `complete` records, with `incomplete` partial objects left over; `None` when
/// nothing was wrong.
pub(crate) fn into_error(
    mut damage: Vec<Damage>,
    path: PathBuf,
    file_bytes: u64,
    complete: usize,
    incomplete: usize,
) -> Option<DatasetError> {
    if let Some(i) = damage.iter().position(Damage::is_cut) {
        let cut = damage.remove(i);
        // A damaged summary behind a cut says nothing the cut does not.
        let mut detail: Vec<String> = damage
            .iter()
            .filter(|d| !matches!(d, Damage::Summary { .. }))
            .map(|d| format!("{} (byte {})", d.reason(), d.offset()))
            .collect();
        if incomplete > 0 {
            detail.push(format!("{incomplete} incomplete object(s) dropped"));
        }
        return Some(DatasetError::Truncated {
            path,
            complete_objects: complete,
            valid_bytes: cut.offset(),
            file_bytes,
            detail: detail.join("; "),
        });
    }
    let first = damage.first()?;
    let mut reason = first.reason();
    if damage.len() > 1 {
        reason.push_str(&format!(" (and {} more problem(s))", damage.len() - 1));
    }
    Some(DatasetError::Corrupt {
        path,
        complete_objects: complete,
        offset: first.offset(),
        reason,
    })
}
