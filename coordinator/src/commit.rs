//! Verified commits: a completion is checked against the object actually stored before the
//! shard is marked done, and the manifest is written from the committed records.
//!
//! The coordinator does not know how to reach the output (a directory, an object store); the
//! program that runs it supplies a [`CommitStore`] that does.

use crate::catalog::CatalogEntry;
use uop_proto::farm::v1::{ObjectFailure, ShardSummary};

/// What the output holds under a shard's name, as cheaply as it can be told.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StoredObject {
    /// Its size in bytes.
    pub bytes: u64,
    /// SHA-256 (hex) of its bytes, where the store can compute it cheaply (a directory).
    pub sha256: Option<String>,
    /// The object store's ETag, from a HEAD request.
    pub etag: Option<String>,
}

/// Why the output gives no [`StoredObject`] for a name.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum StatError {
    /// Nothing is stored under the name (no such file, no such key): a worker that reported it
    /// published somewhere else.
    #[error("{0}")]
    Missing(String),
    /// The store could not say (unreadable, refused, unreachable).
    #[error("{0}")]
    Unreadable(String),
}

/// The output as the coordinator sees it.
#[tonic::async_trait]
pub trait CommitStore: Send + Sync {
    /// The file name of shard `shard` in the output.
    fn shard_name(&self, shard: u32) -> String;
    /// Where `name` is, as workers report it (a path or an object-store URL).
    fn location(&self, name: &str) -> String;
    /// What is stored under `name`, or whether it is missing or unreadable.
    async fn stat(&self, name: &str) -> Result<StoredObject, StatError>;
    /// Writes the record of a finished run into the output: its failures (`failures.json`),
    /// its dataset card, and last its manifest (a copy of the local file `record.manifest`,
    /// which the caller removes afterwards), which marks the record whole; returns where the
    /// manifest went.
    async fn write_record(&self, record: RunRecord) -> Result<String, ManifestError>;
}

/// What a finished run leaves beside its shards, from the coordinator's committed state.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RunRecord {
    /// The manifest of every committed shard as its writer summarised it, written to a local
    /// file (the output gets a copy of it: see [`CommitStore::write_record`]).
    pub manifest: ManifestFile,
    /// The failed objects of the committed shards.
    pub failures: Vec<ObjectFailure>,
    /// How many objects failed, by kind's name.
    pub failures_by_kind: std::collections::BTreeMap<String, u64>,
    /// The shards out of the run, with their objects.
    pub quarantined: Vec<QuarantinedShard>,
    /// Labelled objects per source.
    pub sources: std::collections::BTreeMap<String, u64>,
    /// The job's labelling parameters, as JSON.
    pub params_json: String,
    /// The job's seed.
    pub seed: u64,
}

/// A run's `manifest.json`, written beside the coordinator's state: a million shards make
/// about a gigabyte of it, more than memory should hold at once.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ManifestFile {
    /// Where it is.
    pub path: std::path::PathBuf,
    /// Its size.
    pub bytes: u64,
    /// What it says of the shards together (the dataset card's figures).
    pub totals: uop_proto::manifest::ManifestTotals,
}

/// A shard out of the run (it failed too often): its objects, which no shard holds, and the
/// errors of its attempts.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct QuarantinedShard {
    /// Its index.
    pub shard: u32,
    /// The objects it was to hold.
    pub objects: Vec<CatalogEntry>,
    /// What each failed attempt said.
    pub errors: Vec<String>,
}

/// The manifest could not be written: the output's own error, as it said it.
#[derive(Debug, thiserror::Error)]
#[error(transparent)]
pub struct ManifestError(pub Box<dyn std::error::Error + Send + Sync>);

/// How a completion disagrees with what is stored under the shard's name.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CommitMismatch {
    /// The summary describes another shard than the one completed (its index or file name).
    #[error("the summary is of shard {reported_index} ({reported_file:?}), not of shard {shard} ({expected_file})")]
    Shard {
        /// The shard completed.
        shard: u32,
        /// Its file name in the output.
        expected_file: String,
        /// The summary's shard index.
        reported_index: u64,
        /// The summary's file name.
        reported_file: String,
    },
    /// The stored object's size is not the completion's.
    #[error("{location} holds {stored} bytes, the completion says {reported}")]
    Size {
        /// The shard's location.
        location: String,
        /// Bytes stored.
        stored: u64,
        /// Bytes the completion reports.
        reported: u64,
    },
    /// The stored object's SHA-256 is not the completion's.
    #[error("{location} has SHA-256 {stored}, the completion says {reported}")]
    Sha256 {
        /// The shard's location.
        location: String,
        /// The stored object's SHA-256.
        stored: String,
        /// The completion's.
        reported: String,
    },
    /// The stored object's ETag is not the completion's.
    #[error("{location} has ETag {stored}, the completion says {reported:?}")]
    Etag {
        /// The shard's location.
        location: String,
        /// The stored object's ETag.
        stored: String,
        /// The completion's.
        reported: String,
    },
    /// The store can give neither checksum, so nothing can be checked.
    #[error("{location}: the store gives neither a checksum nor an ETag")]
    NoChecksum {
        /// The shard's location.
        location: String,
    },
}

/// The shard a completion must describe: its index, its file name and its location in the
/// job's output.
#[derive(Debug, Clone, Copy)]
pub struct Expected<'a> {
    /// The shard's index.
    pub shard: u32,
    /// Its file name in the output.
    pub file: &'a str,
    /// Where it is in the output, as workers report it.
    pub location: &'a str,
}

/// Why a completion (the writer's `summary`, the `etag` the worker got when publishing) does
/// not describe what is stored, or `Ok` when it does: the summary is the shard's own, the
/// sizes agree, and the SHA-256 (a directory) or ETag (an object store) matches. A store that
/// can give neither checksum is refused rather than trusted. The reported location is checked
/// by the caller, which treats a mismatch there as the worker's fault.
pub fn check(
    summary: &ShardSummary,
    etag: &str,
    expected: &Expected<'_>,
    stored: &StoredObject,
) -> Result<(), CommitMismatch> {
    let location = || expected.location.to_string();
    if summary.shard_index != expected.shard as u64 || summary.file != expected.file {
        return Err(CommitMismatch::Shard {
            shard: expected.shard,
            expected_file: expected.file.to_string(),
            reported_index: summary.shard_index,
            reported_file: summary.file.clone(),
        });
    }
    if stored.bytes != summary.bytes {
        return Err(CommitMismatch::Size {
            location: location(),
            stored: stored.bytes,
            reported: summary.bytes,
        });
    }
    match (&stored.sha256, &stored.etag) {
        (Some(sha), _) if *sha != summary.sha256 => Err(CommitMismatch::Sha256 {
            location: location(),
            stored: sha.clone(),
            reported: summary.sha256.clone(),
        }),
        (Some(_), _) => Ok(()),
        (None, Some(stored_etag)) if stored_etag != etag => Err(CommitMismatch::Etag {
            location: location(),
            stored: stored_etag.clone(),
            reported: etag.to_string(),
        }),
        (None, Some(_)) => Ok(()),
        (None, None) => Err(CommitMismatch::NoChecksum {
            location: location(),
        }),
    }
}

/// An output that holds nothing, for tests of the service and the server.
#[cfg(test)]
pub(crate) struct Nowhere;

#[cfg(test)]
#[tonic::async_trait]
impl CommitStore for Nowhere {
    fn shard_name(&self, shard: u32) -> String {
        format!("shard-{shard}")
    }
    fn location(&self, name: &str) -> String {
        name.to_string()
    }
    async fn stat(&self, name: &str) -> Result<StoredObject, StatError> {
        Err(StatError::Missing(format!("{name}: not here")))
    }
    async fn write_record(&self, _: RunRecord) -> Result<String, ManifestError> {
        Err(ManifestError("not here".into()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn summary() -> ShardSummary {
        ShardSummary {
            file: "shard-00001.mcap".into(),
            sha256: "ab".into(),
            bytes: 10,
            objects: 2,
            shard_index: 1,
            generator_version: "g".into(),
            ..Default::default()
        }
    }

    const EXPECTED: Expected<'static> = Expected {
        shard: 1,
        file: "shard-00001.mcap",
        location: "/out/shard-00001.mcap",
    };

    #[test]
    fn completions_must_match_the_stored_object() {
        let dir = |bytes, sha: &str| StoredObject {
            bytes,
            sha256: Some(sha.into()),
            etag: None,
        };
        check(&summary(), "", &EXPECTED, &dir(10, "ab")).unwrap();
        let e = check(&summary(), "", &EXPECTED, &dir(11, "ab")).unwrap_err();
        assert!(matches!(
            e,
            CommitMismatch::Size {
                stored: 11,
                reported: 10,
                ..
            }
        ));
        assert!(e.to_string().contains("11 bytes"), "{e}");
        let e = check(&summary(), "", &EXPECTED, &dir(10, "cd")).unwrap_err();
        assert!(e.to_string().contains("SHA-256 cd"), "{e}");
        let other = Expected {
            shard: 2,
            file: "shard-00002.mcap",
            location: "/out/shard-00002.mcap",
        };
        assert!(matches!(
            check(&summary(), "", &other, &dir(10, "ab")),
            Err(CommitMismatch::Shard {
                reported_index: 1,
                ..
            })
        ));
        let s3 = |etag: Option<&str>| StoredObject {
            bytes: 10,
            sha256: None,
            etag: etag.map(String::from),
        };
        check(&summary(), "\"e1\"", &EXPECTED, &s3(Some("\"e1\""))).unwrap();
        assert!(matches!(
            check(&summary(), "\"e1\"", &EXPECTED, &s3(Some("\"e2\""))),
            Err(CommitMismatch::Etag { .. })
        ));
        assert!(matches!(
            check(&summary(), "\"e1\"", &EXPECTED, &s3(None)),
            Err(CommitMismatch::NoChecksum { .. })
        ));
    }
}
