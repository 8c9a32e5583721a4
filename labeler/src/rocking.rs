//! The rocking-aware analytic verdict: the object, set on one of its planes on a tilted table,
//! rolled quasi-statically over its convex hull until it rests or has turned too far.
//!
//! The single-facet margin `atan(d/h)` (see [`ConvexHull::tilt_margin`]) asks whether the gravity
//! line through the centre of mass stays inside the one facet the object stands on. Meshes made of
//! overlapping parts have near-coplanar facets a fraction of a millimetre apart; an object whose
//! centre of mass projects just outside one of them rocks a fraction of a degree onto the next and
//! holds there, which the simulation sees and the single-facet margin does not. This module follows
//! that rocking: while the gravity line misses the support polygon, the object pivots about the
//! nearest point of the polygon until the next hull vertex touches the table; it holds when it comes
//! to rest having turned less than the same allowance the tilt trials use
//! (`tilt_max_rotation_deg`). It uses nothing but the hull and the centre of mass, so it is an
//! independent check of the simulated verdict. Sliding is not modelled: friction is a property of
//! the table, the same for every plane.
//!
//! [`ConvexHull::tilt_margin`]: crate::hull::ConvexHull::tilt_margin

use crate::hull::{bbox_diag, convex_hull_2d, signed_distance_to_polygon, ConvexHull};
use glam::{DQuat, DVec2, DVec3};

/// Azimuths evenly spaced from the plane's weakest direction at which every plane is rolled, on
/// top of the azimuths the simulated tilt trials use.
pub const ROCKING_AZIMUTHS: usize = 16;

/// Pivots after which a roll that has not come to rest counts as rolling away.
const MAX_PIVOTS: usize = 512;

/// Bisection steps for the margin: 80° / 2^14 < 0.005°.
const BISECTION_STEPS: usize = 14;

/// The largest tilt the margin search tries, degrees.
const MAX_TILT_DEG: f64 = 89.0;

/// How one quasi-static roll ended.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Roll {
    /// It came to rest having turned less than the allowance.
    pub held: bool,
    /// Total rotation from the start until it came to rest, degrees; `None` when it did not come
    /// to rest (it rolled away, or the roll stopped at the allowance without following on).
    pub rotation_deg: Option<f64>,
    /// Outward normal (object → table, object frame) of the hull facet it came to rest on;
    /// `None` when it did not come to rest.
    pub rest_normal: Option<DVec3>,
}

/// Rolls the hull (vertices relative to the centre of mass) from orientation `start` (object frame
/// → table frame, table normal +z) on a table tilted by `tilt_rad` that slopes down towards +x.
/// The roll stops as soon as the object has turned `max_rotation_rad` or more, unless `follow`
/// is set, in which case it goes on to where the object finally rests (or rolls away).
pub fn roll(
    hull: &[DVec3],
    start: DQuat,
    tilt_rad: f64,
    max_rotation_rad: f64,
    follow: bool,
) -> Roll {
    let not_at_rest = Roll {
        held: false,
        rotation_deg: None,
        rest_normal: None,
    };
    if hull.is_empty() {
        return not_at_rest;
    }
    // Coplanar hull vertices differ by f32 rounding (≈ 1e-8 of the size); 1e-7 of the size is
    // "on the table" and far below any real rocking (0.5° over 1 cm is 90 µm).
    let tol = bbox_diag(hull) * 1e-7;
    let gravity = DVec3::new(tilt_rad.sin(), 0.0, -tilt_rad.cos());
    let mut r = start;
    let mut swept = 0.0;
    let mut pts: Vec<DVec3> = Vec::with_capacity(hull.len());
    let mut contacts: Vec<DVec2> = Vec::new();
    for _ in 0..MAX_PIVOTS {
        pts.clear();
        pts.extend(hull.iter().map(|v| r * *v));
        let zmin = pts.iter().map(|p| p.z).fold(f64::INFINITY, f64::min);
        // Where the gravity line through the centre of mass (the origin) meets the table.
        let foot = gravity * (zmin / gravity.z);
        let foot = DVec2::new(foot.x, foot.y);
        contacts.clear();
        contacts.extend(
            pts.iter()
                .filter(|p| p.z - zmin <= tol)
                .map(|p| DVec2::new(p.x, p.y)),
        );
        let poly = convex_hull_2d(std::mem::take(&mut contacts));
        let turned = turned_rad(r, start);
        let pivot = match poly.len() {
            0 => return not_at_rest,
            1 => poly[0],
            2 => nearest_on_segment(poly[0], poly[1], foot),
            _ => {
                let (dist, nearest) = signed_distance_to_polygon(&poly, foot);
                if dist > 0.0 {
                    return Roll {
                        held: turned < max_rotation_rad,
                        rotation_deg: Some(turned.to_degrees()),
                        rest_normal: Some(r.inverse() * -DVec3::Z),
                    };
                }
                nearest
            }
        };
        contacts = poly;
        // The object tips over the pivot towards the foot of the gravity line.
        let mut dir = foot - pivot;
        if dir.length() <= tol * 1e-3 {
            // Balanced exactly over an edge or a vertex: it falls downhill (away from the
            // segment, when it stands on one).
            dir = match contacts.as_slice() {
                [a, b] => {
                    let e = (*b - *a).normalize_or_zero();
                    let d = DVec2::X - e * e.dot(DVec2::X);
                    if d.length() > 1e-9 {
                        d
                    } else {
                        e.perp()
                    }
                }
                _ => DVec2::X,
            };
        }
        let dir = dir.normalize();
        // Turned by α about the horizontal axis z × dir through the pivot, a vertex at height h
        // and distance s beyond the pivot (along dir) is at h·cos α − s·sin α: it reaches the
        // table at α = atan2(h, s). The first to reach it stops the pivot.
        let mut step = f64::INFINITY;
        for p in &pts {
            let h = p.z - zmin;
            if h > tol {
                let s = dir.dot(DVec2::new(p.x - pivot.x, p.y - pivot.y));
                step = step.min(h.atan2(s));
            }
        }
        if !step.is_finite() {
            return not_at_rest;
        }
        let axis = DVec3::new(-dir.y, dir.x, 0.0);
        r = (DQuat::from_axis_angle(axis, step) * r).normalize();
        swept += step;
        if !follow && turned_rad(r, start) >= max_rotation_rad {
            return not_at_rest;
        }
        if swept > 2.0 * std::f64::consts::TAU {
            return not_at_rest;
        }
    }
    not_at_rest
}

/// The angle of `r · start⁻¹`, radians: how far the object turned, as the tilt trials measure it.
fn turned_rad(r: DQuat, start: DQuat) -> f64 {
    // atan2 rather than acos(w): exact for the tiny turns that matter here.
    let q = r * start.inverse();
    2.0 * q.xyz().length().atan2(q.w.abs())
}

fn nearest_on_segment(a: DVec2, b: DVec2, p: DVec2) -> DVec2 {
    let ab = b - a;
    let t = ((p - a).dot(ab) / ab.length_squared()).clamp(0.0, 1.0);
    a + ab * t
}

/// The starting orientation of a tilt trial: plane `normal` onto the table (−z), then turned about
/// the table normal so that the plane's `weakest` direction points `azimuth_rad` from downhill
/// (+x). The simulated trials start from exactly these orientations.
pub fn trial_start(normal: DVec3, weakest: DVec3, azimuth_rad: f64) -> DQuat {
    let r0 = DQuat::from_rotation_arc(normal, -DVec3::Z);
    let w = r0 * weakest;
    DQuat::from_rotation_z(azimuth_rad - w.y.atan2(w.x)) * r0
}

/// The azimuths (radians from the weakest direction, ascending) the rocking analysis rolls a
/// plane at: [`ROCKING_AZIMUTHS`] evenly spaced ones and the `trial_azimuths` of the simulated
/// trials.
pub fn rocking_azimuths(trial_azimuths: usize) -> Vec<f64> {
    let tau = std::f64::consts::TAU;
    let mut az: Vec<f64> = (0..ROCKING_AZIMUTHS)
        .map(|j| tau * j as f64 / ROCKING_AZIMUTHS as f64)
        .chain((0..trial_azimuths.max(1)).map(|j| tau * j as f64 / trial_azimuths.max(1) as f64))
        .collect();
    az.sort_by(f64::total_cmp);
    az.dedup_by(|a, b| (*a - *b).abs() < 1e-9);
    az
}

/// The rocking-aware verdict on one plane.
#[derive(Debug, Clone, PartialEq)]
pub struct RockingVerdict {
    /// Whether the plane holds on the table tilted by the configured angle at every azimuth.
    pub stable: bool,
    /// The largest tilt at which it holds at every azimuth, degrees, by bisection; 0 when it does
    /// not hold even on a level table.
    pub margin_deg: f64,
    /// The azimuth (degrees from the weakest direction) that turned it furthest at the configured
    /// tilt: the first one where it failed, or the one with the largest rotation when it held.
    pub azimuth_deg: f64,
    /// Total rotation at that azimuth until it came to rest, degrees (past the allowance when it
    /// failed); `None` when it rolls away.
    pub rotation_deg: Option<f64>,
    /// Outward normal (object frame) of the facet it finally rests on at that azimuth; `None`
    /// when it rolls away.
    pub rest_normal: Option<DVec3>,
}

/// What a verdict needs besides the geometry: the table tilt, the rotation allowance and the
/// number of azimuths of the simulated trials (all from the labelling parameters).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RockingSettings {
    /// Table tilt, degrees.
    pub tilt_deg: f64,
    /// Rotation allowance, degrees: the trials' `tilt_max_rotation_deg`.
    pub max_rotation_deg: f64,
    /// Azimuths of the simulated trials (`tilt_azimuths + 1`).
    pub trial_azimuths: usize,
}

/// Whether the plane holds at `tilt_deg` at every azimuth (stops at the first that fails).
fn holds(hull: &[DVec3], starts: &[DQuat], tilt_deg: f64, max_rot: f64) -> bool {
    if tilt_deg <= 0.0 {
        // On a level table the azimuth does not matter.
        return roll(hull, starts[0], 0.0, max_rot, false).held;
    }
    starts
        .iter()
        .all(|s| roll(hull, *s, tilt_deg.to_radians(), max_rot, false).held)
}

/// The rocking-aware verdict for resting on plane `normal` (object → table, unit) with the
/// weakest direction `weakest` (unit, in the plane), `hull` relative to the centre of mass.
pub fn rocking_verdict(
    hull: &[DVec3],
    normal: DVec3,
    weakest: DVec3,
    s: &RockingSettings,
) -> RockingVerdict {
    let azimuths = rocking_azimuths(s.trial_azimuths);
    let starts: Vec<DQuat> = azimuths
        .iter()
        .map(|a| trial_start(normal, weakest, *a))
        .collect();
    let max_rot = s.max_rotation_deg.to_radians();
    let tilt = s.tilt_deg.to_radians();
    // At the configured tilt, follow every azimuth to its rest to report the worst one.
    let mut worst: Option<(usize, Roll)> = None;
    for (i, st) in starts.iter().enumerate() {
        let r = roll(hull, *st, tilt, max_rot, true);
        let worse = match &worst {
            None => true,
            Some((_, w)) if w.held && !r.held => true,
            Some((_, w)) if w.held == r.held && r.held => {
                r.rotation_deg.unwrap_or(f64::INFINITY) > w.rotation_deg.unwrap_or(f64::INFINITY)
            }
            _ => false,
        };
        if worse {
            worst = Some((i, r));
        }
    }
    let stable = worst.as_ref().is_some_and(|(_, r)| r.held);
    // Bisect on the side of the configured tilt the verdict puts the margin, so the margin and
    // the verdict agree.
    let (mut lo, mut hi) = if stable {
        (s.tilt_deg, MAX_TILT_DEG)
    } else {
        (0.0, s.tilt_deg)
    };
    let margin_deg = if stable && holds(hull, &starts, hi, max_rot) {
        hi
    } else if !stable && !holds(hull, &starts, 0.0, max_rot) {
        0.0
    } else {
        for _ in 0..BISECTION_STEPS {
            let mid = 0.5 * (lo + hi);
            if holds(hull, &starts, mid, max_rot) {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        lo
    };
    let (i, r) = worst.unwrap_or((
        0,
        Roll {
            held: false,
            rotation_deg: None,
            rest_normal: None,
        },
    ));
    RockingVerdict {
        stable,
        margin_deg,
        azimuth_deg: azimuths.get(i).copied().unwrap_or(0.0).to_degrees(),
        rotation_deg: r.rotation_deg,
        rest_normal: r.rest_normal,
    }
}

/// The hull faces the rolled object holds on at `s.tilt_deg`: for every facet normal it holds on
/// at every azimuth, the facet it comes to rest on at the weakest one, deduplicated within
/// `merge_deg` (first facet first). `hull` is relative to the centre of mass.
pub fn holding_faces(
    hull: &ConvexHull,
    facet_normals: &[DVec3],
    s: &RockingSettings,
    merge_deg: f64,
) -> Vec<DVec3> {
    let azimuths = rocking_azimuths(s.trial_azimuths);
    let (tilt, max_rot) = (s.tilt_deg.to_radians(), s.max_rotation_deg.to_radians());
    let merge_cos = merge_deg.to_radians().cos();
    let mut faces: Vec<DVec3> = Vec::new();
    for n in facet_normals {
        let (_, weakest) = hull.tilt_margin(*n, DVec3::ZERO);
        let mut rest = None;
        // The weakest azimuth comes first, so most facets are done after one short roll.
        for (j, az) in azimuths.iter().enumerate() {
            let r = roll(
                &hull.vertices,
                trial_start(*n, weakest, *az),
                tilt,
                max_rot,
                false,
            );
            if !r.held {
                rest = None;
                break;
            }
            if j == 0 {
                rest = r.rest_normal;
            }
        }
        if let Some(f) = rest {
            if !faces.iter().any(|g| g.dot(f) > merge_cos) {
                faces.push(f);
            }
        }
    }
    faces
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn azimuths_include_the_trials() {
        let az = rocking_azimuths(5);
        assert_eq!(az.len(), 20);
        assert!(az.iter().any(|a| (a.to_degrees() - 72.0).abs() < 1e-9));
        assert!(az.windows(2).all(|w| w[0] < w[1]));
    }

    #[test]
    fn a_cube_on_a_level_table_rests_without_turning() {
        let mut v = Vec::new();
        for i in 0..8 {
            v.push(DVec3::new(
                if i & 1 == 0 { -0.05 } else { 0.05 },
                if i & 2 == 0 { -0.05 } else { 0.05 },
                if i & 4 == 0 { -0.05 } else { 0.05 },
            ));
        }
        let r = roll(&v, DQuat::IDENTITY, 0.0, 2f64.to_radians(), false);
        assert!(r.held);
        assert!(r.rotation_deg.unwrap() < 1e-9);
        // Tilted 50° it tips over the downhill edge onto the next face, 90° away.
        let r = roll(
            &v,
            DQuat::IDENTITY,
            50f64.to_radians(),
            2f64.to_radians(),
            true,
        );
        assert!(!r.held);
        assert!(
            r.rotation_deg.is_none(),
            "a cube on a 50° slope keeps tumbling: {r:?}"
        );
        let r = roll(
            &v,
            DQuat::IDENTITY,
            50f64.to_radians(),
            2f64.to_radians(),
            false,
        );
        assert!(!r.held && r.rest_normal.is_none());
    }
}
