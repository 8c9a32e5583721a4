//! Triangle meshes: the in-memory type every stage consumes and its validation (`uop-geometry`),
//! and loading them from files (`uop-meshio`), re-exported so that both are used from one path.

pub use uop_geometry::mesh::*;
pub use uop_meshio::{load, load_mesh_bytes, load_mesh_file, MeshFormat};
