//! Labelling the objects of one shard and writing the shard file.

use rayon::prelude::*;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use uop_dataset::{ObjectRecord, ShardInfo, ShardMeta, ShardWriter};
use uop_labeler::{label_bytes, Params};

/// One catalog object with its mesh bytes (or why they could not be had).
pub struct Input {
    pub object_id: String,
    pub rel_path: String,
    pub source: String,
    pub bytes: Result<Vec<u8>, String>,
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Failure {
    pub object_id: String,
    pub rel_path: String,
    pub reason: String,
}

/// Labels every object on the pool's threads. The mesh is named by its catalog path, so the
/// records do not depend on where a worker keeps its files. Returns `None` when cancelled.
pub fn label_objects(
    inputs: &[Input],
    params: &Params,
    pool: &rayon::ThreadPool,
    cancel: &AtomicBool,
) -> Option<(Vec<ObjectRecord>, Vec<Failure>)> {
    let results: Vec<Option<Result<ObjectRecord, Failure>>> = pool.install(|| {
        inputs
            .par_iter()
            .map(|inp| {
                if cancel.load(Ordering::Relaxed) {
                    return None;
                }
                let fail = |reason: String| Failure {
                    object_id: inp.object_id.clone(),
                    rel_path: inp.rel_path.clone(),
                    reason,
                };
                Some(match &inp.bytes {
                    Err(e) => Err(fail(e.clone())),
                    Ok(bytes) => match label_bytes(&inp.rel_path, bytes, params) {
                        Ok(ann) => {
                            let r =
                                uop_labeler::record::to_records(&ann, &inp.object_id, &inp.source);
                            Ok(ObjectRecord {
                                annotation: r.annotation,
                                surface: r.surface,
                                views: r.views,
                            })
                        }
                        Err(e) => Err(fail(e.to_string())),
                    },
                })
            })
            .collect()
    });
    let mut records = Vec::new();
    let mut failures = Vec::new();
    for r in results {
        match r? {
            Ok(rec) => records.push(rec),
            Err(f) => failures.push(f),
        }
    }
    Some((records, failures))
}

/// Writes the records as shard `index` in `dir` (temporary name, fsync, rename).
pub fn write_shard(
    dir: &Path,
    index: u32,
    params_json: &str,
    params_sha256: &str,
    seed: u64,
    records: &[ObjectRecord],
) -> uop_dataset::Result<ShardInfo> {
    let meta = ShardMeta {
        shard_index: index as u64,
        generator_version: uop_labeler::record::GENERATOR_VERSION.to_string(),
        params_json: params_json.to_string(),
        params_sha256: params_sha256.to_string(),
        seed,
    };
    let mut w = ShardWriter::create(dir, &uop_dataset::shard_file_name(index as u64), meta)?;
    for r in records {
        w.write(r)?;
    }
    w.finish()
}
