//! Where an annotation's mesh is on disk. Both the per-object data (`data`) and the category
//! table (`category`) need it; it lives apart so that neither depends on the other for it.

use std::path::{Path, PathBuf};
use uop_dataset::ObjectAnnotation;

/// Where the mesh of `ann` lives under the catalog root.
pub fn mesh_path(meshes_root: &Path, ann: &ObjectAnnotation) -> PathBuf {
    let rel = Path::new(&ann.source_path);
    if rel.is_absolute() {
        rel.to_path_buf()
    } else {
        meshes_root.join(rel)
    }
}
