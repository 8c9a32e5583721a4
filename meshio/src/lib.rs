//! uop-meshio: mesh files read into the validated [`uop_geometry::Mesh`] every stage consumes.
//!
//! [`load_mesh_file`] and [`load_mesh_bytes`] detect the format by extension ([`MeshFormat`]),
//! parse it with a well-kept crate per format and validate the result, so every bad input ends
//! in a typed [`uop_geometry::MeshError`] naming the file, never a panic.

// The parsers are an implementation detail of loading: only `load` dispatches to them.
mod formats;
pub mod load;

pub use load::{load_mesh_bytes, load_mesh_file, MeshFormat, MAX_FILE_BYTES};
