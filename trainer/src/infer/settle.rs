//! The resting step: where the object comes to rest when it is set down on the network's plane.
//!
//! The network picks which side of the object goes down; the plane RANSAC fits to the points it
//! marks is a noisy estimate of that side. In simulation the object is turned so that the fitted
//! normal points down and let go; it then rocks onto whatever it really rests on, and every degree
//! of that rocking counts against the placement (success is less than 10° of accumulated
//! rotation). A body on a flat table touches it only at its convex hull, so the cloud's hull, with
//! its solid centroid standing in for the centre of mass, says where that rocking ends: the
//! quasi-static roll ([`uop_geometry::rocking::roll`]) follows it, and the facet it ends
//! on is the normal to place on. Only geometry runs here, no physics engine.

use glam::{DQuat, DVec3};
use uop_geometry::hull::ConvexHull;
use uop_geometry::rocking::roll;

use super::rotation_onto_gravity;

/// The hull of one cloud, ready to have planes rested on it.
#[derive(Debug, Clone)]
pub struct RestingHull {
    /// Hull vertices relative to the hull's solid centroid.
    vertices: Vec<DVec3>,
}

impl RestingHull {
    /// The hull of `points`; `None` when they span no volume (flat or too few), where there is
    /// nothing to rest on and the fitted plane stands.
    pub fn of(points: &[DVec3]) -> Option<RestingHull> {
        let hull = ConvexHull::new(points).ok()?;
        let com = hull.solid_centroid()?;
        Some(RestingHull {
            vertices: hull.vertices.iter().map(|v| *v - com).collect(),
        })
    }

    /// The outward normal of the facet the object comes to rest on when set down with `normal`
    /// pointing down on a level table; `None` when the roll does not come to rest (it rolls
    /// away, as a sphere does), in which case the fitted plane stands.
    pub fn rest(&self, normal: DVec3) -> Option<DVec3> {
        let n = normal.try_normalize()?;
        let start: DQuat = rotation_onto_gravity(n);
        // `follow`: roll on to the final resting facet, however far that is.
        roll(&self.vertices, start, 0.0, std::f64::consts::PI, true)
            .rest_normal
            .and_then(DVec3::try_normalize)
    }
}

/// The normal a plane fitted with `fitted` is placed on: where it comes to rest on `hull`, or
/// `fitted` itself without a hull or when the roll does not come to rest.
pub fn placement_normal(hull: Option<&RestingHull>, fitted: DVec3) -> DVec3 {
    hull.and_then(|h| h.rest(fitted)).unwrap_or(fitted)
}
