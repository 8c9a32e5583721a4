//! Exact primitives and the sweep helpers the other shapes are built from.

use std::f64::consts::{FRAC_PI_2, PI, TAU};
use uop_geometry::mesh::Mesh;

/// One cross-section of a swept surface.
pub(crate) enum Station {
    /// Where the surface closes onto a single point (an axis crossing or a cap centre).
    Pole([f64; 3]),
    /// A loop of points; every ring of one sweep has the same length.
    Ring(Vec<[f64; 3]>),
}

/// Joins consecutive stations into a surface: rings by quad strips, poles by fans.
///
/// Winding contract: with `t` the direction along a ring (index increasing) and `d` the
/// direction from one station to the next, `t × d` must point outward. Pole fans are the
/// degenerate quads of the same strip, so they inherit the orientation for free. `closed`
/// also joins the last ring back to the first (torus-like sweeps, no poles).
pub(crate) fn stitch(stations: &[Station], closed: bool) -> Mesh {
    assert!(stations.len() >= 2, "a sweep needs two stations");
    let mut vertices = Vec::new();
    let mut starts = Vec::with_capacity(stations.len());
    let mut n = 0usize;
    for s in stations {
        starts.push(vertices.len() as u32);
        match s {
            Station::Pole(p) => vertices.push(*p),
            Station::Ring(r) => {
                if n == 0 {
                    n = r.len();
                }
                assert_eq!(n, r.len(), "rings of one sweep must have equal length");
                vertices.extend_from_slice(r);
            }
        }
    }
    assert!(n >= 3, "a sweep needs rings of at least 3 points");
    let n32 = n as u32;
    let count = stations.len();
    let joins = if closed { count } else { count - 1 };
    let mut triangles = Vec::new();
    for i in 0..joins {
        let j = (i + 1) % count;
        let (s0, s1) = (starts[i], starts[j]);
        for k in 0..n32 {
            let k1 = (k + 1) % n32;
            match (&stations[i], &stations[j]) {
                (Station::Ring(_), Station::Ring(_)) => {
                    let (a, b, c, d) = (s0 + k, s0 + k1, s1 + k1, s1 + k);
                    triangles.push([a, b, c]);
                    triangles.push([a, c, d]);
                }
                (Station::Pole(_), Station::Ring(_)) => triangles.push([s0, s1 + k1, s1 + k]),
                (Station::Ring(_), Station::Pole(_)) => triangles.push([s0 + k, s0 + k1, s1]),
                (Station::Pole(_), Station::Pole(_)) => panic!("two consecutive poles"),
            }
        }
    }
    Mesh::new(vertices, triangles)
}

/// `(cos, sin)` of `n` equally spaced angles starting at 0, with values that are zero
/// mathematically made exactly zero (clean OBJ output, exact symmetric bounds).
pub(crate) fn unit_circle(n: usize) -> Vec<(f64, f64)> {
    (0..n)
        .map(|j| {
            let a = TAU * j as f64 / n as f64;
            (snap_unit(a.cos()), snap_unit(a.sin()))
        })
        .collect()
}

fn snap_unit(x: f64) -> f64 {
    if x.abs() < 1e-15 {
        0.0
    } else {
        x
    }
}

/// Revolves a 2D profile of `(r, z)` points around the z axis in `n` segments, the first
/// segment boundary at angle 0.
///
/// The profile runs counter-clockwise in the (r, z) half-plane (material on the left when
/// r points right and z up). Either both ends lie on the axis (r == 0, capped there by
/// fans: a solid of revolution) or neither does (the profile is a closed loop: a ring).
/// Only the end points may have r == 0.
pub(crate) fn lathe(profile: &[[f64; 2]], n: usize) -> Mesh {
    assert!(profile.len() >= 2);
    let on_axis = |p: &[f64; 2]| p[0] == 0.0;
    let first = on_axis(&profile[0]);
    let last = on_axis(&profile[profile.len() - 1]);
    assert_eq!(
        first, last,
        "a lathe profile starts and ends on the axis, or neither"
    );
    let circle = unit_circle(n);
    let stations: Vec<Station> = profile
        .iter()
        .enumerate()
        .map(|(i, p)| {
            if on_axis(p) {
                assert!(
                    i == 0 || i == profile.len() - 1,
                    "profile touches the axis mid-way"
                );
                Station::Pole([0.0, 0.0, p[1]])
            } else {
                assert!(p[0] > 0.0, "profile crosses the axis");
                Station::Ring(
                    circle
                        .iter()
                        .map(|&(c, s)| [p[0] * c, p[0] * s, p[1]])
                        .collect(),
                )
            }
        })
        .collect();
    stitch(&stations, !first)
}

/// Volume of the solid that [`lathe`] produces from `profile` with `n` segments.
///
/// Every cross-section of the lathe mesh is the inscribed n-gon of the true circle, so the
/// mesh volume is the Pappus volume of the profile times the n-gon/circle area ratio.
#[cfg(test)]
pub(crate) fn lathe_volume(profile: &[[f64; 2]], n: usize) -> f64 {
    let m = profile.len();
    let mut v = 0.0;
    for i in 0..m {
        let a = profile[i];
        let b = profile[(i + 1) % m];
        v += PI * (b[1] - a[1]) * (a[0] * a[0] + a[0] * b[0] + b[0] * b[0]) / 3.0;
    }
    let ratio = n as f64 * (TAU / n as f64).sin() / TAU;
    v * ratio
}

/// Extrudes a counter-clockwise polygon in the xy-plane from `z0` to `z1`; `cap` is a
/// counter-clockwise triangulation of the polygon by vertex index.
pub(crate) fn extrude(poly: &[[f64; 2]], cap: &[[usize; 3]], z0: f64, z1: f64) -> Mesh {
    let m = poly.len();
    let mut vertices: Vec<[f64; 3]> = poly.iter().map(|p| [p[0], p[1], z0]).collect();
    vertices.extend(poly.iter().map(|p| [p[0], p[1], z1]));
    let m32 = m as u32;
    let mut triangles = Vec::with_capacity(2 * cap.len() + 2 * m);
    for t in cap {
        let [a, b, c] = t.map(|i| i as u32);
        triangles.push([a, c, b]);
        triangles.push([a + m32, b + m32, c + m32]);
    }
    for i in 0..m32 {
        let i1 = (i + 1) % m32;
        triangles.push([i, i1, i1 + m32]);
        triangles.push([i, i1 + m32, i + m32]);
    }
    Mesh::new(vertices, triangles)
}

pub(crate) fn translate(mut mesh: Mesh, d: [f64; 3]) -> Mesh {
    for v in &mut mesh.vertices {
        for k in 0..3 {
            v[k] += d[k];
        }
    }
    mesh
}

/// Swaps y and z; the swap is a reflection, so the winding is reversed to stay outward.
pub(crate) fn swap_yz(mut mesh: Mesh) -> Mesh {
    for v in &mut mesh.vertices {
        v.swap(1, 2);
    }
    for t in &mut mesh.triangles {
        t.swap(1, 2);
    }
    mesh
}

/// Concatenates closed parts into one mesh, each keeping its own `parts` entry.
pub(crate) fn compound(parts: Vec<Mesh>) -> Mesh {
    let mut iter = parts.into_iter();
    let mut out = iter.next().expect("a compound needs at least one part");
    for p in iter {
        out.append(&p);
    }
    out
}

/// Axis-aligned box spanning `lo..hi`.
pub(crate) fn box_between(lo: [f64; 3], hi: [f64; 3]) -> Mesh {
    // Vertex i has bit 0 -> x, bit 1 -> y, bit 2 -> z set to `hi`.
    let vertices = (0..8)
        .map(|i| {
            [
                if i & 1 != 0 { hi[0] } else { lo[0] },
                if i & 2 != 0 { hi[1] } else { lo[1] },
                if i & 4 != 0 { hi[2] } else { lo[2] },
            ]
        })
        .collect();
    let triangles = vec![
        [0, 2, 1],
        [1, 2, 3],
        [4, 5, 6],
        [5, 7, 6],
        [0, 1, 5],
        [0, 5, 4],
        [2, 6, 7],
        [2, 7, 3],
        [0, 4, 6],
        [0, 6, 2],
        [1, 3, 7],
        [1, 7, 5],
    ];
    Mesh::new(vertices, triangles)
}

/// Box of sides `sx × sy × sz`, centred at the origin: 8 vertices, 12 triangles.
pub fn box_mesh(sx: f64, sy: f64, sz: f64) -> Mesh {
    let h = [sx / 2.0, sy / 2.0, sz / 2.0];
    box_between([-h[0], -h[1], -h[2]], h)
}

/// Right prism over a regular n-gon of circumradius `radius`, axis z, z in ±height/2.
///
/// Vertices `0..n` are the bottom ring (vertex 0 at angle 0, i.e. on +x), `n..2n` the top
/// ring, then the bottom and top cap centres (fans from the centre keep the caps free of
/// slivers at high n).
pub fn prism(n_sides: usize, radius: f64, height: f64) -> Mesh {
    assert!(n_sides >= 3);
    let n = n_sides as u32;
    let h = height / 2.0;
    let circle = unit_circle(n_sides);
    let mut vertices: Vec<[f64; 3]> = circle
        .iter()
        .map(|&(c, s)| [radius * c, radius * s, -h])
        .collect();
    vertices.extend(circle.iter().map(|&(c, s)| [radius * c, radius * s, h]));
    vertices.push([0.0, 0.0, -h]);
    vertices.push([0.0, 0.0, h]);
    let (bc, tc) = (2 * n, 2 * n + 1);
    let mut triangles = Vec::with_capacity(4 * n_sides);
    for k in 0..n {
        let k1 = (k + 1) % n;
        triangles.push([k, k1, n + k1]);
        triangles.push([k, n + k1, n + k]);
        triangles.push([bc, k1, k]);
        triangles.push([tc, n + k, n + k1]);
    }
    Mesh::new(vertices, triangles)
}

/// Right cone (a pyramid at low `n_sides`) over a regular n-gon of circumradius `radius`,
/// axis z: base at z = -height/2, apex at z = +height/2 (bounding box centred).
///
/// Vertices `0..n` are the base ring (vertex 0 at angle 0), then the apex, then the base
/// centre.
pub fn cone(n_sides: usize, radius: f64, height: f64) -> Mesh {
    assert!(n_sides >= 3);
    let n = n_sides as u32;
    let h = height / 2.0;
    let mut vertices: Vec<[f64; 3]> = unit_circle(n_sides)
        .iter()
        .map(|&(c, s)| [radius * c, radius * s, -h])
        .collect();
    vertices.push([0.0, 0.0, h]);
    vertices.push([0.0, 0.0, -h]);
    let (apex, bc) = (n, n + 1);
    let mut triangles = Vec::with_capacity(2 * n_sides);
    for k in 0..n {
        let k1 = (k + 1) % n;
        triangles.push([k, k1, apex]);
        triangles.push([bc, k1, k]);
    }
    Mesh::new(vertices, triangles)
}

/// Latitude-longitude sphere centred at the origin: `n_lon` segments around z, `n_lat`
/// bands from pole to pole (single pole vertices, no slivers stacked at the poles).
pub fn uv_sphere(radius: f64, n_lon: usize, n_lat: usize) -> Mesh {
    assert!(n_lat >= 2 && n_lon >= 3);
    let profile: Vec<[f64; 2]> = (0..=n_lat)
        .map(|i| {
            if i == 0 {
                [0.0, -radius]
            } else if i == n_lat {
                [0.0, radius]
            } else {
                let t = -FRAC_PI_2 + PI * i as f64 / n_lat as f64;
                [radius * t.cos(), radius * t.sin()]
            }
        })
        .collect();
    lathe(&profile, n_lon)
}

/// Half sphere with its flat disc on z = 0 (facing -z) and the dome up to z = radius;
/// `n_lat` bands from the equator to the pole.
pub fn hemisphere(radius: f64, n_lon: usize, n_lat: usize) -> Mesh {
    lathe(&hemisphere_profile(radius, n_lat), n_lon)
}

pub(crate) fn hemisphere_profile(radius: f64, n_lat: usize) -> Vec<[f64; 2]> {
    assert!(n_lat >= 1);
    let mut profile = vec![[0.0, 0.0]];
    profile.extend((0..=n_lat).map(|i| {
        if i == n_lat {
            [0.0, radius]
        } else {
            let t = FRAC_PI_2 * i as f64 / n_lat as f64;
            [radius * t.cos(), radius * t.sin()]
        }
    }));
    profile
}

/// Ring torus around the z axis centred at the origin: tube centre-line radius `major`,
/// tube radius `minor` (< major).
pub fn torus(major: f64, minor: f64, n_major: usize, n_minor: usize) -> Mesh {
    assert!(
        minor > 0.0 && minor < major,
        "a ring torus needs 0 < minor < major"
    );
    assert!(n_minor >= 3);
    let profile: Vec<[f64; 2]> = unit_circle(n_minor)
        .iter()
        .map(|&(c, s)| [major + minor * c, minor * s])
        .collect();
    lathe(&profile, n_major)
}

/// L-shaped block: in the xz-plane a foot of length `sx` and thickness `arm_z` plus an
/// upright of width `arm_x` and height `sz` at the -x end, extruded `sy` along y; bounding
/// box centred at the origin. Non-convex, one closed part.
pub fn l_block(sx: f64, sy: f64, sz: f64, arm_x: f64, arm_z: f64) -> Mesh {
    assert!(arm_x > 0.0 && arm_x < sx && arm_z > 0.0 && arm_z < sz);
    let (x0, z0) = (-sx / 2.0, -sz / 2.0);
    // Built as a counter-clockwise L in (x, y) extruded along z, then y and z swapped.
    let poly = [
        [x0, z0],
        [x0 + sx, z0],
        [x0 + sx, z0 + arm_z],
        [x0 + arm_x, z0 + arm_z],
        [x0 + arm_x, z0 + sz],
        [x0, z0 + sz],
    ];
    // The polygon is not convex, so the triangulation is spelled out: every diagonal stays
    // inside the L and no vertex sits on another triangle's edge.
    let cap = [[0, 1, 2], [0, 2, 3], [0, 3, 5], [3, 4, 5]];
    swap_yz(extrude(&poly, &cap, -sy / 2.0, sy / 2.0))
}

/// Superquadric (superellipsoid) centred at the origin with semi-axes `rx, ry, rz`,
/// latitude exponent `e1` and longitude exponent `e2`: 1 gives an ellipsoid, towards 0 a
/// box, 2 an octahedron, above 2 a pinched star (non-convex).
pub fn superquadric(
    rx: f64,
    ry: f64,
    rz: f64,
    e1: f64,
    e2: f64,
    n_lon: usize,
    n_lat: usize,
) -> Mesh {
    assert!(n_lat >= 2 && n_lon >= 3 && e1 > 0.0 && e2 > 0.0);
    let circle: Vec<(f64, f64)> = unit_circle(n_lon)
        .iter()
        .map(|&(c, s)| (signed_pow(c, e2), signed_pow(s, e2)))
        .collect();
    let mut stations = vec![Station::Pole([0.0, 0.0, -rz])];
    for j in 1..n_lat {
        let eta = -FRAC_PI_2 + PI * j as f64 / n_lat as f64;
        let ce = signed_pow(snap_unit(eta.cos()), e1);
        let se = signed_pow(snap_unit(eta.sin()), e1);
        stations.push(Station::Ring(
            circle
                .iter()
                .map(|&(cw, sw)| [rx * ce * cw, ry * ce * sw, rz * se])
                .collect(),
        ));
    }
    stations.push(Station::Pole([0.0, 0.0, rz]));
    stitch(&stations, false)
}

fn signed_pow(x: f64, e: f64) -> f64 {
    if x == 0.0 {
        0.0
    } else {
        x.signum() * x.abs().powf(e)
    }
}
