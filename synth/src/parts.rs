//! Placed building blocks for the category generators: oriented boxes and cylinders, wheels,
//! revolved cups and shells, convex slabs, and the final settling onto z = 0.
//!
//! Every block is one closed, outward-wound part. Orientation is preserved by construction:
//! blocks are mapped only by translations and proper rotations (determinant +1), and the one
//! reflection used (an axis swap) reverses the winding to compensate.

use super::hull::convex_hull;
use super::primitives::{box_between, lathe, prism, translate};
use uop_geometry::mesh::{cross, dot, norm, Mesh};

/// Sum of two vectors.
pub(crate) fn add(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

/// `a` scaled by `s`.
pub(crate) fn scale(a: [f64; 3], s: f64) -> [f64; 3] {
    [a[0] * s, a[1] * s, a[2] * s]
}

/// The box spanned by `o + s·a + t·b + u·c` for s, t, u in [0, 1]: any parallelepiped.
///
/// The corners follow `box_between`'s bit order, so its triangle list stays outward under
/// the affine map when `det(a, b, c) > 0`; a left-handed triple is made right-handed by
/// swapping `a` and `b`, which spans the same solid.
pub(crate) fn parallelepiped(o: [f64; 3], a: [f64; 3], b: [f64; 3], c: [f64; 3]) -> Mesh {
    let (a, b) = if dot(cross(a, b), c) < 0.0 {
        (b, a)
    } else {
        (a, b)
    };
    let mut m = box_between([0.0; 3], [1.0; 3]);
    for v in &mut m.vertices {
        let p = *v;
        *v = add(o, add(scale(a, p[0]), add(scale(b, p[1]), scale(c, p[2]))));
    }
    m
}

/// A right-handed orthonormal pair `(u, v)` perpendicular to the unit vector `w`, with
/// `u × v = w`.
fn frame(w: [f64; 3]) -> ([f64; 3], [f64; 3]) {
    // Start from the world axis least aligned with w, so the cross product is well resolved.
    let helper = if w[2].abs() < 0.9 {
        [0.0, 0.0, 1.0]
    } else {
        [1.0, 0.0, 0.0]
    };
    let u = cross(helper, w);
    let u = scale(u, 1.0 / norm(u));
    (u, cross(w, u))
}

/// Maps a part built around the z axis onto the axis from `p0` towards `w` (unit): local
/// (x, y, z) goes to `p0 + x·u + y·v + z·w`, a proper rotation plus a translation.
fn onto_axis(mut m: Mesh, p0: [f64; 3], w: [f64; 3]) -> Mesh {
    let (u, v) = frame(w);
    for p in &mut m.vertices {
        let q = *p;
        *p = add(p0, add(scale(u, q[0]), add(scale(v, q[1]), scale(w, q[2]))));
    }
    m
}

/// A solid frustum (a cone when `r1 == 0`) of `n` sides from `p0` (radius `r0`) to `p1`
/// (radius `r1`).
pub(crate) fn frustum_between(p0: [f64; 3], p1: [f64; 3], r0: f64, r1: f64, n: usize) -> Mesh {
    let d = [p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2]];
    let h = norm(d);
    let mut profile = vec![[0.0, 0.0], [r0, 0.0]];
    if r1 > 0.0 {
        profile.push([r1, h]);
    }
    profile.push([0.0, h]);
    onto_axis(lathe(&profile, n), p0, scale(d, 1.0 / h))
}

/// A cylindrical rod of radius `r` and `n` sides from `p0` to `p1`.
pub(crate) fn rod_between(p0: [f64; 3], p1: [f64; 3], r: f64, n: usize) -> Mesh {
    frustum_between(p0, p1, r, r, n)
}

/// A square beam of side `w` from `p0` to `p1`.
pub(crate) fn beam_between(p0: [f64; 3], p1: [f64; 3], w: f64) -> Mesh {
    let d = [p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2]];
    let (u, v) = frame(scale(d, 1.0 / norm(d)));
    let o = add(p0, add(scale(u, -w / 2.0), scale(v, -w / 2.0)));
    parallelepiped(o, scale(u, w), scale(v, w), d)
}

/// Rotation about the z axis by `angle` radians (proper: the winding is kept).
pub(crate) fn rotate_z(mut m: Mesh, angle: f64) -> Mesh {
    let (c, s) = (angle.cos(), angle.sin());
    for p in &mut m.vertices {
        let [x, y, z] = *p;
        *p = [c * x - s * y, s * x + c * y, z];
    }
    m
}

/// Rotation about the y axis by `angle` radians (x towards -z for positive angles).
pub(crate) fn rotate_y(mut m: Mesh, angle: f64) -> Mesh {
    let (c, s) = (angle.cos(), angle.sin());
    for p in &mut m.vertices {
        let [x, y, z] = *p;
        *p = [c * x + s * z, y, -s * x + c * z];
    }
    m
}

/// A cylinder of `n` sides (a multiple of 4) with its axis along y, centred at `centre`.
///
/// Built as a z prism and axis-swapped (a reflection, so the winding is reversed): with `n`
/// a multiple of 4 a ring vertex lies exactly at the bottom, so a wheel whose centre is at
/// height `radius` touches z = 0 along an edge, bit-exactly.
pub(crate) fn cylinder_y(centre: [f64; 3], radius: f64, width: f64, n: usize) -> Mesh {
    debug_assert!(n.is_multiple_of(4), "a wheel needs a bottom vertex");
    let mut m = prism(n, radius, width);
    for p in &mut m.vertices {
        p.swap(1, 2);
    }
    for t in &mut m.triangles {
        t.swap(1, 2);
    }
    translate(m, centre)
}

/// A cylinder of `n` sides (even) with its axis along x, centred at `centre`; like
/// [`cylinder_y`], a vertex lies exactly at the bottom.
pub(crate) fn cylinder_x(centre: [f64; 3], radius: f64, length: f64, n: usize) -> Mesh {
    debug_assert!(n.is_multiple_of(2), "a rod needs a bottom vertex");
    let mut m = prism(n, radius, length);
    for p in &mut m.vertices {
        p.swap(0, 2);
    }
    for t in &mut m.triangles {
        t.swap(1, 2);
    }
    translate(m, centre)
}

/// A vertical cylinder of `n` sides standing on `z0`, centred on `(x, y)`.
pub(crate) fn cylinder_z(x: f64, y: f64, z0: f64, radius: f64, height: f64, n: usize) -> Mesh {
    translate(prism(n, radius, height), [x, y, z0 + height / 2.0])
}

/// An open cup of revolution on z = 0: outer radius `rb` at the bottom and `rt` at the rim
/// (height `h`), side walls `wall` thick horizontally and a floor `floor` thick. One closed
/// part, like the mug's body: the inside is the hollow of a single surface.
pub(crate) fn cup(rb: f64, rt: f64, h: f64, wall: f64, floor: f64, n: usize) -> Mesh {
    let inner_bottom = rb + (rt - rb) * floor / h - wall;
    lathe(
        &[
            [0.0, 0.0],
            [rb, 0.0],
            [rt, h],
            [rt - wall, h],
            [inner_bottom, floor],
            [0.0, floor],
        ],
        n,
    )
}

/// A shell of revolution open at both ends (a lamp shade, a brim ring): outer radius `r0` at
/// `z0` and `r1` at `z1`, walls `wall` thick horizontally. One closed part of genus 1.
pub(crate) fn shell(r0: f64, r1: f64, z0: f64, z1: f64, wall: f64, n: usize) -> Mesh {
    lathe(&[[r0, z0], [r1, z1], [r1 - wall, z1], [r0 - wall, z0]], n)
}

/// A solid of revolution from a profile of `(r, z)` points that starts and ends on the axis
/// and runs counter-clockwise (see `lathe`).
pub(crate) fn revolve(profile: &[[f64; 2]], n: usize) -> Mesh {
    lathe(profile, n)
}

/// Convex hull of `points`; the points' bounding box if the hull is degenerate (never for
/// the well-spread points the generators pass, but it keeps every generator total).
pub(crate) fn hull_or_box(points: &[[f64; 3]]) -> Mesh {
    if let Some(m) = convex_hull(points) {
        return m;
    }
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for p in points {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    box_between(lo, hi)
}

/// A convex profile in the xz-plane extruded from `y0` to `y1`, as a convex hull.
pub(crate) fn slab_xz(profile: &[[f64; 2]], y0: f64, y1: f64) -> Mesh {
    let pts: Vec<[f64; 3]> = profile
        .iter()
        .flat_map(|p| [[p[0], y0, p[1]], [p[0], y1, p[1]]])
        .collect();
    hull_or_box(&pts)
}

/// Joins the parts and moves the result so that its lowest point is exactly z = 0 and its
/// bounding box is centred on the z axis.
///
/// The generators already build near this pose; settling makes the two conventions exact
/// whatever rounding the rotations left (x - x is exactly 0 for the lowest vertex).
pub(crate) fn settle(parts: Vec<Mesh>) -> Mesh {
    let mut m = super::primitives::compound(parts);
    let Some((lo, hi)) = m.bounds() else {
        return m;
    };
    let (cx, cy, z0) = ((lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0, lo[2]);
    for v in &mut m.vertices {
        v[0] -= cx;
        v[1] -= cy;
        v[2] -= z0;
    }
    m
}

/// A tapering post with horizontal ends: a square of side `w0` centred on `b` at height `z0`
/// and one of side `w1` centred on `t` at `z1`, hulled. Unlike a tilted beam its foot is flat,
/// so a splayed leg stands on a face.
pub(crate) fn post(b: [f64; 2], t: [f64; 2], w0: f64, w1: f64, z0: f64, z1: f64) -> Mesh {
    let mut pts = Vec::with_capacity(8);
    for (c, w, z) in [(b, w0, z0), (t, w1, z1)] {
        for (sx, sy) in [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
            pts.push([c[0] + sx * w / 2.0, c[1] + sy * w / 2.0, z]);
        }
    }
    hull_or_box(&pts)
}

/// A superquadric filling the box `lo..hi` (rounded cushions, mattresses, bodies).
pub(crate) fn rounded_box(lo: [f64; 3], hi: [f64; 3], e1: f64, e2: f64) -> Mesh {
    let m = super::primitives::superquadric(
        (hi[0] - lo[0]) / 2.0,
        (hi[1] - lo[1]) / 2.0,
        (hi[2] - lo[2]) / 2.0,
        e1,
        e2,
        24,
        12,
    );
    translate(
        m,
        [
            (lo[0] + hi[0]) / 2.0,
            (lo[1] + hi[1]) / 2.0,
            (lo[2] + hi[2]) / 2.0,
        ],
    )
}

/// Mirrors a part in the plane z = `z` (reversing the winding so it stays outward): turns a
/// cup into a hood that is closed on top.
pub(crate) fn mirror_z(mut m: Mesh, z: f64) -> Mesh {
    for p in &mut m.vertices {
        p[2] = 2.0 * z - p[2];
    }
    for t in &mut m.triangles {
        t.swap(1, 2);
    }
    m
}

/// Mirrors a part in the plane x = 0 (reversing the winding): the left copy of a right part.
pub(crate) fn mirror_x(mut m: Mesh) -> Mesh {
    for p in &mut m.vertices {
        p[0] = -p[0];
    }
    for t in &mut m.triangles {
        t.swap(1, 2);
    }
    m
}
