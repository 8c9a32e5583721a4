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

use crate::hull::{
    bbox_diag, convex_hull_2d, signed_distance_to_polygon, tilt_margin_among, ConvexHull, Facet,
    HullGraph,
};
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
    roll_within(
        &RollHull::new(hull),
        None,
        start,
        tilt_rad,
        max_rotation_rad,
        follow,
    )
}

/// The height above the lowest vertex that counts as touching the table.
fn contact_tolerance(hull: &[DVec3]) -> f64 {
    // Coplanar hull vertices differ by f32 rounding (≈ 1e-8 of the size); 1e-7 of the size is
    // "on the table" and far below any real rocking (0.5° over 1 cm is 90 µm).
    bbox_diag(hull) * 1e-7
}

/// The vertices a roll looks at: those at most `WINDOW_BAND · ρ` above the table at the
/// orientation `at` (`ρ` the hull's radius about the centre of mass).
///
/// Why that is enough: turned by θ from `at`, a vertex that was `h` above the lowest one is at
/// least `h − 4 sin(θ/2)·ρ` above the new lowest, so while that stays above the contact
/// tolerance a vertex outside the window is never lowest, never a contact and never a pivot.
/// It may still be the first a pivot brings down; that turn is at least `atan2(h', 2ρ)` for
/// its height `h'` (no vertex is more than `2ρ` beyond a pivot), so a step shorter than that
/// bound over the window's vertices is the step over all of them. A longer step rebuilds the
/// window where the roll is, or, in a fresh window, is taken over every vertex.
struct Window<'w> {
    vertices: std::borrow::Cow<'w, [DVec3]>,
    /// The orientation the heights were measured at.
    at: DQuat,
    /// Whether the window holds every vertex (then every step is exact).
    whole: bool,
}

/// Height of the window above the lowest vertex, as a fraction of the hull's radius.
const WINDOW_BAND: f64 = 0.25;

impl Window<'_> {
    fn build(hull: &[DVec3], at: DQuat, band: f64) -> Self {
        let zmin = hull
            .iter()
            .map(|v| (at * *v).z)
            .fold(f64::INFINITY, f64::min);
        let vertices: Vec<DVec3> = hull
            .iter()
            .copied()
            .filter(|v| (at * *v).z - zmin <= band)
            .collect();
        Self {
            whole: vertices.len() == hull.len(),
            vertices: vertices.into(),
            at,
        }
    }
}

/// The hull a roll needs: its vertices, the contact tolerance, its radius and window band,
/// measured once for every plane of an object.
#[derive(Debug)]
pub struct RollHull<'a> {
    vertices: &'a [DVec3],
    diag: f64,
    tol: f64,
    rho: f64,
    band: f64,
}

impl<'a> RollHull<'a> {
    /// The hull of these vertices (relative to the centre of mass).
    pub fn new(vertices: &'a [DVec3]) -> Self {
        let rho = vertices.iter().map(|v| v.length()).fold(0.0, f64::max);
        let diag = bbox_diag(vertices);
        let tol = contact_tolerance(vertices);
        // A hull too small for a window to mean anything is looked at whole.
        let band = if WINDOW_BAND * rho > 4.0 * tol {
            WINDOW_BAND * rho
        } else {
            f64::INFINITY
        };
        Self {
            vertices,
            diag,
            tol,
            rho,
            band,
        }
    }
}

/// [`roll`] over `hull`, starting from the window `window` (measured at `start`) when given.
/// The result is the roll over every vertex, bit for bit (see [`Window`]).
fn roll_within(
    hull: &RollHull,
    window: Option<&[DVec3]>,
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
    if hull.vertices.is_empty() {
        return not_at_rest;
    }
    let gravity = DVec3::new(tilt_rad.sin(), 0.0, -tilt_rad.cos());
    let win = match window {
        Some(v) => Window {
            whole: v.len() == hull.vertices.len(),
            vertices: v.into(),
            at: start,
        },
        None => Window::build(hull.vertices, start, hull.band),
    };
    SCRATCH.with_borrow_mut(|scratch| {
        let (pts, contacts, arms) = scratch;
        roll_steps(
            hull,
            win,
            start,
            gravity,
            max_rotation_rad,
            follow,
            pts,
            contacts,
            arms,
        )
    })
}

/// Buffers of [`roll_steps`], kept per thread: a plane's verdict is hundreds of short rolls.
type RollScratch = (Vec<DVec3>, Vec<DVec2>, Vec<(f64, f64)>);

thread_local! {
    static SCRATCH: std::cell::RefCell<RollScratch> = const {
        std::cell::RefCell::new((Vec::new(), Vec::new(), Vec::new()))
    };
}

/// The pivots of [`roll_within`].
#[allow(clippy::too_many_arguments)]
fn roll_steps(
    hull: &RollHull,
    mut win: Window,
    start: DQuat,
    gravity: DVec3,
    max_rotation_rad: f64,
    follow: bool,
    pts: &mut Vec<DVec3>,
    contacts: &mut Vec<DVec2>,
    arms: &mut Vec<(f64, f64)>,
) -> Roll {
    let not_at_rest = Roll {
        held: false,
        rotation_deg: None,
        rest_normal: None,
    };
    let tol = hull.tol;
    let mut r = start;
    let mut swept = 0.0;
    let mut pivots = 0;
    while pivots < MAX_PIVOTS {
        // How far the vertices outside the window may have come down since it was measured.
        let lift = if win.whole {
            0.0
        } else {
            4.0 * (turned_rad(r, win.at) / 2.0).sin() * hull.rho
        };
        if !win.whole && hull.band - lift <= 2.0 * tol {
            win = Window::build(hull.vertices, r, hull.band);
            continue;
        }
        pts.clear();
        pts.extend(win.vertices.iter().map(|v| r * *v));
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
        let poly = convex_hull_2d(std::mem::take(contacts));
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
        *contacts = poly;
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
        let mut step = first_to_touch(pts, zmin, tol, pivot, dir, arms);
        if !win.whole {
            // The least turn that could bring a vertex outside the window down.
            let bound = (hull.band - lift - tol).atan2(2.0 * hull.rho);
            // An infinite step (no vertex above the table in the window) is not certified.
            let certified = step < bound * (1.0 - 1e-9);
            if !certified {
                if !follow && bound - turned >= max_rotation_rad + 1e-6 {
                    // Whichever vertex comes down first, this step turns the object past the
                    // allowance, where a roll that does not follow stops.
                    return not_at_rest;
                }
                if win.at != r {
                    win = Window::build(hull.vertices, r, hull.band);
                    continue;
                }
                pts.clear();
                pts.extend(hull.vertices.iter().map(|v| r * *v));
                step = first_to_touch(pts, zmin, tol, pivot, dir, arms);
            }
        }
        if !step.is_finite() {
            return not_at_rest;
        }
        let axis = DVec3::new(-dir.y, dir.x, 0.0);
        r = (DQuat::from_axis_angle(axis, step) * r).normalize();
        swept += step;
        pivots += 1;
        if !follow && turned_rad(r, start) >= max_rotation_rad {
            return not_at_rest;
        }
        if swept > 2.0 * std::f64::consts::TAU {
            return not_at_rest;
        }
    }
    not_at_rest
}

/// The smallest turn `atan2(h, s)` over the vertices above the table (`h > tol`), `s` a vertex's
/// distance beyond the pivot along `dir`: the turn at which the first of them reaches the table.
/// Infinite when none is above it.
///
/// The same value as the minimum of `atan2` over every vertex, with `atan2` evaluated only for
/// the nearest few: the vertex of least angle is found by cross products (exact comparisons of
/// the angles of `(s, h)`, `h > 0`), then the minimum is taken over the `atan2` of every vertex
/// within 1e-9 rad of it, which holds every vertex that rounding could put first.
fn first_to_touch(
    pts: &[DVec3],
    zmin: f64,
    tol: f64,
    pivot: DVec2,
    dir: DVec2,
    arms: &mut Vec<(f64, f64)>,
) -> f64 {
    arms.clear();
    let mut best: Option<(f64, f64)> = None;
    for p in pts {
        let h = p.z - zmin;
        if h > tol {
            let s = dir.dot(DVec2::new(p.x - pivot.x, p.y - pivot.y));
            arms.push((s, h));
            // (s, h) turns less far than (bs, bh) when it lies clockwise of it.
            if best.is_none_or(|(bs, bh)| s * bh - h * bs > 0.0) {
                best = Some((s, h));
            }
        }
    }
    let Some((bs, bh)) = best else {
        return f64::INFINITY;
    };
    let blen2 = bs * bs + bh * bh;
    let mut step = bh.atan2(bs);
    for &(s, h) in arms.iter() {
        // |b||v| sin of the angle by which (s, h) turns further than the best one, against
        // 1e-9 |b||v| (squared, to spare the square roots).
        let c = bs * h - bh * s;
        if c <= 0.0 || c * c <= 1e-18 * blen2 * (s * s + h * h) {
            step = step.min(h.atan2(s));
        }
    }
    step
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

/// The rolls of one plane: the hull and the window of vertices near the table with the plane
/// down, measured once and shared by every azimuth and tilt (a turn about the table normal
/// changes no height).
#[derive(Debug)]
pub struct PlaneRolls<'a> {
    hull: &'a RollHull<'a>,
    window: Vec<DVec3>,
    /// The plane put down without a turn about the table normal.
    down: DQuat,
    /// The lowest height with the plane down (`down`), and the support polygon of the vertices
    /// surely within the contact tolerance of it, in that frame.
    zmin: f64,
    inner: Vec<DVec2>,
    /// How far inside `inner` the gravity line must meet the table to be surely inside the
    /// support polygon a roll computes.
    margin: f64,
}

impl<'a> PlaneRolls<'a> {
    /// The rolls of `hull` set on plane `normal` (object → table, unit).
    pub fn new(hull: &'a RollHull<'a>, normal: DVec3) -> Self {
        Self::with_window(hull, normal, hull.vertices)
    }

    /// The same as [`PlaneRolls::new`], the window taken from `near`: vertices of the hull, in
    /// hull order, among them every one within the window band of the top along `normal`.
    fn with_window(hull: &'a RollHull<'a>, normal: DVec3, near: &[DVec3]) -> Self {
        let top = near
            .iter()
            .map(|v| normal.dot(*v))
            .fold(f64::NEG_INFINITY, f64::max);
        let window: Vec<DVec3> = near
            .iter()
            .copied()
            .filter(|v| top - normal.dot(*v) <= hull.band)
            .collect();
        let down = DQuat::from_rotation_arc(normal, -DVec3::Z);
        let pts: Vec<DVec3> = window.iter().map(|v| down * *v).collect();
        let zmin = pts.iter().map(|p| p.z).fold(f64::INFINITY, f64::min);
        // A turn about the table normal changes heights by rounding alone (1e-17 of the size):
        // the vertices this much inside the tolerance are contacts in every roll of the plane.
        let rounding = 1e-12 * hull.diag;
        let inner = convex_hull_2d(
            pts.iter()
                .filter(|p| p.z - zmin <= hull.tol - rounding)
                .map(|p| DVec2::new(p.x, p.y))
                .collect(),
        );
        Self {
            margin: 1e3 * rounding,
            hull,
            window,
            down,
            zmin,
            inner,
        }
    }

    /// Whether a roll from `start` ends where it starts: the gravity line meets the table
    /// surely inside the support polygon. Then the roll's first look returns, and its result
    /// needs no vertex.
    fn rests_at_start(&self, start: DQuat, tilt_rad: f64) -> bool {
        if self.inner.len() < 3 {
            return false;
        }
        let gravity = DVec3::new(tilt_rad.sin(), 0.0, -tilt_rad.cos());
        let foot = gravity * (self.zmin / gravity.z);
        // The foot in the frame of `down`: undo the turn about the table normal.
        let f = (self.down * start.inverse()) * foot;
        let (dist, _) = signed_distance_to_polygon(&self.inner, DVec2::new(f.x, f.y));
        dist > self.margin
    }

    /// [`roll`] from `start`, an orientation that puts the plane down.
    pub fn roll(&self, start: DQuat, tilt_rad: f64, max_rotation_rad: f64, follow: bool) -> Roll {
        if self.rests_at_start(start, tilt_rad) {
            // What the roll's first look returns, computed the same way.
            let turned = turned_rad(start, start);
            return Roll {
                held: turned < max_rotation_rad,
                rotation_deg: Some(turned.to_degrees()),
                rest_normal: Some(start.inverse() * -DVec3::Z),
            };
        }
        roll_within(
            self.hull,
            Some(&self.window),
            start,
            tilt_rad,
            max_rotation_rad,
            follow,
        )
    }
}

/// Whether the plane holds at `tilt_deg` at every azimuth. The answer does not depend on the
/// order the azimuths are tried in, so the one that failed last (`first`) goes first: a
/// bisection mostly fails where it failed before, after one roll.
fn holds(
    near: &PlaneRolls,
    starts: &[DQuat],
    tilt_deg: f64,
    max_rot: f64,
    first: &mut usize,
) -> bool {
    if tilt_deg <= 0.0 {
        // On a level table the azimuth does not matter.
        return near.roll(starts[0], 0.0, max_rot, false).held;
    }
    let tilt = tilt_deg.to_radians();
    let f = (*first).min(starts.len().saturating_sub(1));
    let order = std::iter::once(f).chain((0..starts.len()).filter(|&i| i != f));
    for i in order {
        if !near.roll(starts[i], tilt, max_rot, false).held {
            *first = i;
            return false;
        }
    }
    true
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
    let rolling = RollHull::new(hull);
    let near = PlaneRolls::new(&rolling, normal);
    // At the configured tilt the worst azimuth is reported: the first that fails (followed to
    // where it rests, or rolls away), else the held one that turned furthest. A roll that comes
    // to rest within the allowance is the same followed or not, so only the first failure is
    // followed, over the whole hull, and the azimuths after it cannot change the report.
    let mut worst: Option<(usize, Roll)> = None;
    let mut first_failure = 0;
    for (i, st) in starts.iter().enumerate() {
        let mut r = near.roll(*st, tilt, max_rot, false);
        if !r.held {
            r = near.roll(*st, tilt, max_rot, true);
        }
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
        if !r.held {
            first_failure = i;
            break;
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
    let mut first = first_failure;
    let margin_deg = if stable && holds(&near, &starts, hi, max_rot, &mut first) {
        hi
    } else if !stable && !holds(&near, &starts, 0.0, max_rot, &mut first) {
        0.0
    } else {
        for _ in 0..BISECTION_STEPS {
            let mid = 0.5 * (lo + hi);
            if holds(&near, &starts, mid, max_rot, &mut first) {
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

/// The hull faces the rolled object holds on at `s.tilt_deg`: for every facet it holds on at
/// every azimuth, the facet it comes to rest on at the weakest one, deduplicated within
/// `merge_deg` (first facet first). `hull` is relative to the centre of mass; `facets` are its
/// facets (normals and a vertex of each).
///
/// A smooth mesh has hundreds of facets and vertices, and each facet looks only at the vertices
/// near it: those within the window band of its plane, found by a search of the hull's edge
/// graph from the facet's vertex (on a convex hull the vertices above any level along a
/// direction are joined by edges among themselves, so the search finds exactly the vertices a
/// scan finds; it looks a little further than the band, past rounding and the facet merge
/// tolerance).
pub fn holding_faces(
    hull: &ConvexHull,
    facets: &[Facet],
    s: &RockingSettings,
    merge_deg: f64,
) -> Vec<DVec3> {
    let azimuths = rocking_azimuths(s.trial_azimuths);
    let (tilt, max_rot) = (s.tilt_deg.to_radians(), s.max_rotation_deg.to_radians());
    let merge_cos = merge_deg.to_radians().cos();
    let rolling = RollHull::new(&hull.vertices);
    let graph = HullGraph::new(hull.vertices.len(), &hull.triangles);
    let searchable = !graph.is_empty() && graph.isolated().is_empty() && rolling.band.is_finite();
    // Past the band: a facet's vertex lies on one of its merged triangles, whose normals differ
    // from the facet's by up to 1e-3 rad, so it may sit that much of the size below the top.
    let slack = 2e-3 * rolling.diag;
    let mut mark = vec![false; hull.vertices.len()];
    let mut queue: Vec<u32> = Vec::new();
    let mut near: Vec<DVec3> = Vec::new();
    let mut faces: Vec<DVec3> = Vec::new();
    for f in facets {
        let n = f.normal;
        let rolls = if searchable && (f.vertex as usize) < hull.vertices.len() {
            let level = n.dot(hull.vertices[f.vertex as usize]) - rolling.band - slack;
            queue.clear();
            queue.push(f.vertex);
            mark[f.vertex as usize] = true;
            let mut head = 0;
            while head < queue.len() {
                let v = queue[head] as usize;
                head += 1;
                for &w in graph.neighbours(v) {
                    if !mark[w as usize] && n.dot(hull.vertices[w as usize]) >= level {
                        mark[w as usize] = true;
                        queue.push(w);
                    }
                }
            }
            queue.sort_unstable();
            near.clear();
            for &v in &queue {
                mark[v as usize] = false;
                near.push(hull.vertices[v as usize]);
            }
            PlaneRolls::with_window(&rolling, n, &near)
        } else {
            near.clear();
            near.extend_from_slice(&hull.vertices);
            PlaneRolls::new(&rolling, n)
        };
        let (_, weakest) = tilt_margin_among(&near, rolling.diag, n, DVec3::ZERO);
        let mut rest = None;
        // The weakest azimuth comes first, so most facets are done after one short roll.
        for (j, az) in azimuths.iter().enumerate() {
            let r = rolls.roll(trial_start(n, weakest, *az), tilt, max_rot, false);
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

    /// Points on a surface of revolution about z: `rings` circles of `segments` points, radius
    /// `profile(t)` at height `t · height` (`t` in `0..=1`), squashed to an ellipse by `squash`
    /// along y and sheared by `lean` along x per unit height so that no symmetry is exact.
    fn revolution(
        segments: usize,
        rings: usize,
        height: f64,
        squash: f64,
        lean: f64,
        profile: impl Fn(f64) -> f64,
    ) -> Vec<DVec3> {
        let mut v = Vec::new();
        for i in 0..=rings {
            let t = i as f64 / rings as f64;
            let r = profile(t);
            let z = t * height;
            for j in 0..segments {
                let a = std::f64::consts::TAU * (j as f64 + 0.37 * t) / segments as f64;
                v.push(DVec3::new(r * a.cos() + lean * z, squash * r * a.sin(), z));
            }
        }
        v
    }

    /// Hull vertices (about a centre of mass off the hull's centroid), triangles and facets of
    /// smooth shapes with hundreds of hull vertices: the kinds the windows and searches are for.
    /// (Before this module left the labeler these were generated meshes; generated shapes are
    /// surfaces of revolution like these.)
    fn smooth_hulls() -> Vec<(String, ConvexHull)> {
        let shapes: Vec<(&str, Vec<DVec3>, DVec3)> = vec![
            (
                "bottle",
                revolution(40, 14, 0.2, 1.0, 0.01, |t| {
                    if t < 0.6 {
                        0.04
                    } else {
                        0.04 - 0.028 * ((t - 0.6) / 0.4).powf(0.7)
                    }
                }),
                DVec3::new(0.002, -0.001, -0.03),
            ),
            (
                "ellipsoid",
                revolution(36, 18, 0.12, 0.7, 0.0, |t| {
                    0.05 * (1.0 - (2.0 * t - 1.0).powi(2)).max(0.0).sqrt() + 1e-3
                }),
                DVec3::new(0.004, 0.002, -0.005),
            ),
            (
                "rounded disk",
                revolution(48, 10, 0.04, 0.9, 0.05, |t| {
                    0.07 + 0.02 * (1.0 - (2.0 * t - 1.0).powi(2)).max(0.0).sqrt()
                }),
                DVec3::new(-0.003, 0.001, 0.002),
            ),
            (
                "cone",
                revolution(44, 8, 0.15, 0.8, 0.12, |t| 0.06 * (1.0 - t) + 0.004),
                DVec3::new(0.001, 0.003, -0.01),
            ),
        ];
        let mut out = Vec::new();
        for (name, points, offset) in shapes {
            let hull = ConvexHull::new(&points).expect("hull");
            assert!(
                hull.vertices.len() >= 150,
                "{name}: {} hull vertices",
                hull.vertices.len()
            );
            let com = hull.solid_centroid().expect("volume") + offset;
            let hull = ConvexHull {
                vertices: hull.vertices.iter().map(|v| *v - com).collect(),
                triangles: hull.triangles.clone(),
                facets: hull
                    .facets
                    .iter()
                    .map(|f| Facet {
                        offset: f.offset - f.normal.dot(com),
                        ..f.clone()
                    })
                    .collect(),
            };
            out.push((name.to_string(), hull));
        }
        out
    }

    /// The roll over every vertex, as the module computed it before windows existed.
    fn roll_over_all(hull: &[DVec3], start: DQuat, tilt: f64, max_rot: f64, follow: bool) -> Roll {
        let mut rolling = RollHull::new(hull);
        rolling.band = f64::INFINITY;
        roll_within(&rolling, Some(hull), start, tilt, max_rot, follow)
    }

    #[test]
    fn windowed_rolls_are_the_rolls_over_every_vertex_bit_for_bit() {
        let mut rolls = 0;
        let mut pivoted = 0;
        for (name, hull) in smooth_hulls() {
            let rolling = RollHull::new(&hull.vertices);
            assert!(rolling.band.is_finite());
            for f in hull.facets.iter().step_by(7).take(40) {
                let (_, weakest) = hull.tilt_margin(f.normal, DVec3::ZERO);
                let plane = PlaneRolls::new(&rolling, f.normal);
                assert!(
                    plane.window.len() < hull.vertices.len(),
                    "{name}: window is everything"
                );
                for az in [0.0, 1.3, 2.9, 4.4] {
                    let start = trial_start(f.normal, weakest, az);
                    for tilt_deg in [0.0, 6.0, 10.0, 12.0, 35.0] {
                        let tilt = f64::to_radians(tilt_deg);
                        for (max_deg, follow) in [(2.0, false), (2.0, true), (180.0, true)] {
                            let max_rot = f64::to_radians(max_deg);
                            let want = roll_over_all(&hull.vertices, start, tilt, max_rot, follow);
                            let got = plane.roll(start, tilt, max_rot, follow);
                            assert_eq!(
                                got, want,
                                "{name}: facet {:?}, azimuth {az}, tilt {tilt_deg}°, allowance \
                                 {max_deg}°, follow {follow}",
                                f.normal
                            );
                            let plain = roll(&hull.vertices, start, tilt, max_rot, follow);
                            assert_eq!(plain, want, "{name}: roll() over its own window");
                            rolls += 1;
                            if want.rotation_deg.is_none_or(|r| r > 1e-6) {
                                pivoted += 1;
                            }
                        }
                    }
                }
            }
        }
        // The comparison covers rolls that pivot, not only objects resting where set down.
        assert!(pivoted * 4 > rolls, "{pivoted} of {rolls} rolls pivoted");
    }

    #[test]
    fn holding_faces_found_by_search_are_those_found_by_a_scan() {
        let settings = RockingSettings {
            tilt_deg: 12.0,
            max_rotation_deg: 2.0,
            trial_azimuths: 5,
        };
        for (name, hull) in smooth_hulls() {
            let searched = holding_faces(&hull, &hull.facets, &settings, 6.0);
            // The scan: every facet's plane from every vertex (an empty edge graph).
            let scan_hull = ConvexHull {
                triangles: Vec::new(),
                ..hull.clone()
            };
            let scanned = holding_faces(&scan_hull, &hull.facets, &settings, 6.0);
            assert_eq!(searched, scanned, "{name}");
        }
    }
}
