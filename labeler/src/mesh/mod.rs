//! Triangle meshes: the in-memory type every stage consumes and its validation (from
//! `uop-geometry`, re-exported so that loading and the type are used from one path), and loading.

pub mod load;

pub use load::{load_mesh_bytes, load_mesh_file, MeshFormat};
pub use uop_geometry::mesh::*;
