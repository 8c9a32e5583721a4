//! uop-geometry: what the project knows about a shape without simulating it, apart from the
//! physics as parry is apart from rapier.
//!
//! - [`mesh`]: the triangle mesh every stage consumes, and its validation;
//! - [`hull`]: the convex hull (parry's), its planar facets, support polygons and the single-facet
//!   tilt margin;
//! - [`mass`]: mass properties at uniform density, with the policy for open and overlapping shells;
//! - [`rocking`]: the quasi-static roll of a hull on a tilted table and the rocking-aware verdict.
//!
//! The trainer (resting predicted planes on a cloud's hull) and the evaluation's hull-based
//! baseline use this crate without linking rapier; the labeler's physics collides with the same
//! hulls.
pub mod hull;
pub mod mass;
pub mod mesh;
pub mod rocking;

pub use hull::{ConvexHull, HullError};
pub use mass::{mass_properties, MassProps, MassSource};
pub use mesh::{Mesh, MeshError};
