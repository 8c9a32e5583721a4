//! `manifest.json`: the list of a dataset directory's shards with their checksums and counts.

use crate::reader::{shard_paths, ShardReader};
use crate::writer::{file_name, sha256_file, write_atomic};
use crate::{DatasetError, Result, MANIFEST_FILE};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use uop_proto::farm::v1::{LabelAudit, ShardSummary};
pub use uop_proto::manifest::{ManifestTotals, MANIFEST_FORMAT};

/// The `manifest.json` of a dataset directory: every shard with its counts and checksum.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// [`MANIFEST_FORMAT`] when written by this version.
    pub format: String,
    /// The generator version every shard shares; `None` when shards disagree (see each entry).
    pub generator_version: Option<String>,
    /// The parameter hash every shard shares; `None` when shards disagree.
    pub params_sha256: Option<String>,
    /// Every shard, by file name: each as its writer summarised it (the JSON of a
    /// [`ShardSummary`] is the manifest's entry, field for field).
    pub shards: Vec<ShardSummary>,
    /// Number of shards.
    pub total_shards: u64,
    /// Objects over all shards.
    pub total_objects: u64,
    /// Partial views over all shards.
    pub total_views: u64,
    /// Bytes over all shard files.
    pub total_bytes: u64,
    /// The audits of the shards that have one, summed; absent when none has.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub total_audit: Option<LabelAudit>,
}

impl Manifest {
    /// A manifest over the given shards, sorted by file name so the JSON does not depend on
    /// the order shards finished in.
    pub fn from_shards(mut shards: Vec<ShardSummary>) -> Self {
        shards.sort_by(|a, b| a.file.cmp(&b.file));
        let t = ManifestTotals::of(&shards);
        Manifest {
            format: MANIFEST_FORMAT.into(),
            generator_version: t.generator_version,
            params_sha256: t.params_sha256,
            total_shards: t.total_shards,
            total_objects: t.total_objects,
            total_views: t.total_views,
            total_bytes: t.total_bytes,
            total_audit: t.total_audit,
            shards,
        }
    }

    /// What it says of all its shards together.
    pub fn totals(&self) -> ManifestTotals {
        ManifestTotals {
            generator_version: self.generator_version.clone(),
            params_sha256: self.params_sha256.clone(),
            total_shards: self.total_shards,
            total_objects: self.total_objects,
            total_views: self.total_views,
            total_bytes: self.total_bytes,
            total_audit: self.total_audit,
        }
    }

    /// Builds the manifest from the shards present in `dir`, checksumming each. A shard that is
    /// truncated, damaged or lacks its metadata record is an error naming it: the manifest only
    /// ever lists whole shards.
    pub fn scan(dir: &Path) -> Result<Self> {
        let paths = shard_paths(dir)?;
        let entries: Vec<Result<ShardSummary>> = paths.par_iter().map(|p| scan_one(p)).collect();
        Ok(Self::from_shards(
            entries.into_iter().collect::<Result<Vec<_>>>()?,
        ))
    }

    /// Reads `path`, or `path/manifest.json` when `path` is a directory.
    pub fn load(path: &Path) -> Result<Self> {
        let file = if path.is_dir() {
            path.join(MANIFEST_FILE)
        } else {
            path.to_path_buf()
        };
        let text = std::fs::read(&file).map_err(|e| DatasetError::io(&file, e))?;
        let m: Manifest = serde_json::from_slice(&text).map_err(|source| DatasetError::Json {
            path: file.clone(),
            source,
        })?;
        if m.format != MANIFEST_FORMAT {
            return Err(DatasetError::Manifest {
                path: file,
                reason: format!("unknown manifest format {:?}", m.format),
            });
        }
        Ok(m)
    }

    /// The JSON text written by [`write`](Self::write).
    pub fn to_json(&self) -> String {
        let mut out = Vec::new();
        // Into memory, of entries that are all there: nothing can fail.
        let _ = uop_proto::manifest::write_manifest(
            &mut out,
            &self.totals(),
            self.shards.iter().map(Ok::<_, std::convert::Infallible>),
        );
        String::from_utf8(out).unwrap_or_default()
    }

    /// Writes `dir/manifest.json` atomically; returns its path.
    pub fn write(&self, dir: &Path) -> Result<PathBuf> {
        let path = dir.join(MANIFEST_FILE);
        write_atomic(&path, self.to_json().as_bytes())?;
        Ok(path)
    }

    /// Object id → shard file name. Duplicates across shards keep the first.
    pub fn object_locations(&self) -> BTreeMap<&str, &str> {
        let mut m = BTreeMap::new();
        for s in &self.shards {
            for id in &s.object_ids {
                m.entry(id.as_str()).or_insert(s.file.as_str());
            }
        }
        m
    }
}

fn scan_one(path: &Path) -> Result<ShardSummary> {
    let reader = ShardReader::open(path)?;
    let unusable = |reason: String| DatasetError::Manifest {
        path: path.to_path_buf(),
        reason,
    };
    if let Some(why) = reader.summary_problem() {
        return Err(unusable(format!(
            "not a whole shard ({why}); run `uop dataset verify`"
        )));
    }
    let meta = match (reader.metadata(), reader.metadata_problem()) {
        (Some(m), _) => m.clone(),
        (None, Some(p)) => return Err(unusable(format!("shard metadata unreadable: {p}"))),
        (None, None) => return Err(unusable("shard has no uop.shard metadata record".into())),
    };
    let (sha256, bytes) = sha256_file(path)?;
    Ok(ShardSummary {
        file: file_name(path),
        sha256,
        bytes,
        objects: meta.objects,
        views: meta.views,
        object_ids: meta.object_ids,
        shard_index: meta.shard_index,
        params_sha256: meta.params_sha256,
        generator_version: meta.generator_version,
        audit: meta.audit,
    })
}
