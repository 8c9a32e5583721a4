//! Loading meshes from files or memory: format detection and dispatch to the per-format
//! parsers. Every loaded mesh goes through [`Mesh::validate`], so every bad input ends in a
//! typed [`MeshError`] naming the file.

use crate::formats;
use std::path::Path;
use uop_geometry::mesh::{Mesh, MeshError};

/// Largest mesh file read into memory (2 GiB): room for any binary file within the
/// vertex/triangle limits (a binary STL at the triangle limit is 500 MB) and for large ASCII
/// files, while a mistaken multi-gigabyte path is refused before it is read.
pub const MAX_FILE_BYTES: u64 = 2 << 30;

/// The mesh file formats the loader reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MeshFormat {
    /// Wavefront OBJ (`o`/`g` groups become parts).
    Obj,
    /// PLY, ASCII or binary.
    Ply,
    /// STL, ASCII or binary.
    Stl,
    /// Object File Format.
    Off,
    /// glTF 2.0, `.gltf` with embedded buffers or binary `.glb` (primitives become parts).
    Gltf,
}

impl MeshFormat {
    /// The format a file extension (without the dot, any case) stands for: one for each of
    /// [`uop_proto::MESH_EXTENSIONS`], the list the catalog scans for.
    pub fn from_extension(ext: &str) -> Option<Self> {
        match ext.to_ascii_lowercase().as_str() {
            "obj" => Some(Self::Obj),
            "ply" => Some(Self::Ply),
            "stl" => Some(Self::Stl),
            "off" => Some(Self::Off),
            "gltf" | "glb" => Some(Self::Gltf),
            _ => None,
        }
    }

    /// The format of a path's extension, if it has a known one.
    pub fn from_path(path: &Path) -> Option<Self> {
        path.extension()
            .and_then(|e| e.to_str())
            .and_then(Self::from_extension)
    }

    /// Guesses the format from the content, for names without a known extension.
    pub fn sniff(bytes: &[u8]) -> Option<Self> {
        if bytes.starts_with(b"glTF") {
            return Some(Self::Gltf);
        }
        if bytes.starts_with(b"ply\n") || bytes.starts_with(b"ply\r\n") {
            return Some(Self::Ply);
        }
        let first_word = bytes
            .trim_ascii_start()
            .split(|b| b.is_ascii_whitespace())
            .next()
            .and_then(|w| std::str::from_utf8(w).ok());
        if first_word.is_some_and(formats::off::is_header_keyword) {
            return Some(Self::Off);
        }
        if formats::stl::exact_binary_count(bytes).is_some() || bytes.starts_with(b"solid") {
            return Some(Self::Stl);
        }
        if formats::gltf::looks_like_json(bytes) {
            return Some(Self::Gltf);
        }
        if looks_like_obj(bytes) {
            return Some(Self::Obj);
        }
        None
    }

    /// Human-readable name, as used in error messages.
    pub fn name(self) -> &'static str {
        match self {
            Self::Obj => "OBJ",
            Self::Ply => "PLY",
            Self::Stl => "STL",
            Self::Off => "OFF",
            Self::Gltf => "glTF",
        }
    }
}

/// OBJ has no magic: accept text whose first statements include a vertex (`v x y z`).
fn looks_like_obj(bytes: &[u8]) -> bool {
    let head = &bytes[..bytes.len().min(64 * 1024)];
    head.split(|&b| b == b'\n')
        .map(|l| l.trim_ascii_start())
        .any(|l| l.starts_with(b"v ") || l.starts_with(b"v\t"))
}

/// Loads a mesh file; the format comes from the extension, else from the content.
/// External glTF buffers are resolved relative to the file's directory.
pub fn load_mesh_file(path: &Path) -> Result<Mesh, MeshError> {
    let name = path.display().to_string();
    let io_error = |source| MeshError::Io {
        path: name.clone(),
        source,
    };
    let size = std::fs::metadata(path).map_err(io_error)?.len();
    if size > MAX_FILE_BYTES {
        return Err(MeshError::TooLarge {
            path: name,
            what: format!("file of {size} bytes (limit {MAX_FILE_BYTES})"),
        });
    }
    let bytes = std::fs::read(path).map_err(io_error)?;
    load(&name, &bytes, Some(path.parent().unwrap_or(Path::new("."))))
}

/// Loads a mesh from memory. `name` is used for the format (by its extension, else the
/// content decides) and in errors. A glTF that refers to external buffer files cannot be
/// loaded this way; use [`load_mesh_file`].
pub fn load_mesh_bytes(name: &str, bytes: &[u8]) -> Result<Mesh, MeshError> {
    load(name, bytes, None)
}

fn load(name: &str, bytes: &[u8], base_dir: Option<&Path>) -> Result<Mesh, MeshError> {
    let format = MeshFormat::from_path(Path::new(name))
        .or_else(|| MeshFormat::sniff(bytes))
        .ok_or_else(|| MeshError::UnsupportedFormat {
            path: name.to_string(),
        })?;
    // Uniform answer for every format, rather than each parser's idea of an empty file.
    if bytes.is_empty() {
        return Err(MeshError::NoFaces {
            path: name.to_string(),
        });
    }
    let mesh = match format {
        MeshFormat::Obj => formats::obj::parse(name, bytes),
        MeshFormat::Ply => formats::ply::parse(name, bytes),
        MeshFormat::Stl => formats::stl::parse(name, bytes),
        MeshFormat::Off => formats::off::parse(name, bytes),
        MeshFormat::Gltf => formats::gltf::parse(name, bytes, base_dir),
    }?;
    mesh.validate(name)
}

#[cfg(test)]
mod tests {
    use super::MeshFormat;

    #[test]
    fn every_catalog_extension_has_a_format() {
        for ext in uop_proto::MESH_EXTENSIONS {
            assert!(MeshFormat::from_extension(ext).is_some(), "{ext}");
            assert!(
                MeshFormat::from_extension(&ext.to_ascii_uppercase()).is_some(),
                "{ext}"
            );
        }
        assert_eq!(MeshFormat::from_extension("mcap"), None);
    }
}
