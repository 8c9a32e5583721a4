//! Container categories: basket, jar and pot. Open containers are revolved cups (one closed
//! part whose hollow is the inside of a single surface, as the mug's body) or walls around a
//! floor, each wall a closed slab.

use super::catalog::{chance, int, len, length, ratio};
use super::category::pick;
use super::parts::{
    cup, cylinder_z, hull_or_box, mirror_x, parallelepiped, revolve, rotate_z, settle, shell,
};
use super::primitives::{box_between, torus, translate, uv_sphere};
use super::shapes::torus_segment;
use rand::RngCore;
use serde_json::{json, Value};
use std::f64::consts::{FRAC_PI_2, PI};
use uop_geometry::mesh::Mesh;

/// A wall slab between two horizontal segments: the bottom one `b0..b1` at z = 0 and the top
/// one `t0..t1` at `h`, each thickened by `inward` (a unit xy vector times the thickness).
fn wall(b: [[f64; 2]; 2], t: [[f64; 2]; 2], inward: [f64; 2], h: f64) -> Mesh {
    let mut pts = Vec::with_capacity(8);
    for (seg, z) in [(b, 0.0), (t, h)] {
        for p in seg {
            pts.push([p[0], p[1], z]);
            pts.push([p[0] + inward[0], p[1] + inward[1], z]);
        }
    }
    hull_or_box(&pts)
}

/// A basket: a round (revolved, optionally rimmed and banded) or rectangular (flared walls on
/// a floor) open container, with an arched torus handle, a box-frame handle, two small side
/// loops, or no handle.
pub(crate) fn basket<R: RngCore + ?Sized>(rng: &mut R) -> (Mesh, Value) {
    let style = pick(rng, &["round", "rectangular"]);
    let handle = pick(rng, &["arch", "frame", "side_loops", "none"]);
    let wall_t = length(rng, 0.005, 0.01);
    let tube = length(rng, 0.006, 0.012);
    let loop_r = length(rng, 0.025, 0.045);
    let frame_h = length(rng, 0.1, 0.25);
    let (mut parts, h, half_x, half_y, dims) = if style == "round" {
        let rt = length(rng, 0.1, 0.22);
        let rb = len(rt * ratio(rng, 0.7, 0.95));
        let h = len(rt * ratio(rng, 0.5, 1.3));
        let rim = if chance(rng, 0.5) {
            length(rng, 0.006, 0.012)
        } else {
            0.0
        };
        let bands = int(rng, 0, 3);
        let mut parts = vec![cup(rb, rt, h, wall_t, wall_t, 48)];
        if rim > 0.0 {
            parts.push(shell(
                rt + rim,
                rt + rim,
                h - 2.0 * rim,
                h,
                rim + wall_t / 2.0,
                48,
            ));
        }
        for i in 1..=bands {
            // Woven bands hug the outside of the tapering wall.
            let z = h * i as f64 / (bands + 1) as f64;
            let r = rb + (rt - rb) * z / h;
            parts.push(translate(torus(r, 0.004, 48, 8), [0.0, 0.0, z]));
        }
        let dims = json!({ "top_radius": rt, "bottom_radius": rb, "height": h, "rim": rim, "bands": bands });
        (parts, h, rt - wall_t / 2.0, rt - wall_t / 2.0, dims)
    } else {
        let wx = length(rng, 0.25, 0.5);
        let wy = len(wx * ratio(rng, 0.55, 0.9));
        let h = length(rng, 0.1, 0.3);
        let flare = len(h * ratio(rng, 0.0, 0.15));
        let (bx, by) = (wx / 2.0, wy / 2.0);
        let (tx, ty) = (bx + flare, by + flare);
        let mut parts = vec![box_between([-bx, -by, 0.0], [bx, by, wall_t])];
        for s in [-1.0, 1.0] {
            parts.push(wall(
                [[s * bx, -by], [s * bx, by]],
                [[s * tx, -ty], [s * tx, ty]],
                [-s * wall_t, 0.0],
                h,
            ));
            parts.push(wall(
                [[-bx, s * by], [bx, s * by]],
                [[-tx, s * ty], [tx, s * ty]],
                [0.0, -s * wall_t],
                h,
            ));
        }
        let dims = json!({ "width": wx, "depth": wy, "height": h, "flare": flare });
        (parts, h, tx - wall_t / 2.0, ty - wall_t / 2.0, dims)
    };
    // Handles span the shorter rim direction; built along x, turned onto y when that is it.
    let across_y = half_y < half_x;
    let span = half_x.min(half_y);
    let turn = |m: Mesh| if across_y { rotate_z(m, FRAC_PI_2) } else { m };
    match handle {
        "arch" => {
            let arch = torus_segment([0.0, 0.0, h - 2.0 * tube], span, tube, 0.0, PI, 24, 8);
            parts.push(turn(arch));
        }
        "frame" => {
            let t = 2.0 * tube;
            for s in [-1.0, 1.0] {
                let x = s * span;
                parts.push(turn(box_between(
                    [x - t / 2.0, -t / 2.0, h - 0.03],
                    [x + t / 2.0, t / 2.0, h + frame_h],
                )));
            }
            parts.push(turn(box_between(
                [-span - t / 2.0, -t / 2.0, h + frame_h - t],
                [span + t / 2.0, t / 2.0, h + frame_h],
            )));
        }
        "side_loops" => {
            // Loops stand in the plane of the wall they sit on, at the ends of the long axis.
            let (long, on_y) = if across_y {
                (half_x, false)
            } else {
                (half_y, true)
            };
            for s in [-1.0, 1.0] {
                let lp = torus_segment([0.0, 0.0, 0.0], loop_r, tube * 0.8, 0.0, PI, 12, 8);
                let lp = if on_y { lp } else { rotate_z(lp, FRAC_PI_2) };
                let at = if on_y {
                    [0.0, s * long, h - tube]
                } else {
                    [s * long, 0.0, h - tube]
                };
                parts.push(translate(lp, at));
            }
        }
        _ => {}
    }
    let mut params =
        json!({ "style": style, "handle": handle, "wall": wall_t, "handle_tube": tube });
    merge(&mut params, dims);
    (settle(parts), params)
}

/// Copies the fields of `extra` into `params` (both JSON objects).
fn merge(params: &mut Value, extra: Value) {
    if let (Some(p), Value::Object(e)) = (params.as_object_mut(), extra) {
        p.extend(e);
    }
}

/// A jar: a revolved body (mason: straight with a short shoulder; apothecary: a tall
/// shoulder to a narrow neck; round: an ellipse cut flat at the bottom; hex: a six- or
/// eight-sided mason) with a lid (screw cap, disc with a knob, or a domed lid).
pub(crate) fn jar<R: RngCore + ?Sized>(rng: &mut R) -> (Mesh, Value) {
    let style = pick(rng, &["mason", "apothecary", "round", "hex"]);
    let r = length(rng, 0.035, 0.09);
    let n = if style == "hex" {
        if chance(rng, 0.5) {
            6
        } else {
            8
        }
    } else {
        int(rng, 32, 48)
    };
    let neck_h = length(rng, 0.01, 0.025);
    let chamfer = length(rng, 0.002, 0.006);
    let lid_h = length(rng, 0.012, 0.025);
    let lid_extra = length(rng, 0.002, 0.012);
    let knob_r = length(rng, 0.008, 0.015);
    let mut profile = vec![[0.0, 0.0], [r - chamfer, 0.0], [r, chamfer]];
    let (body_h, neck_r) = match style {
        "round" => {
            let body_h = len(r * ratio(rng, 1.4, 2.2));
            let neck_r = len(r * ratio(rng, 0.5, 0.75));
            // An ellipse of semi-axes (r, az) centred at zc, cut at z = 0 where its radius is
            // 0.6 r and at the top where it meets the neck.
            let az = body_h / (0.8 + (1.0 - (neck_r / r).powi(2)).sqrt());
            let zc = 0.8 * az;
            let t0 = -(0.8f64).asin();
            let t1 = ((body_h - zc) / az).asin();
            profile = vec![[0.0, 0.0]];
            // The last arc point is the neck's foot, pushed below with the neck.
            for k in 0..12 {
                let t = t0 + (t1 - t0) * k as f64 / 12.0;
                profile.push([r * t.cos(), zc + az * t.sin()]);
            }
            (body_h, neck_r)
        }
        "apothecary" => {
            let total = len(r * ratio(rng, 1.8, 3.5));
            let neck_r = len(r * ratio(rng, 0.45, 0.65));
            let shoulder = len(r * ratio(rng, 0.3, 0.6));
            let body = total - shoulder;
            profile.push([r, body]);
            for k in 1..8 {
                let s = k as f64 / 8.0;
                let a = s * FRAC_PI_2;
                profile.push([neck_r + (r - neck_r) * a.cos(), body + shoulder * a.sin()]);
            }
            (total, neck_r)
        }
        _ => {
            let total = len(r * ratio(rng, 1.6, 3.2));
            let neck_r = len(r * ratio(rng, 0.75, 0.9));
            let shoulder = len(r * ratio(rng, 0.15, 0.3));
            let body = total - shoulder;
            profile.push([r, body]);
            for k in 1..6 {
                let s = k as f64 / 6.0;
                profile.push([
                    neck_r + (r - neck_r) * (1.0 + (PI * s).cos()) / 2.0,
                    body + shoulder * s,
                ]);
            }
            (total, neck_r)
        }
    };
    let top = body_h + neck_h;
    profile.push([neck_r, body_h]);
    profile.push([neck_r, top]);
    profile.push([0.0, top]);
    let mut parts = vec![revolve(&profile, n)];
    let lid_r = neck_r + lid_extra;
    let lid = match style {
        "mason" | "hex" => {
            parts.push(cylinder_z(0.0, 0.0, top - 0.6 * lid_h, lid_r, lid_h, 32));
            "screw_cap"
        }
        "apothecary" => {
            let t = lid_h * 0.5;
            parts.push(cylinder_z(0.0, 0.0, top - 0.002, lid_r, t, 32));
            parts.push(translate(
                uv_sphere(knob_r, 16, 8),
                [0.0, 0.0, top + t + knob_r * 0.8],
            ));
            "knob"
        }
        _ => {
            let z0 = top - 0.002;
            let mut p = vec![[0.0, z0], [lid_r, z0], [lid_r, z0 + lid_h * 0.4]];
            for k in 1..6 {
                let a = FRAC_PI_2 * k as f64 / 6.0;
                p.push([lid_r * a.cos(), z0 + lid_h * 0.4 + lid_h * 0.6 * a.sin()]);
            }
            p.push([0.0, z0 + lid_h]);
            parts.push(revolve(&p, 32));
            "dome"
        }
    };
    (
        settle(parts),
        json!({
            "style": style, "radius": r, "sides": n, "body_height": body_h, "neck_radius": neck_r,
            "neck_height": neck_h, "lid": lid, "lid_radius": lid_r, "lid_height": lid_h,
        }),
    )
}

/// Two C-shaped loop handles on ±x, like the mug's, their ends buried in the wall.
fn loop_handles(r: f64, wall: f64, a: f64, tube: f64, off: f64, z: f64) -> Vec<Mesh> {
    let cos_end = (-(wall / 2.0 + off) / a).max(-0.99);
    let phi = cos_end.acos();
    let h = torus_segment([r + off, 0.0, z], a, tube, -phi, phi, 12, 8);
    vec![mirror_x(h.clone()), h]
}

/// A pot: a stock pot (two loop handles), a saucepan (one long handle), a dutch oven (thick
/// walls, tab handles, always a lid) or a flower pot (tapered, with a lip and maybe a
/// saucer). Cooking pots may carry a lid with a knob.
pub(crate) fn pot<R: RngCore + ?Sized>(rng: &mut R) -> (Mesh, Value) {
    let style = pick(rng, &["stock_pot", "saucepan", "dutch_oven", "flower_pot"]);
    let n = int(rng, 32, 48);
    let lid_t = length(rng, 0.004, 0.008);
    let knob_r = length(rng, 0.01, 0.02);
    let knob_h = length(rng, 0.015, 0.025);
    let mut parts = Vec::new();
    let params = match style {
        "flower_pot" => {
            let rt = length(rng, 0.05, 0.2);
            let rb = len(rt * ratio(rng, 0.65, 0.85));
            let h = len(rt * ratio(rng, 0.8, 1.6));
            let wall = length(rng, 0.006, 0.012);
            let lip = if chance(rng, 0.7) {
                length(rng, 0.005, 0.015)
            } else {
                0.0
            };
            let lip_h = len(h * ratio(rng, 0.08, 0.15));
            let saucer = chance(rng, 0.5);
            let saucer_r = len(rb * ratio(rng, 1.15, 1.35));
            let saucer_h = length(rng, 0.015, 0.03);
            let lift = if saucer { 0.004 } else { 0.0 };
            let mut pot = vec![cup(rb, rt, h, wall, wall, n)];
            if lip > 0.0 {
                let r0 = rb + (rt - rb) * (h - lip_h) / h;
                pot.push(shell(r0 + lip, rt + lip, h - lip_h, h, lip + wall / 2.0, n));
            }
            parts.extend(pot.into_iter().map(|m| translate(m, [0.0, 0.0, lift])));
            if saucer {
                parts.push(cup(saucer_r, saucer_r * 1.08, saucer_h, 0.004, 0.004, n));
            }
            json!({
                "style": style, "top_radius": rt, "bottom_radius": rb, "height": h,
                "wall": wall, "lip": lip, "saucer": saucer, "lid": false,
            })
        }
        _ => {
            let (r, h, wall, floor) = match style {
                "stock_pot" => {
                    let r = length(rng, 0.09, 0.15);
                    (
                        r,
                        len(r * ratio(rng, 0.8, 1.4)),
                        length(rng, 0.003, 0.006),
                        length(rng, 0.004, 0.008),
                    )
                }
                "saucepan" => {
                    let r = length(rng, 0.07, 0.11);
                    (
                        r,
                        len(r * ratio(rng, 0.6, 1.0)),
                        length(rng, 0.003, 0.005),
                        length(rng, 0.004, 0.008),
                    )
                }
                _ => {
                    let r = length(rng, 0.11, 0.16);
                    (
                        r,
                        len(r * ratio(rng, 0.55, 0.8)),
                        length(rng, 0.006, 0.01),
                        length(rng, 0.008, 0.012),
                    )
                }
            };
            let lid = match style {
                "stock_pot" => chance(rng, 0.6),
                "saucepan" => chance(rng, 0.4),
                _ => true,
            };
            parts.push(cup(r, r, h, wall, floor, n));
            let handle_len = length(rng, 0.15, 0.22);
            let handle_tilt = ratio(rng, 0.0, 0.35);
            let a = length(rng, 0.02, 0.03);
            let tube = length(rng, 0.004, 0.007);
            let off = len(a * ratio(rng, 0.1, 0.4));
            let tab = length(rng, 0.03, 0.05);
            match style {
                "stock_pot" => parts.extend(loop_handles(r, wall, a, tube, off, h - a - 0.01)),
                "saucepan" => {
                    let (s, c) = (handle_tilt.sin(), handle_tilt.cos());
                    parts.push(parallelepiped(
                        [r - wall / 2.0, -0.012, h * 0.8],
                        [handle_len * c, 0.0, handle_len * s],
                        [0.0, 0.024, 0.0],
                        [-0.012 * s, 0.0, 0.012 * c],
                    ));
                }
                _ => {
                    for sx in [-1.0, 1.0] {
                        let (xa, xb) = (sx * (r - wall / 2.0), sx * (r + tab));
                        parts.push(box_between(
                            [xa.min(xb), -tab * 0.6, h - 0.03 - 0.012],
                            [xa.max(xb), tab * 0.6, h - 0.03],
                        ));
                    }
                }
            }
            if lid {
                parts.push(cylinder_z(0.0, 0.0, h - 0.002, r + 0.004, lid_t, n));
                parts.push(cylinder_z(0.0, 0.0, h + lid_t - 0.001, knob_r, knob_h, 16));
            }
            json!({
                "style": style, "radius": r, "height": h, "wall": wall, "floor": floor,
                "lid": lid, "handle_length": if style == "saucepan" { handle_len } else { 0.0 },
            })
        }
    };
    (settle(parts), params)
}
