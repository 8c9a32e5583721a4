//! The tower category: tall structures of stacked, tapering sections on a wider base.

use super::catalog::{chance, int, len, length, ratio};
use super::category::pick;
use super::parts::{frustum_between, post, rod_between, rotate_z, settle};
use super::primitives::{box_between, cone, prism, translate};
use rand::RngCore;
use serde_json::{json, Value};
use std::f64::consts::TAU;
use uop_geometry::mesh::Mesh;

/// A vertical section of `shape` (box, octagon or round) of width `w` from `z0` to `z1`.
fn section(shape: &str, w: f64, z0: f64, z1: f64) -> Mesh {
    let h = z1 - z0;
    match shape {
        "octagon" => translate(prism(8, w / 2.0, h), [0.0, 0.0, z0 + h / 2.0]),
        "round" => translate(prism(32, w / 2.0, h), [0.0, 0.0, z0 + h / 2.0]),
        _ => box_between([-w / 2.0, -w / 2.0, z0], [w / 2.0, w / 2.0, z1]),
    }
}

/// A cone of base radius `r` and height `h` standing on `z0`.
fn roof(n: usize, r: f64, z0: f64, h: f64) -> Mesh {
    translate(cone(n, r, h), [0.0, 0.0, z0 + h / 2.0])
}

/// A square frustum roof: side `w0` at `z0` narrowing to `w1` at `z1`.
fn hip_roof(w0: f64, w1: f64, z0: f64, z1: f64) -> Mesh {
    post([0.0, 0.0], [0.0, 0.0], w0, w1, z0, z1)
}

/// A tower: a skyscraper of stacked setbacks with a spire, a lighthouse (tapering shaft,
/// gallery, lantern, roof), a pagoda (tiers with wide hip roofs), a lattice tower (four
/// splayed legs, platforms, a spire) or a castle keep (crenellated, maybe roofed).
pub(crate) fn tower<R: RngCore + ?Sized>(rng: &mut R) -> (Mesh, Value) {
    let style = pick(
        rng,
        &["stacked", "lighthouse", "pagoda", "lattice", "castle"],
    );
    let mut parts = Vec::new();
    let params = match style {
        "stacked" => {
            let shape = pick(rng, &["box", "octagon", "round"]);
            let w0 = length(rng, 10.0, 25.0);
            let h0 = length(rng, 2.0, 6.0);
            let sections = int(rng, 2, 5);
            parts.push(box_between(
                [-w0 / 2.0, -w0 / 2.0, 0.0],
                [w0 / 2.0, w0 / 2.0, h0],
            ));
            let mut w = len(w0 * ratio(rng, 0.6, 0.85));
            let mut z = h0;
            for _ in 0..sections {
                let h = length(rng, 8.0, 30.0);
                parts.push(section(shape, w, z - 0.01, z + h));
                z += h;
                w = len(w * ratio(rng, 0.65, 0.9));
            }
            let spire = if chance(rng, 0.7) {
                let h = length(rng, 5.0, 25.0);
                parts.push(roof(16, w * ratio(rng, 0.1, 0.25), z - 0.01, h));
                h
            } else {
                0.0
            };
            json!({ "style": style, "shape": shape, "base_width": w0, "sections": sections, "spire": spire })
        }
        "lighthouse" => {
            let r0 = length(rng, 3.0, 7.0);
            let h0 = length(rng, 1.0, 3.0);
            let n0 = if chance(rng, 0.5) { 8 } else { 32 };
            let ht = length(rng, 15.0, 40.0);
            let rb = len(r0 * 0.8);
            let rt = len(rb * ratio(rng, 0.5, 0.8));
            let lantern_h = length(rng, 2.0, 4.0);
            let roof_h = length(rng, 1.5, 3.0);
            parts.push(translate(prism(n0, r0, h0), [0.0, 0.0, h0 / 2.0]));
            let z1 = h0 + ht;
            parts.push(frustum_between(
                [0.0, 0.0, h0 - 0.01],
                [0.0, 0.0, z1],
                rb,
                rt,
                32,
            ));
            parts.push(translate(prism(32, rt * 1.4, 0.6), [0.0, 0.0, z1 + 0.29]));
            parts.push(translate(
                prism(16, rt * 0.7, lantern_h),
                [0.0, 0.0, z1 + 0.58 + lantern_h / 2.0],
            ));
            parts.push(roof(32, rt * 0.8, z1 + 0.57 + lantern_h, roof_h));
            json!({
                "style": style, "plinth_radius": r0, "shaft_height": ht, "shaft_bottom_radius": rb,
                "shaft_top_radius": rt, "lantern_height": lantern_h, "roof_height": roof_h,
            })
        }
        "pagoda" => {
            let tiers = int(rng, 3, 7);
            let w0 = length(rng, 8.0, 16.0);
            let h0 = length(rng, 1.0, 2.5);
            let shrink = ratio(rng, 0.06, 0.12);
            let body_h = length(rng, 2.5, 4.0);
            let roof_h = length(rng, 0.8, 1.5);
            let eave = ratio(rng, 1.3, 1.5);
            parts.push(box_between(
                [-w0 / 2.0, -w0 / 2.0, 0.0],
                [w0 / 2.0, w0 / 2.0, h0],
            ));
            let mut z = h0;
            for i in 0..tiers {
                let w = w0 * 0.7 * (1.0 - shrink * i as f64);
                parts.push(box_between(
                    [-w / 2.0, -w / 2.0, z - 0.01],
                    [w / 2.0, w / 2.0, z + body_h],
                ));
                let zr = z + body_h - 0.2;
                parts.push(hip_roof(w * eave, w * 0.8, zr, zr + roof_h));
                z = zr + roof_h - 0.1;
            }
            let finial = body_h * 1.5;
            parts.push(rod_between(
                [0.0, 0.0, z - 0.2],
                [0.0, 0.0, z + finial],
                0.15,
                12,
            ));
            json!({ "style": style, "tiers": tiers, "base_width": w0, "tier_height": body_h, "eave_ratio": eave })
        }
        "lattice" => {
            let h = length(rng, 30.0, 80.0);
            let a0 = len(h * ratio(rng, 0.15, 0.25));
            let waist = ratio(rng, 0.6, 0.8);
            let a1 = len(a0 * ratio(rng, 0.12, 0.25));
            let lw = len(a0 * ratio(rng, 0.15, 0.3));
            let deck1 = ratio(rng, 0.15, 0.25);
            let deck2 = ratio(rng, 0.4, 0.55);
            let zw = h * waist;
            // Half-width of the legs' outer edges at height z: linear from a0 to a1.
            let half = |z: f64| a0 + (a1 - a0) * z / zw;
            for (sx, sy) in [(-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0), (1.0, 1.0)] {
                let (b, t) = (a0 - lw / 2.0, a1 - lw * 0.15);
                parts.push(post(
                    [sx * b, sy * b],
                    [sx * t, sy * t],
                    lw,
                    lw * 0.3,
                    0.0,
                    zw,
                ));
            }
            for d in [deck1, deck2] {
                let z = zw * d;
                let a = half(z) + 0.5;
                parts.push(box_between([-a, -a, z - 0.6], [a, a, z + 0.6]));
            }
            parts.push(post(
                [0.0, 0.0],
                [0.0, 0.0],
                2.0 * a1,
                a1 * 0.6,
                zw - 1.0,
                h * 0.95,
            ));
            parts.push(rod_between(
                [0.0, 0.0, h * 0.95 - 0.5],
                [0.0, 0.0, h],
                a1 * 0.15,
                8,
            ));
            json!({ "style": style, "height": h, "base_half_width": a0, "waist": waist, "leg_width": lw })
        }
        _ => {
            let round = chance(rng, 0.6);
            let r = length(rng, 3.0, 7.0);
            let h = length(rng, 10.0, 25.0);
            let batter = len(r * ratio(rng, 0.1, 0.25));
            let merlons = int(rng, 8, 16);
            let roofed = chance(rng, 0.5);
            let shape = if round { "round" } else { "box" };
            let base_h = len(h * 0.15);
            // A battered (sloping) footing, wider at the ground.
            if round {
                parts.push(frustum_between(
                    [0.0, 0.0, 0.0],
                    [0.0, 0.0, base_h],
                    r + batter,
                    r,
                    32,
                ));
            } else {
                parts.push(hip_roof(2.0 * (r + batter), 2.0 * r, 0.0, base_h));
            }
            parts.push(section(shape, 2.0 * r, base_h - 0.01, h));
            let m = (TAU * r / merlons as f64 * 0.5).min(1.5);
            for i in 0..merlons {
                let a = TAU * i as f64 / merlons as f64;
                let block =
                    box_between([r - 0.8, -m / 2.0, h - 0.01], [r + 0.05, m / 2.0, h + 1.2]);
                parts.push(if round {
                    rotate_z(block, a)
                } else {
                    // A square keep's merlons run along its four walls.
                    let side = i % 4;
                    let k = (i / 4) as f64;
                    let per = merlons.div_ceil(4) as f64;
                    let t = -r + 2.0 * r * (k + 0.5) / per;
                    let b = box_between(
                        [r - 0.8, t - m / 4.0, h - 0.01],
                        [r + 0.05, t + m / 4.0, h + 1.2],
                    );
                    rotate_z(b, TAU * side as f64 / 4.0)
                });
            }
            if roofed {
                parts.push(roof(
                    if round { 32 } else { 4 },
                    r * 0.95,
                    h - 0.01,
                    r * 1.5,
                ));
            }
            json!({ "style": style, "shape": shape, "radius": r, "height": h, "merlons": merlons, "roofed": roofed })
        }
    };
    (settle(parts), params)
}
