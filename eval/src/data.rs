//! The evaluation's view of a dataset: objects with their clouds, their meshes, categories.

use crate::EvalError;
use sha2::{Digest, Sha256};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use uop_dataset::{ObjectAnnotation, ObjectRecord};
use uop_labeler::synth::ShapeKind;
use uop_labeler::{Params, PreparedObject};

/// The category of an object, for the seen / unseen split.
///
/// - a generated mesh named `NNNNNN_kind.obj` (what `uop synth` writes) belongs to its shape
///   kind (`mug`, `box`, …);
/// - any other mesh to the first folder below its source folder (`pybullet_data/random_urdfs/
///   000/000.obj` → `random_urdfs`), or to its source when it sits directly in it.
pub fn category_of(source: &str, source_path: &str) -> String {
    let path = Path::new(source_path);
    if let Some(stem) = path.file_stem().and_then(|s| s.to_str()) {
        if let Some((digits, kind)) = stem.split_once('_') {
            if !digits.is_empty()
                && digits.bytes().all(|b| b.is_ascii_digit())
                && ShapeKind::from_name(kind).is_some()
            {
                return kind.to_string();
            }
        }
    }
    let parts: Vec<&str> = source_path.split('/').collect();
    match parts.iter().position(|p| *p == source) {
        Some(i) if i + 2 < parts.len() => parts[i + 1].to_string(),
        _ => source.to_string(),
    }
}

/// Where the mesh of `ann` lives under the catalog root.
pub fn mesh_path(meshes_root: &Path, ann: &ObjectAnnotation) -> PathBuf {
    let rel = Path::new(&ann.source_path);
    if rel.is_absolute() {
        rel.to_path_buf()
    } else {
        meshes_root.join(rel)
    }
}

/// The labelling parameters recorded in the annotation.
pub fn params_of(ann: &ObjectAnnotation) -> Result<Params, EvalError> {
    serde_json::from_str(&ann.params_json).map_err(|e| EvalError::Object {
        object_id: ann.object_id.clone(),
        reason: format!("its labelling parameters do not parse: {e}"),
    })
}

/// The bytes of the annotation's mesh under `meshes_root`, refused when the file is missing or
/// its SHA-256 is not the one the annotation recorded.
pub fn read_checked_mesh(meshes_root: &Path, ann: &ObjectAnnotation) -> Result<Vec<u8>, EvalError> {
    let path = mesh_path(meshes_root, ann);
    let bytes = match std::fs::read(&path) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Err(EvalError::MeshMissing {
                object_id: ann.object_id.clone(),
                path,
            })
        }
        Err(e) => return Err(EvalError::io(path, e)),
    };
    let found = hex::encode(Sha256::digest(&bytes));
    if !ann.mesh_sha256.is_empty() && found != ann.mesh_sha256 {
        return Err(EvalError::MeshChanged {
            object_id: ann.object_id.clone(),
            path,
            expected: ann.mesh_sha256.clone(),
            found,
        });
    }
    Ok(bytes)
}

/// Loads the mesh that was labelled, checks it is the same file (SHA-256) and normalises it as
/// the labeler did, checking that the result lands in the frame of the clouds (same scale and
/// bounding-box centre as recorded).
pub fn prepare(meshes_root: &Path, ann: &ObjectAnnotation) -> Result<PreparedObject, EvalError> {
    let bytes = read_checked_mesh(meshes_root, ann)?;
    let object = |reason: String| EvalError::Object {
        object_id: ann.object_id.clone(),
        reason,
    };
    let params = params_of(ann)?;
    let mesh = uop_labeler::mesh::load_mesh_bytes(&ann.source_path, &bytes)
        .map_err(|e| object(e.to_string()))?;
    let prepared = uop_labeler::prepare_object(&ann.source_path, &mesh, &params)
        .map_err(|e| object(e.to_string()))?;
    let same = |a: f64, b: f64| (a - b).abs() <= 1e-9 * a.abs().max(b.abs()).max(1e-300);
    let centre = prepared.centre.to_array();
    if !same(prepared.scale, ann.scale)
        || ann.bbox_center.len() != 3
        || (0..3)
            .any(|k| (centre[k] - ann.bbox_center[k]).abs() > 1e-9 * prepared.size / prepared.scale)
    {
        return Err(object(format!(
            "normalising the mesh gives scale {} and centre {:?}, the annotation records {} and {:?}",
            prepared.scale, centre, ann.scale, ann.bbox_center
        )));
    }
    Ok(prepared)
}

/// Points of a flat `x y z` array.
pub fn points(flat: &[f32]) -> Vec<[f32; 3]> {
    flat.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect()
}

/// Source and category of every object in a dataset directory, from the annotations alone.
pub fn catalogue(dir: &Path) -> Result<BTreeMap<String, (String, String)>, EvalError> {
    let mut out = BTreeMap::new();
    for shard in uop_dataset::read_annotations_dir(dir)? {
        if let Some(e) = shard.error {
            return Err(e.into());
        }
        for a in shard.items {
            let cat = category_of(&a.source, &a.source_path);
            out.insert(a.object_id, (a.source, cat));
        }
    }
    Ok(out)
}

/// Every object of one shard, failing on a damaged shard.
pub fn read_shard(path: &Path) -> Result<Vec<ObjectRecord>, EvalError> {
    let reader = uop_dataset::ShardReader::open(path)?;
    Ok(reader.read_objects().into_result()?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn categories_of_generated_and_collected_meshes() {
        assert_eq!(category_of("meshes", "000042_mug.obj"), "mug");
        assert_eq!(category_of("synth", "synth/000007_l_block.obj"), "l_block");
        assert_eq!(
            category_of("pybullet_data", "pybullet_data/random_urdfs/000/000.obj"),
            "random_urdfs"
        );
        assert_eq!(category_of("ycb", "ycb/mug.obj"), "ycb");
        // A name that merely looks generated is not a shape kind.
        assert_eq!(category_of("misc", "misc/000001_teapot.obj"), "misc");
    }
}
