//! Everyday objects: revolved vessels and furniture made of boxes. All stand on z = 0,
//! centred on the z axis.

use super::primitives::{box_between, compound, lathe, prism, stitch, translate, Station};
use serde::{Deserialize, Serialize};
use std::f64::consts::{FRAC_PI_2, PI};
use uop_geometry::mesh::Mesh;

/// A thick-walled open bowl: elliptical outer and inner walls joined by a flat rim.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BowlParams {
    /// Outer radius at the rim.
    pub rim_radius: f64,
    /// Outer height from the foot to the rim.
    pub height: f64,
    /// Wall, floor and rim thickness.
    pub wall: f64,
    /// Radius of the flat bottom (or outer radius of the foot ring).
    pub base_radius: f64,
    /// Height of a foot ring of width `wall` under the floor; 0 gives a flat bottom.
    pub foot_height: f64,
    /// Segments around the axis.
    pub n_seg: usize,
    /// Segments along each wall's quarter-ellipse.
    pub n_arc: usize,
}

impl Default for BowlParams {
    fn default() -> Self {
        Self {
            rim_radius: 0.08,
            height: 0.045,
            wall: 0.005,
            base_radius: 0.035,
            foot_height: 0.004,
            n_seg: 48,
            n_arc: 12,
        }
    }
}

pub(crate) fn bowl_profile(p: &BowlParams) -> Vec<[f64; 2]> {
    let (rr, h, w, rb, f) = (p.rim_radius, p.height, p.wall, p.base_radius, p.foot_height);
    assert!(w > 0.0 && f >= 0.0 && p.n_arc >= 1);
    assert!(
        rb > w && rb + w < rr,
        "base must fit inside the rim with walls to spare"
    );
    assert!(h > w + f, "the bowl must be deeper than its floor");
    let m = p.n_arc;
    // (sin, cos) of the quarter-ellipse parameter, exact at both ends so the rim is flat.
    let quarter = |k: usize| -> (f64, f64) {
        if k == 0 {
            (0.0, 1.0)
        } else if k == m {
            (1.0, 0.0)
        } else {
            let t = FRAC_PI_2 * k as f64 / m as f64;
            (t.sin(), t.cos())
        }
    };
    let mut prof = Vec::with_capacity(2 * m + 6);
    if f > 0.0 {
        prof.extend([[0.0, f], [rb - w, f], [rb - w, 0.0]]);
    } else {
        prof.push([0.0, 0.0]);
    }
    // Outer and inner walls share the ellipse centre (rb, h) with semi-axes reduced by the
    // wall, so the inner surface lies strictly inside the outer one.
    for k in 0..=m {
        let (s, c) = quarter(k);
        prof.push([rb + (rr - rb) * s, h - h * c]);
    }
    for k in (0..=m).rev() {
        let (s, c) = quarter(k);
        prof.push([rb + (rr - w - rb) * s, h - (h - w - f) * c]);
    }
    prof.push([0.0, f + w]);
    prof
}

/// A thick-walled open bowl, one closed part (a solid of revolution whose profile has an
/// inner and an outer surface joined at the rim).
pub fn bowl(p: &BowlParams) -> Mesh {
    lathe(&bowl_profile(p), p.n_seg)
}

/// A cylindrical mug: hollow body open at the top plus a C-shaped torus-segment handle on
/// +x as a second closed part whose capped ends are buried in the wall.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MugParams {
    /// Outer radius of the body.
    pub radius: f64,
    /// Height of the body.
    pub height: f64,
    /// Side wall thickness.
    pub wall: f64,
    /// Floor thickness.
    pub floor: f64,
    /// Radius of the handle's centre-line arc.
    pub handle_radius: f64,
    /// Radius of the handle's tube.
    pub handle_tube: f64,
    /// How far the arc centre sits outside the body wall; larger opens the C further.
    pub handle_offset: f64,
    /// Height of the arc centre.
    pub handle_z: f64,
    /// Segments around the axis.
    pub n_seg: usize,
    /// Segments along the handle arc.
    pub n_handle: usize,
    /// Segments around the handle tube.
    pub n_tube: usize,
}

impl Default for MugParams {
    fn default() -> Self {
        Self {
            radius: 0.04,
            height: 0.095,
            wall: 0.004,
            floor: 0.007,
            handle_radius: 0.03,
            handle_tube: 0.005,
            handle_offset: 0.008,
            handle_z: 0.05,
            n_seg: 48,
            n_handle: 16,
            n_tube: 12,
        }
    }
}

/// Outer bottom centre → outer wall → rim → inner wall → inner floor → axis.
pub(crate) fn mug_profile(p: &MugParams) -> Vec<[f64; 2]> {
    let (r, h, w, f) = (p.radius, p.height, p.wall, p.floor);
    assert!(w > 0.0 && w < r && f > 0.0 && f < h);
    vec![
        [0.0, 0.0],
        [r, 0.0],
        [r, h],
        [r - w, h],
        [r - w, f],
        [0.0, f],
    ]
}

/// A mug: a lathed cup whose handle, a torus segment, ends inside the wall.
pub fn mug(p: &MugParams) -> Mesh {
    let body = lathe(&mug_profile(p), p.n_seg);
    let (a, off) = (p.handle_radius, p.handle_offset);
    assert!(p.handle_tube > 0.0 && p.handle_tube < a && off >= 0.0);
    // Both handle ends land mid-wall: solve centre.x + a·cos φ = radius - wall/2.
    let cos_end = -(p.wall / 2.0 + off) / a;
    assert!(cos_end > -1.0, "handle arc too small to reach the wall");
    let phi = cos_end.acos();
    let centre = [p.radius + off, 0.0, p.handle_z];
    let handle = torus_segment(centre, a, p.handle_tube, -phi, phi, p.n_handle, p.n_tube);
    compound(vec![body, handle])
}

/// A tube of radius `minor` along the arc `centre + major·(cos φ, 0, sin φ)` in the
/// xz-plane for φ in `phi0..phi1`, closed by flat caps at both ends.
pub(crate) fn torus_segment(
    centre: [f64; 3],
    major: f64,
    minor: f64,
    phi0: f64,
    phi1: f64,
    n_arc: usize,
    n_minor: usize,
) -> Mesh {
    assert!(n_arc >= 1 && n_minor >= 3 && phi1 > phi0);
    let circle = super::primitives::unit_circle(n_minor);
    let point = |phi: f64, off: f64, y: f64| {
        let (c, s) = (phi.cos(), phi.sin());
        [
            centre[0] + (major + off) * c,
            centre[1] + y,
            centre[2] + (major + off) * s,
        ]
    };
    let mut stations = vec![Station::Pole(point(phi0, 0.0, 0.0))];
    for k in 0..=n_arc {
        let phi = phi0 + (phi1 - phi0) * k as f64 / n_arc as f64;
        // Ring direction (u toward +y) crossed with the arc direction points outward.
        stations.push(Station::Ring(
            circle
                .iter()
                .map(|&(c, s)| point(phi, minor * c, minor * s))
                .collect(),
        ));
    }
    stations.push(Station::Pole(point(phi1, 0.0, 0.0)));
    stitch(&stations, false)
}

/// A bottle: body, shoulder and neck as one closed revolved profile, optionally with a
/// recessed base (punt) and a screw cap as a second part overlapping the neck's top.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BottleParams {
    /// Radius of the body.
    pub body_radius: f64,
    /// Height of the straight body.
    pub body_height: f64,
    /// Height of the cosine-blended shoulder from body to neck radius.
    pub shoulder_height: f64,
    /// Radius of the neck.
    pub neck_radius: f64,
    /// Height of the neck.
    pub neck_height: f64,
    /// 45° chamfer at the bottom edge; 0 for a sharp edge.
    pub base_chamfer: f64,
    /// Depth of the conical punt in the base; 0 for a flat base.
    pub punt_depth: f64,
    /// Radius of the punt; the bottle stands on the ring outside it.
    pub punt_radius: f64,
    /// Height of the cap; 0 for no cap.
    pub cap_height: f64,
    /// Radius of the cap.
    pub cap_radius: f64,
    /// Segments around the axis.
    pub n_seg: usize,
    /// Segments along the shoulder.
    pub n_shoulder: usize,
}

impl Default for BottleParams {
    fn default() -> Self {
        Self {
            body_radius: 0.035,
            body_height: 0.14,
            shoulder_height: 0.04,
            neck_radius: 0.013,
            neck_height: 0.04,
            base_chamfer: 0.002,
            punt_depth: 0.0,
            punt_radius: 0.0,
            cap_height: 0.018,
            cap_radius: 0.015,
            n_seg: 48,
            n_shoulder: 8,
        }
    }
}

impl BottleParams {
    /// Top of the neck.
    pub fn neck_top(&self) -> f64 {
        self.body_height + self.shoulder_height + self.neck_height
    }
}

pub(crate) fn bottle_profile(p: &BottleParams) -> Vec<[f64; 2]> {
    let (r, c, rn) = (p.body_radius, p.base_chamfer, p.neck_radius);
    assert!(rn > 0.0 && rn < r && c >= 0.0 && c < r && c < p.body_height);
    assert!(p.shoulder_height > 0.0 && p.neck_height > 0.0 && p.n_shoulder >= 1);
    let mut prof = Vec::new();
    if p.punt_depth > 0.0 {
        assert!(p.punt_radius > 0.0 && p.punt_radius < r - c);
        assert!(p.punt_depth < p.body_height);
        const PUNT_SEGMENTS: usize = 4;
        prof.push([0.0, p.punt_depth]);
        for k in 1..PUNT_SEGMENTS {
            let s = k as f64 / PUNT_SEGMENTS as f64;
            prof.push([
                p.punt_radius * s,
                p.punt_depth * (1.0 + (PI * s).cos()) / 2.0,
            ]);
        }
        prof.push([p.punt_radius, 0.0]);
    } else {
        prof.push([0.0, 0.0]);
    }
    if c > 0.0 {
        prof.push([r - c, 0.0]);
        prof.push([r, c]);
    } else {
        prof.push([r, 0.0]);
    }
    prof.push([r, p.body_height]);
    let m = p.n_shoulder;
    for k in 1..m {
        let s = k as f64 / m as f64;
        prof.push([
            rn + (r - rn) * (1.0 + (PI * s).cos()) / 2.0,
            p.body_height + p.shoulder_height * s,
        ]);
    }
    let top = p.neck_top();
    prof.push([rn, p.body_height + p.shoulder_height]);
    prof.push([rn, top]);
    prof.push([0.0, top]);
    prof
}

/// A bottle: a closed surface of revolution (body, cosine shoulder, neck) with an optional
/// cap that overlaps the neck.
pub fn bottle(p: &BottleParams) -> Mesh {
    let body = lathe(&bottle_profile(p), p.n_seg);
    if p.cap_height <= 0.0 {
        return body;
    }
    assert!(p.cap_radius > p.neck_radius);
    // The cap sits 60% over the neck so it overlaps the glass like a real screw cap.
    let ch = p.cap_height;
    let cap = translate(
        prism(p.n_seg, p.cap_radius, ch),
        [0.0, 0.0, p.neck_top() - 0.1 * ch],
    );
    compound(vec![body, cap])
}

/// Table of `top_x × top_y` with four square legs flush with the corners.
///
/// Five parts: the top (z from `height - top_thickness` to `height`) and four legs of
/// `leg_width × leg_width` from the floor up to touch the top's underside.
pub fn table(top_x: f64, top_y: f64, top_thickness: f64, height: f64, leg_width: f64) -> Mesh {
    table_with_inset(top_x, top_y, top_thickness, height, leg_width, 0.0)
}

/// [`table`] with the legs moved `leg_inset` in from the edges on both axes.
pub fn table_with_inset(
    top_x: f64,
    top_y: f64,
    top_thickness: f64,
    height: f64,
    leg_width: f64,
    leg_inset: f64,
) -> Mesh {
    assert!(top_thickness > 0.0 && top_thickness < height && leg_width > 0.0);
    assert!(
        2.0 * (leg_inset + leg_width) < top_x.min(top_y),
        "legs would overlap"
    );
    let under = height - top_thickness;
    let mut parts = vec![box_between(
        [-top_x / 2.0, -top_y / 2.0, under],
        [top_x / 2.0, top_y / 2.0, height],
    )];
    parts.extend(corner_legs(top_x, top_y, leg_width, leg_inset, under));
    compound(parts)
}

/// Legs in the order (-x,-y), (+x,-y), (-x,+y), (+x,+y).
fn corner_legs(sx: f64, sy: f64, w: f64, inset: f64, height: f64) -> Vec<Mesh> {
    let mut legs = Vec::with_capacity(4);
    for &ys in &[-1.0, 1.0] {
        for &xs in &[-1.0, 1.0] {
            let outer = [xs * (sx / 2.0 - inset), ys * (sy / 2.0 - inset)];
            let inner = [outer[0] - xs * w, outer[1] - ys * w];
            legs.push(box_between(
                [outer[0].min(inner[0]), outer[1].min(inner[1]), 0.0],
                [outer[0].max(inner[0]), outer[1].max(inner[1]), height],
            ));
        }
    }
    legs
}

/// A chair: seat, four legs and a back on the -y edge, each a box part.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ChairParams {
    /// Seat size along x.
    pub seat_x: f64,
    /// Seat size along y.
    pub seat_y: f64,
    /// Seat thickness.
    pub seat_thickness: f64,
    /// Height of the seat's top surface.
    pub seat_height: f64,
    /// Side of the square legs.
    pub leg_width: f64,
    /// How far the legs sit in from the seat's edges.
    pub leg_inset: f64,
    /// Height of the back above the seat.
    pub back_height: f64,
    /// Depth (along y) of the back.
    pub back_thickness: f64,
    /// `false`: one solid panel; `true`: two posts and a top rail (three parts).
    pub back_posts: bool,
    /// Height of the top rail when `back_posts`.
    pub rail_height: f64,
}

impl Default for ChairParams {
    fn default() -> Self {
        Self {
            seat_x: 0.12,
            seat_y: 0.12,
            seat_thickness: 0.01,
            seat_height: 0.12,
            leg_width: 0.01,
            leg_inset: 0.0,
            back_height: 0.13,
            back_thickness: 0.01,
            back_posts: false,
            rail_height: 0.04,
        }
    }
}

/// A chair: seat, four legs and a back (a panel, or posts and a rail), as overlapping closed
/// boxes.
pub fn chair(p: &ChairParams) -> Mesh {
    let (sx, sy, sh) = (p.seat_x, p.seat_y, p.seat_height);
    assert!(p.seat_thickness > 0.0 && p.seat_thickness < sh);
    assert!(
        2.0 * (p.leg_inset + p.leg_width) < sx.min(sy),
        "legs would overlap"
    );
    assert!(p.back_thickness > 0.0 && p.back_thickness < sy && p.back_height > 0.0);
    let under = sh - p.seat_thickness;
    let mut parts = vec![box_between(
        [-sx / 2.0, -sy / 2.0, under],
        [sx / 2.0, sy / 2.0, sh],
    )];
    parts.extend(corner_legs(sx, sy, p.leg_width, p.leg_inset, under));
    let (y0, y1) = (-sy / 2.0, -sy / 2.0 + p.back_thickness);
    let top = sh + p.back_height;
    if p.back_posts {
        assert!(p.rail_height > 0.0 && p.rail_height < p.back_height);
        assert!(2.0 * p.leg_width < sx);
        let rail_bottom = top - p.rail_height;
        let w = p.leg_width;
        parts.push(box_between(
            [-sx / 2.0, y0, sh],
            [-sx / 2.0 + w, y1, rail_bottom],
        ));
        parts.push(box_between(
            [sx / 2.0 - w, y0, sh],
            [sx / 2.0, y1, rail_bottom],
        ));
        parts.push(box_between(
            [-sx / 2.0, y0, rail_bottom],
            [sx / 2.0, y1, top],
        ));
    } else {
        parts.push(box_between([-sx / 2.0, y0, sh], [sx / 2.0, y1, top]));
    }
    compound(parts)
}
