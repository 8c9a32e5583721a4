//! What counts as a mesh file: the one list the farm's catalog scan, `uop label`'s directory
//! scan and the labeler's format dispatch agree on.

use std::path::Path;

/// File extensions (lower case, no dot) of the mesh formats the labeler reads: OBJ, PLY, STL,
/// OFF, glTF (text and binary).
pub const MESH_EXTENSIONS: [&str; 6] = ["obj", "ply", "stl", "off", "gltf", "glb"];

/// Whether `path` has a mesh file extension (any case).
pub fn is_mesh(path: &Path) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| MESH_EXTENSIONS.contains(&e.to_ascii_lowercase().as_str()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn extensions_match_in_any_case() {
        assert!(is_mesh(Path::new("a/b.OBJ")));
        assert!(is_mesh(Path::new("scene.glb")));
        assert!(!is_mesh(Path::new("notes.txt")));
        assert!(!is_mesh(Path::new("obj")));
    }
}
