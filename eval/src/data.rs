//! The evaluation's view of a dataset: objects with their clouds, their meshes, categories.

use crate::category::Categories;
use crate::EvalError;
use sha2::{Digest, Sha256};
use std::collections::BTreeMap;
use std::path::Path;
use uop_dataset::{ObjectAnnotation, ObjectRecord};
use uop_labeler::{Params, PreparedObject};

pub use crate::source::mesh_path;

/// The labelling parameters recorded in the annotation.
pub fn params_of(ann: &ObjectAnnotation) -> Result<Params, EvalError> {
    serde_json::from_str(&ann.params_json).map_err(|e| EvalError::Object {
        object_id: ann.object_id.clone(),
        reason: format!("its labelling parameters do not parse: {e}"),
    })
}

/// The bytes of the annotation's mesh under `meshes_root`, refused when the file is missing,
/// when the annotation records no SHA-256, or when the file's is not the one recorded.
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
    // Without a recorded checksum nothing says this is the mesh that was labelled, and a
    // different mesh would put the physics out of the clouds' frame without any other sign.
    if ann.mesh_sha256.is_empty() {
        return Err(EvalError::NoChecksum {
            object_id: ann.object_id.clone(),
            path,
        });
    }
    let found = hex::encode(Sha256::digest(&bytes));
    if found != ann.mesh_sha256 {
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

/// Source and category (see [`crate::category`]) of every object in a dataset directory, from
/// the annotations and the synth manifests under the catalog root `meshes_root`.
pub fn catalogue(
    dir: &Path,
    meshes_root: &Path,
) -> Result<BTreeMap<String, (String, String)>, EvalError> {
    let mut categories = Categories::new(meshes_root);
    let mut out = BTreeMap::new();
    for shard in uop_dataset::read_annotations_dir(dir)? {
        if let Some(e) = shard.error {
            return Err(e.into());
        }
        for a in shard.items {
            let cat = categories.of(&a)?;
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
    fn a_mesh_is_refused_without_a_recorded_checksum_or_with_another() {
        let tmp = tempfile::tempdir().unwrap();
        let bytes = b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n";
        std::fs::write(tmp.path().join("tri.obj"), bytes).unwrap();
        let mut ann = ObjectAnnotation {
            object_id: "tri".into(),
            source: "meshes".into(),
            source_path: "tri.obj".into(),
            ..Default::default()
        };
        let err = read_checked_mesh(tmp.path(), &ann).unwrap_err();
        assert!(matches!(err, EvalError::NoChecksum { .. }), "{err}");
        assert!(err.to_string().contains("no SHA-256"), "{err}");
        ann.mesh_sha256 = "00".repeat(32);
        let err = read_checked_mesh(tmp.path(), &ann).unwrap_err();
        assert!(matches!(err, EvalError::MeshChanged { .. }), "{err}");
        ann.mesh_sha256 = hex::encode(Sha256::digest(bytes));
        assert_eq!(read_checked_mesh(tmp.path(), &ann).unwrap(), bytes);
    }
}
