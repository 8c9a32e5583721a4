//! Categories of objects for the seen / unseen split, taken from what was stored when the mesh
//! was made or labelled, never from the shape of a file name.
//!
//! - A generated mesh belongs to the shape kind recorded for its file in the `synth.json`
//!   manifest that `uop synth` writes beside the meshes (`mug`, `box`, …).
//! - Any other mesh belongs to the first folder below its source folder in the annotation's
//!   `source_path` (`pybullet_data/random_urdfs/000/000.obj` → `random_urdfs`), or to its
//!   `source` when it sits directly in it.
//!
//! The annotation itself records no category or shape kind, so the manifest is the only stored
//! source of a generated mesh's kind.

use crate::source::mesh_path;
use crate::EvalError;
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use uop_dataset::ObjectAnnotation;

/// Name of the manifest `uop synth` writes into its output directory.
pub const SYNTH_MANIFEST: &str = "synth.json";

/// The `generator` field of a manifest written by `uop synth`.
const SYNTH_GENERATOR: &str = "uop-labeler synth";

/// The parts of `synth.json` the categories need.
#[derive(Deserialize)]
struct Manifest {
    generator: String,
    objects: Vec<ManifestObject>,
}

#[derive(Deserialize)]
struct ManifestObject {
    file: String,
    kind: String,
}

/// Resolves categories under one catalog root, reading each folder's manifest once.
#[derive(Debug, Clone)]
pub struct Categories {
    meshes_root: PathBuf,
    /// Per mesh folder: file name → shape kind (empty without a synth manifest).
    kinds: BTreeMap<PathBuf, BTreeMap<String, String>>,
}

impl Categories {
    /// Categories of the meshes under `meshes_root` (the catalog root the annotations' mesh
    /// paths are relative to).
    pub fn new(meshes_root: impl Into<PathBuf>) -> Self {
        Categories {
            meshes_root: meshes_root.into(),
            kinds: BTreeMap::new(),
        }
    }

    /// The category of the object `ann` describes. Fails only on a manifest that cannot be
    /// read or parsed; a folder without one falls back to the folder rule.
    pub fn of(&mut self, ann: &ObjectAnnotation) -> Result<String, EvalError> {
        let path = mesh_path(&self.meshes_root, ann);
        if let (Some(dir), Some(file)) = (path.parent(), path.file_name().and_then(|f| f.to_str()))
        {
            if !self.kinds.contains_key(dir) {
                let kinds = read_manifest(dir)?;
                self.kinds.insert(dir.to_path_buf(), kinds);
            }
            if let Some(kind) = self.kinds.get(dir).and_then(|k| k.get(file)) {
                return Ok(kind.clone());
            }
        }
        Ok(folder_category(&ann.source, &ann.source_path))
    }
}

/// File name → shape kind from the synth manifest in `dir`; empty when there is none (or the
/// `synth.json` there was written by something else).
fn read_manifest(dir: &Path) -> Result<BTreeMap<String, String>, EvalError> {
    let path = dir.join(SYNTH_MANIFEST);
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(BTreeMap::new()),
        Err(e) => return Err(EvalError::io(path, e)),
    };
    let manifest: Manifest = serde_json::from_str(&text).map_err(|e| EvalError::Manifest {
        path: path.clone(),
        reason: e.to_string(),
    })?;
    if manifest.generator != SYNTH_GENERATOR {
        return Ok(BTreeMap::new());
    }
    Ok(manifest
        .objects
        .into_iter()
        .map(|o| (o.file, o.kind))
        .collect())
}

/// The category of a mesh that no synth manifest lists: the first folder below its source
/// folder in `source_path`, or `source` when the mesh sits directly in it.
pub fn folder_category(source: &str, source_path: &str) -> String {
    let parts: Vec<&str> = source_path.split('/').collect();
    match parts.iter().position(|p| *p == source) {
        Some(i) if i + 2 < parts.len() => parts[i + 1].to_string(),
        _ => source.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ann(source: &str, source_path: &str) -> ObjectAnnotation {
        ObjectAnnotation {
            object_id: "x".into(),
            source: source.into(),
            source_path: source_path.into(),
            ..Default::default()
        }
    }

    #[test]
    fn collected_meshes_belong_to_their_folder() {
        assert_eq!(
            folder_category("pybullet_data", "pybullet_data/random_urdfs/000/000.obj"),
            "random_urdfs"
        );
        assert_eq!(folder_category("ycb", "ycb/mug.obj"), "ycb");
        assert_eq!(folder_category("meshes", "000042_mug.obj"), "meshes");
    }

    #[test]
    fn generated_meshes_belong_to_the_kind_their_manifest_records() {
        let tmp = tempfile::tempdir().unwrap();
        let synth = tmp.path().join("synth");
        uop_synth::write_dataset(&synth, 3, 0).unwrap();
        let manifest: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(synth.join(SYNTH_MANIFEST)).unwrap())
                .unwrap();
        let mut cats = Categories::new(tmp.path());
        for o in manifest["objects"].as_array().unwrap() {
            let file = o["file"].as_str().unwrap();
            let a = ann("synth", &format!("synth/{file}"));
            assert_eq!(cats.of(&a).unwrap(), o["kind"].as_str().unwrap());
        }
        // A file the manifest does not list, with a name that looks generated: the folder rule.
        let other = ann("synth", "synth/000099_mug.obj");
        assert_eq!(cats.of(&other).unwrap(), "synth");
        // Without the manifest, a generated name alone says nothing.
        let bare = tempfile::tempdir().unwrap();
        let mut cats = Categories::new(bare.path());
        assert_eq!(cats.of(&ann("meshes", "000001_mug.obj")).unwrap(), "meshes");
    }

    #[test]
    fn a_broken_manifest_is_an_error() {
        let tmp = tempfile::tempdir().unwrap();
        std::fs::write(tmp.path().join(SYNTH_MANIFEST), "{ not json").unwrap();
        let mut cats = Categories::new(tmp.path());
        let err = cats.of(&ann("meshes", "000001_mug.obj")).unwrap_err();
        assert!(matches!(err, EvalError::Manifest { .. }), "{err}");
        assert!(err.to_string().contains(SYNTH_MANIFEST), "{err}");
    }
}
