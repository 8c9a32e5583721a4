//! Random dimensions for each kind.
//!
//! Sampling goes through the helpers below, built on `RngCore::next_u64` alone, so the
//! dataset is fixed by the ChaCha stream and not by how a `rand` release implements ranges.
//! Lengths are rounded to 0.1 mm and ratios to 1e-3 before use: the recorded params are
//! then short, readable and exactly the values the mesh was built from.

use super::primitives::{
    box_mesh, cone, hemisphere, l_block, prism, superquadric, torus, uv_sphere,
};
use super::shapes::{bottle, bowl, chair, mug, table_with_inset};
use super::shapes::{BottleParams, BowlParams, ChairParams, MugParams};
use super::{convex_polytope_fit, ShapeKind};
use rand::RngCore;
use serde_json::{json, Value};
use uop_geometry::mesh::Mesh;

/// Uniform in [0, 1) from the top 53 bits.
pub(crate) fn unit<R: RngCore + ?Sized>(rng: &mut R) -> f64 {
    (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

pub(crate) fn uniform<R: RngCore + ?Sized>(rng: &mut R, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * unit(rng)
}

/// Integer in `lo..=hi`; the modulo bias (< 2^-50 here) is irrelevant.
pub(crate) fn int<R: RngCore + ?Sized>(rng: &mut R, lo: usize, hi: usize) -> usize {
    lo + (rng.next_u64() % (hi - lo + 1) as u64) as usize
}

pub(crate) fn chance<R: RngCore + ?Sized>(rng: &mut R, p: f64) -> bool {
    unit(rng) < p
}

/// Rounded to 0.1 mm.
pub(crate) fn len(x: f64) -> f64 {
    (x * 1e4).round() / 1e4
}

/// A length uniform in `lo..hi` metres, rounded to 0.1 mm.
pub(crate) fn length<R: RngCore + ?Sized>(rng: &mut R, lo: f64, hi: f64) -> f64 {
    len(uniform(rng, lo, hi))
}

/// A dimensionless ratio uniform in `lo..hi`, rounded to 1e-3.
pub(crate) fn ratio<R: RngCore + ?Sized>(rng: &mut R, lo: f64, hi: f64) -> f64 {
    (uniform(rng, lo, hi) * 1e3).round() / 1e3
}

/// Builds a random object of `kind`, returning the mesh and the dimensions used.
pub(crate) fn sample<R: RngCore + ?Sized>(kind: ShapeKind, rng: &mut R) -> (Mesh, Value) {
    match kind {
        ShapeKind::Box => {
            let (sx, sy, sz) = (
                length(rng, 0.02, 0.25),
                length(rng, 0.02, 0.25),
                length(rng, 0.02, 0.25),
            );
            (
                box_mesh(sx, sy, sz),
                json!({ "sx": sx, "sy": sy, "sz": sz }),
            )
        }
        ShapeKind::Prism => {
            // Mostly the few-sided prisms whose faces are distinct; some near-cylinders.
            let n = if chance(rng, 0.75) {
                int(rng, 3, 12)
            } else {
                int(rng, 13, 64)
            };
            let radius = length(rng, 0.015, 0.12);
            let height = length(rng, 0.01, 0.30);
            (
                prism(n, radius, height),
                json!({ "n_sides": n, "radius": radius, "height": height }),
            )
        }
        ShapeKind::Cylinder => {
            let n = int(rng, 32, 64);
            let radius = length(rng, 0.01, 0.10);
            let height = length(rng, 0.01, 0.30);
            (
                prism(n, radius, height),
                json!({ "n_sides": n, "radius": radius, "height": height }),
            )
        }
        ShapeKind::Cone => {
            let n = if chance(rng, 0.3) {
                int(rng, 3, 8)
            } else {
                int(rng, 24, 64)
            };
            let radius = length(rng, 0.015, 0.10);
            let height = length(rng, 0.02, 0.25);
            (
                cone(n, radius, height),
                json!({ "n_sides": n, "radius": radius, "height": height }),
            )
        }
        ShapeKind::Sphere => {
            let radius = length(rng, 0.01, 0.12);
            let n_lat = int(rng, 8, 24);
            let n_lon = 2 * n_lat;
            (
                uv_sphere(radius, n_lon, n_lat),
                json!({ "radius": radius, "n_lon": n_lon, "n_lat": n_lat }),
            )
        }
        ShapeKind::Hemisphere => {
            let radius = length(rng, 0.015, 0.12);
            let n_lat = int(rng, 6, 16);
            let n_lon = int(rng, 24, 64);
            (
                hemisphere(radius, n_lon, n_lat),
                json!({ "radius": radius, "n_lon": n_lon, "n_lat": n_lat }),
            )
        }
        ShapeKind::Bowl => {
            let rim_radius = length(rng, 0.04, 0.14);
            let wall = length(rng, 0.003, 0.008);
            let foot_height = if chance(rng, 0.5) {
                length(rng, 0.002, 0.006)
            } else {
                0.0
            };
            let height = len((rim_radius * ratio(rng, 0.35, 0.65)).max(wall + foot_height + 0.01));
            let base_radius = len(rim_radius * ratio(rng, 0.3, 0.6));
            let p = BowlParams {
                rim_radius,
                height,
                wall,
                base_radius,
                foot_height,
                n_seg: int(rng, 32, 64),
                n_arc: int(rng, 8, 16),
            };
            (bowl(&p), to_value(&p))
        }
        ShapeKind::Mug => {
            let height = length(rng, 0.08, 0.105);
            let handle_radius = len(height * ratio(rng, 0.25, 0.36));
            let p = MugParams {
                radius: length(rng, 0.035, 0.05),
                height,
                wall: length(rng, 0.003, 0.006),
                floor: length(rng, 0.005, 0.01),
                handle_radius,
                handle_tube: len(height * ratio(rng, 0.035, 0.065)),
                handle_offset: len(handle_radius * ratio(rng, 0.15, 0.45)),
                handle_z: len(height * ratio(rng, 0.48, 0.56)),
                n_seg: int(rng, 32, 64),
                n_handle: int(rng, 12, 24),
                n_tube: int(rng, 8, 16),
            };
            (mug(&p), to_value(&p))
        }
        ShapeKind::Bottle => {
            let body_radius = length(rng, 0.025, 0.05);
            let total = length(rng, 0.15, 0.30);
            let neck_radius = len((body_radius * ratio(rng, 0.28, 0.45)).clamp(0.009, 0.018));
            let body_height = len(total * ratio(rng, 0.5, 0.68));
            let shoulder_height = len(total * ratio(rng, 0.12, 0.22));
            let neck_height = len((total - body_height - shoulder_height).max(0.02));
            let base_chamfer = length(rng, 0.001, 0.004);
            let (punt_depth, punt_radius) = if chance(rng, 0.4) {
                (
                    length(rng, 0.003, 0.012),
                    len(body_radius * ratio(rng, 0.5, 0.7)),
                )
            } else {
                (0.0, 0.0)
            };
            let (cap_height, cap_radius) = if chance(rng, 0.6) {
                (
                    length(rng, 0.012, 0.022),
                    len(neck_radius + length(rng, 0.001, 0.003)),
                )
            } else {
                (0.0, 0.0)
            };
            let p = BottleParams {
                body_radius,
                body_height,
                shoulder_height,
                neck_radius,
                neck_height,
                base_chamfer,
                punt_depth,
                punt_radius,
                cap_height,
                cap_radius,
                n_seg: int(rng, 32, 64),
                n_shoulder: int(rng, 6, 12),
            };
            (bottle(&p), to_value(&p))
        }
        ShapeKind::Table => {
            let top_x = length(rng, 0.10, 0.30);
            let top_y = len(top_x * ratio(rng, 0.5, 1.0));
            let top_thickness = len(top_x * ratio(rng, 0.03, 0.08));
            let height = len(top_x * ratio(rng, 0.35, 0.9));
            let leg_width = len(top_x * ratio(rng, 0.04, 0.1));
            let leg_inset = len(top_y * ratio(rng, 0.0, 0.12));
            (
                table_with_inset(top_x, top_y, top_thickness, height, leg_width, leg_inset),
                json!({
                    "top_x": top_x,
                    "top_y": top_y,
                    "top_thickness": top_thickness,
                    "height": height,
                    "leg_width": leg_width,
                    "leg_inset": leg_inset,
                }),
            )
        }
        ShapeKind::Chair => {
            let sx = length(rng, 0.08, 0.18);
            let back_height = len(sx * ratio(rng, 0.8, 1.3));
            let p = ChairParams {
                seat_x: sx,
                seat_y: len(sx * ratio(rng, 0.85, 1.15)),
                seat_thickness: len(sx * ratio(rng, 0.05, 0.12)),
                seat_height: len(sx * ratio(rng, 0.85, 1.15)),
                leg_width: len(sx * ratio(rng, 0.06, 0.12)),
                leg_inset: len(sx * ratio(rng, 0.0, 0.06)),
                back_height,
                back_thickness: len(sx * ratio(rng, 0.05, 0.1)),
                back_posts: chance(rng, 0.5),
                rail_height: len(back_height * ratio(rng, 0.2, 0.4)),
            };
            (chair(&p), to_value(&p))
        }
        ShapeKind::LBlock => {
            let (sx, sy, sz) = (
                length(rng, 0.03, 0.20),
                length(rng, 0.02, 0.20),
                length(rng, 0.03, 0.20),
            );
            let arm_x = len(sx * ratio(rng, 0.2, 0.6));
            let arm_z = len(sz * ratio(rng, 0.2, 0.6));
            (
                l_block(sx, sy, sz, arm_x, arm_z),
                json!({ "sx": sx, "sy": sy, "sz": sz, "arm_x": arm_x, "arm_z": arm_z }),
            )
        }
        ShapeKind::Torus => {
            let major = length(rng, 0.02, 0.10);
            let minor = len(major * ratio(rng, 0.15, 0.5));
            let n_major = int(rng, 24, 64);
            let n_minor = int(rng, 10, 24);
            (
                torus(major, minor, n_major, n_minor),
                json!({ "major": major, "minor": minor, "n_major": n_major, "n_minor": n_minor }),
            )
        }
        ShapeKind::ConvexPolytope => {
            let n_points = int(rng, 6, 40);
            let size = [
                length(rng, 0.02, 0.15),
                length(rng, 0.02, 0.15),
                length(rng, 0.02, 0.15),
            ];
            let on_surface = chance(rng, 0.5);
            let mesh = convex_polytope_fit(rng, n_points, size, on_surface);
            let hull_vertices = mesh.vertices.len();
            (
                mesh,
                json!({
                    "n_points": n_points,
                    "size": size,
                    "on_surface": on_surface,
                    "hull_vertices": hull_vertices,
                }),
            )
        }
        ShapeKind::Superquadric => {
            let (rx, ry, rz) = (
                length(rng, 0.015, 0.10),
                length(rng, 0.015, 0.10),
                length(rng, 0.015, 0.10),
            );
            let e1 = ratio(rng, 0.2, 2.0);
            let e2 = ratio(rng, 0.2, 2.0);
            let n_lat = int(rng, 12, 24);
            let n_lon = int(rng, 24, 48);
            (
                superquadric(rx, ry, rz, e1, e2, n_lon, n_lat),
                json!({
                    "rx": rx, "ry": ry, "rz": rz, "e1": e1, "e2": e2,
                    "n_lon": n_lon, "n_lat": n_lat,
                }),
            )
        }
    }
}

fn to_value<T: serde::Serialize>(p: &T) -> Value {
    serde_json::to_value(p).expect("plain structs serialise")
}
