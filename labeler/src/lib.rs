//! uop-labeler: physics-verified stable placement planes for arbitrary meshes.
pub mod annotate;
pub mod audit;
pub mod budget;
pub mod cluster;
pub mod encode;
pub mod mesh;
pub mod params;
pub mod physics;
pub mod support;
pub mod views;

// Geometry lives in `uop-geometry`; these paths stay so that users of the labeler find it where
// they did.
pub use uop_geometry::{hull, mass, rocking};

pub use annotate::{
    label_bytes, label_file, label_mesh, prepare_object, Annotation, LabelError, PreparedObject,
    StageTimes,
};
pub use mesh::{Mesh, MeshError};
pub use params::Params;
