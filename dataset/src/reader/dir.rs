//! Directory helpers: the shards of a directory, and reading many shards in parallel.

use super::ShardReader;
use crate::{DatasetError, ObjectAnnotation, Result};
use rayon::prelude::*;
use std::path::{Path, PathBuf};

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
    /// The shard file.
    pub path: PathBuf,
    /// Everything whole that was read from it.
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
