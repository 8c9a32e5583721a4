//! Furniture categories: bed, bench, cabinet and sofa, built from boxes, posts and rounded
//! cushions. Long sides run along x.

use super::catalog::{chance, int, len, length, ratio};
use super::category::pick;
use super::parts::{cylinder_z, parallelepiped, post, rounded_box, scale, settle};
use super::primitives::box_between;
use rand::RngCore;
use serde_json::{json, Value};
use uop_geometry::mesh::Mesh;

/// Four legs of side `w` under the rectangle `±hx × ±hy`, inset by `inset`, from z = 0 to
/// `top`; square, or round when `round`.
fn corner_legs(hx: f64, hy: f64, inset: f64, w: f64, top: f64, round: bool) -> Vec<Mesh> {
    let mut legs = Vec::with_capacity(4);
    for sy in [-1.0, 1.0] {
        for sx in [-1.0, 1.0] {
            let (x, y) = (sx * (hx - inset - w / 2.0), sy * (hy - inset - w / 2.0));
            legs.push(leg(x, y, w, top, round));
        }
    }
    legs
}

fn leg(x: f64, y: f64, w: f64, top: f64, round: bool) -> Mesh {
    if round {
        cylinder_z(x, y, 0.0, w / 2.0, top, 16)
    } else {
        box_between(
            [x - w / 2.0, y - w / 2.0, 0.0],
            [x + w / 2.0, y + w / 2.0, top],
        )
    }
}

/// A bed: frame on legs or on a solid (optionally drawered) base, a mattress, a headboard at
/// -y (panel, posts or rounded), an optional footboard and pillows.
pub(crate) fn bed<R: RngCore + ?Sized>(rng: &mut R) -> (Mesh, Value) {
    let style = pick(rng, &["legs", "platform", "drawers"]);
    let headboard = pick(rng, &["panel", "posts", "rounded"]);
    let width = length(rng, 0.9, 2.0);
    let long = length(rng, 1.9, 2.2);
    let frame_top = length(rng, 0.25, 0.45);
    // Drawers need a base tall enough to hold them; legs need room under the frame.
    let frame_t = match style {
        "legs" => len(frame_top * ratio(rng, 0.3, 0.55)),
        "drawers" => len(frame_top * ratio(rng, 0.2, 0.3)),
        _ => len(frame_top * ratio(rng, 0.3, 0.7)),
    };
    let mattress_t = length(rng, 0.15, 0.3);
    let inset = length(rng, 0.0, 0.04);
    let hb_t = length(rng, 0.03, 0.08);
    let hb_h = length(rng, 0.3, 0.9);
    let footboard = chance(rng, 0.5);
    let fb_h = length(rng, 0.05, 0.35);
    let leg_w = length(rng, 0.04, 0.09);
    let leg_inset = length(rng, 0.0, 0.1);
    let recess = length(rng, 0.0, 0.06);
    let round_mattress = chance(rng, 0.5);
    let e = ratio(rng, 0.15, 0.35);
    let pillows = if chance(rng, 0.8) {
        if width < 1.3 {
            1
        } else {
            2
        }
    } else {
        0
    };

    let (hx, hy) = (width / 2.0, long / 2.0);
    let under = frame_top - frame_t;
    let mut parts = vec![box_between([-hx, -hy, under], [hx, hy, frame_top])];
    let mut drawers = 0;
    if style == "legs" {
        parts.extend(corner_legs(hx, hy, leg_inset, leg_w, under, false));
        if width > 1.4 {
            for sx in [-1.0, 1.0] {
                let x = sx * (hx - leg_inset - leg_w / 2.0);
                parts.push(leg(x, 0.0, leg_w, under, false));
            }
        }
    } else {
        parts.push(box_between(
            [-hx + recess, -hy + recess, 0.0],
            [hx - recess, hy - recess, under],
        ));
        if style == "drawers" {
            drawers = int(rng, 2, 3);
            let seg = (long - 2.0 * recess - 0.2) / drawers as f64;
            for sx in [-1.0, 1.0] {
                let x_face = sx * (hx - recess);
                for i in 0..drawers {
                    let y0 = -hy + recess + 0.1 + seg * i as f64 + 0.005;
                    let (xa, xb) = (x_face - sx * 0.005, x_face + sx * 0.02);
                    parts.push(box_between(
                        [xa.min(xb), y0, 0.03],
                        [xa.max(xb), y0 + seg - 0.01, under - 0.02],
                    ));
                }
            }
        }
    }
    let top = frame_top + mattress_t + hb_h;
    let (hy0, hy1) = (-hy - hb_t / 2.0, -hy + hb_t / 2.0);
    let post_w = len(leg_w * 1.2);
    match headboard {
        "posts" => {
            for sx in [-1.0, 1.0] {
                let x = sx * (hx - post_w / 2.0);
                parts.push(box_between(
                    [x - post_w / 2.0, hy0, 0.0],
                    [x + post_w / 2.0, hy1, top + 0.05],
                ));
            }
            parts.push(box_between(
                [-hx + post_w / 2.0, hy0 + hb_t * 0.2, frame_top],
                [hx - post_w / 2.0, hy1 - hb_t * 0.2, top - 0.03],
            ));
        }
        "rounded" => {
            let rz = len(hb_h * 0.4);
            parts.push(box_between([-hx, hy0, 0.0], [hx, hy1, top - rz]));
            parts.push(rounded_box(
                [-hx, hy0, top - 2.0 * rz],
                [hx, hy1, top],
                1.0,
                0.2,
            ));
        }
        _ => parts.push(box_between([-hx, hy0, 0.0], [hx, hy1, top])),
    }
    let foot_y = if footboard {
        let t = hb_t * 0.8;
        parts.push(box_between(
            [-hx, hy - t / 2.0, 0.0],
            [hx, hy + t / 2.0, frame_top + mattress_t * 0.5 + fb_h],
        ));
        hy - t / 2.0
    } else {
        hy
    };
    let m_lo = [-hx + inset, hy1, frame_top - 0.01];
    let m_hi = [hx - inset, foot_y - inset, frame_top + mattress_t];
    parts.push(if round_mattress {
        rounded_box(m_lo, m_hi, e, e)
    } else {
        box_between(m_lo, m_hi)
    });
    if pillows > 0 {
        let pw = ((width - 2.0 * inset) / pillows as f64 - 0.06).min(0.75);
        for i in 0..pillows {
            let cx = -hx + inset + (width - 2.0 * inset) * (i as f64 + 0.5) / pillows as f64;
            let z0 = frame_top + mattress_t - 0.03;
            parts.push(rounded_box(
                [cx - pw / 2.0, hy1 + 0.05, z0],
                [cx + pw / 2.0, hy1 + 0.45, z0 + 0.14],
                0.6,
                0.5,
            ));
        }
    }
    (
        settle(parts),
        json!({
            "style": style, "headboard": headboard, "width": width, "length": long,
            "frame_top": frame_top, "frame_thickness": frame_t, "mattress_thickness": mattress_t,
            "rounded_mattress": round_mattress, "headboard_height": hb_h,
            "headboard_thickness": hb_t, "footboard": footboard, "footboard_height": fb_h,
            "leg_width": leg_w, "drawers_per_side": drawers, "pillows": pillows,
        }),
    )
}

/// A bench: a seat (solid or slatted) on four or six legs, two solid ends or splayed trestle
/// legs, with an optional tilted backrest (panel or slats) and arms.
pub(crate) fn bench<R: RngCore + ?Sized>(rng: &mut R) -> (Mesh, Value) {
    let style = pick(rng, &["four_legs", "six_legs", "slab_ends", "trestle"]);
    let long = length(rng, 0.9, 2.0);
    let depth = length(rng, 0.3, 0.5);
    let seat_h = length(rng, 0.4, 0.5);
    let seat_t = length(rng, 0.03, 0.08);
    let slats = if chance(rng, 0.3) { int(rng, 3, 5) } else { 0 };
    let leg_w = length(rng, 0.04, 0.08);
    let inset_x = length(rng, 0.02, 0.15);
    let inset_y = length(rng, 0.0, 0.05);
    let round_legs = chance(rng, 0.4);
    let end_t = length(rng, 0.04, 0.1);
    let stretcher = chance(rng, 0.5);
    let back = chance(rng, 0.5);
    let tilt = ratio(rng, 0.0, 0.26);
    let back_h = length(rng, 0.3, 0.5);
    let back_t = length(rng, 0.025, 0.05);
    let back_style = pick(rng, &["panel", "slats"]);
    let arms = back && chance(rng, 0.4);

    // Under a backrest the legs come out to the edge, as the back's weight leans over it.
    let inset_y = if back { 0.0 } else { inset_y };
    let (hx, hy) = (long / 2.0, depth / 2.0);
    let under = seat_h - seat_t;
    let mut parts = Vec::new();
    if slats > 0 {
        let gap = 0.01;
        let w = (depth - gap * (slats - 1) as f64) / slats as f64;
        for i in 0..slats {
            let y0 = -hy + i as f64 * (w + gap);
            parts.push(box_between([-hx, y0, under], [hx, y0 + w, seat_h]));
        }
        // Cross battens under the slats hold them together, as on a real slatted bench.
        for sx in [-1.0, 1.0] {
            let x = sx * (hx - inset_x - leg_w / 2.0);
            parts.push(box_between(
                [x - 0.03, -hy, under - 0.03],
                [x + 0.03, hy, under + 0.001],
            ));
        }
    } else {
        parts.push(box_between([-hx, -hy, under], [hx, hy, seat_h]));
    }
    let leg_top = under - if slats > 0 { 0.03 } else { 0.0 };
    match style {
        "four_legs" | "six_legs" => {
            parts.extend(corner_legs(
                hx - inset_x,
                hy,
                inset_y,
                leg_w,
                leg_top,
                round_legs,
            ));
            if style == "six_legs" {
                for sy in [-1.0, 1.0] {
                    parts.push(leg(
                        0.0,
                        sy * (hy - inset_y - leg_w / 2.0),
                        leg_w,
                        leg_top,
                        round_legs,
                    ));
                }
            }
        }
        "slab_ends" => {
            let py = hy * 0.9;
            for sx in [-1.0, 1.0] {
                let x = sx * (hx - inset_x);
                let (xa, xb) = (x, x - sx * end_t);
                parts.push(box_between(
                    [xa.min(xb), -py, 0.0],
                    [xa.max(xb), py, leg_top],
                ));
            }
            if stretcher {
                parts.push(box_between(
                    [-hx + inset_x, -0.02, 0.1],
                    [hx - inset_x, 0.02, 0.2],
                ));
            }
        }
        _ => {
            // Trestle: per end, two legs splayed out towards the floor, and a stretcher.
            for sx in [-1.0, 1.0] {
                let x = sx * (hx - inset_x - leg_w / 2.0);
                for sy in [-1.0, 1.0] {
                    parts.push(post(
                        [x, sy * (hy - leg_w / 2.0)],
                        [x, sy * hy * 0.3],
                        leg_w,
                        leg_w,
                        0.0,
                        leg_top,
                    ));
                }
            }
            parts.push(box_between(
                [-hx + inset_x, -0.025, leg_top * 0.35],
                [hx - inset_x, 0.025, leg_top * 0.35 + 0.05],
            ));
        }
    }
    if back {
        // Leaning back (towards -y) by `tilt`: `up` along the back, `thick` across it.
        let (s, c) = (tilt.sin(), tilt.cos());
        let up = [0.0, -s, c];
        let thick = [0.0, c, s];
        let o = [-hx, -hy, seat_h - seat_t * 0.5];
        let rise = back_h + seat_t * 0.5;
        if back_style == "panel" {
            parts.push(parallelepiped(
                o,
                [long, 0.0, 0.0],
                scale(thick, back_t),
                scale(up, rise),
            ));
        } else {
            let pw = 0.05;
            for x0 in [-hx, hx - pw] {
                parts.push(parallelepiped(
                    [x0, o[1], o[2]],
                    [pw, 0.0, 0.0],
                    scale(thick, back_t),
                    scale(up, rise),
                ));
            }
            for k in [0.45, 0.8] {
                let at = [
                    -hx + pw * 0.5,
                    o[1] - s * rise * k + thick[1] * back_t * 0.2,
                    o[2] + c * rise * k,
                ];
                parts.push(parallelepiped(
                    at,
                    [long - pw, 0.0, 0.0],
                    scale(thick, back_t * 0.6),
                    scale(up, rise * 0.18),
                ));
            }
        }
        if arms {
            for sx in [-1.0, 1.0] {
                let x = sx * (hx - 0.025);
                parts.push(box_between(
                    [x - 0.025, hy - 0.06, seat_h],
                    [x + 0.025, hy - 0.01, seat_h + 0.22],
                ));
                parts.push(box_between(
                    [x - 0.03, -hy, seat_h + 0.2],
                    [x + 0.03, hy, seat_h + 0.24],
                ));
            }
        }
    }
    (
        settle(parts),
        json!({
            "style": style, "length": long, "depth": depth, "seat_height": seat_h,
            "seat_thickness": seat_t, "slats": slats, "leg_width": leg_w, "round_legs": round_legs,
            "backrest": back, "back_style": back_style, "back_tilt": tilt,
            "back_height": back_h, "arms": arms,
        }),
    )
}

/// A cabinet: a box body on no base, a plinth or legs, its front (-y) made of doors, drawers,
/// drawers over doors, or left open with shelves; optionally an overhanging top.
pub(crate) fn cabinet<R: RngCore + ?Sized>(rng: &mut R) -> (Mesh, Value) {
    let style = pick(rng, &["doors", "drawers", "mixed", "open_shelf"]);
    let base = pick(rng, &["none", "plinth", "legs"]);
    let w = length(rng, 0.4, 1.2);
    let d = length(rng, 0.35, 0.6);
    let h = length(rng, 0.5, 2.0);
    let base_h = match base {
        "plinth" => length(rng, 0.05, 0.12),
        "legs" => length(rng, 0.08, 0.2),
        _ => 0.0,
    };
    let recess = length(rng, 0.01, 0.05);
    let leg_w = length(rng, 0.03, 0.05);
    let overhang = if chance(rng, 0.3) {
        length(rng, 0.01, 0.03)
    } else {
        0.0
    };
    let top_t = length(rng, 0.02, 0.04);
    let ft = length(rng, 0.015, 0.022);
    let border = length(rng, 0.01, 0.03);
    let n_doors = if w > 0.8 || (w > 0.55 && chance(rng, 0.5)) {
        2
    } else {
        1
    };
    let n_drawers = int(rng, 2, 6);
    let n_shelves = int(rng, 1, 4);
    let board = length(rng, 0.015, 0.03);

    let (hx, hy) = (w / 2.0, d / 2.0);
    let mut parts = Vec::new();
    match base {
        "plinth" => parts.push(box_between(
            [-hx + recess, -hy + recess, 0.0],
            [hx - recess, hy, base_h],
        )),
        "legs" => parts.extend(corner_legs(hx, hy, 0.02, leg_w, base_h, chance(rng, 0.5))),
        _ => {}
    }
    let y_f = -hy;
    let (fy0, fy1) = (y_f - ft, y_f + 0.002);
    let (fx0, fx1) = (-hx + border, hx - border);
    let (fz0, fz1) = (base_h + border, h - border);
    let gap = 0.003;
    let door = |parts: &mut Vec<Mesh>, z0: f64, z1: f64| {
        let dw = (fx1 - fx0) / n_doors as f64;
        for i in 0..n_doors {
            let x0 = fx0 + dw * i as f64 + gap / 2.0;
            let x1 = x0 + dw - gap;
            parts.push(box_between(
                [x0, fy0, z0 + gap / 2.0],
                [x1, fy1, z1 - gap / 2.0],
            ));
            // The handle sits by the edge the door opens from.
            let hx_ = if n_doors == 2 && i == 0 {
                x1 - 0.03
            } else {
                x0 + 0.03
            };
            let zc = (z0 + z1) / 2.0;
            let hl = ((z1 - z0) * 0.25).min(0.15);
            parts.push(box_between(
                [hx_ - 0.006, fy0 - 0.025, zc - hl / 2.0],
                [hx_ + 0.006, fy0 + 0.001, zc + hl / 2.0],
            ));
        }
    };
    let drawer = |parts: &mut Vec<Mesh>, z0: f64, z1: f64| {
        parts.push(box_between(
            [fx0, fy0, z0 + gap / 2.0],
            [fx1, fy1, z1 - gap / 2.0],
        ));
        let zc = (z0 + z1) / 2.0;
        let hl = ((fx1 - fx0) * 0.3).min(0.2);
        parts.push(box_between(
            [-hl / 2.0, fy0 - 0.025, zc - 0.006],
            [hl / 2.0, fy0 + 0.001, zc + 0.006],
        ));
    };
    let mut drawers_used = 0;
    if style == "open_shelf" {
        let t = board;
        parts.push(box_between([-hx, -hy, base_h], [-hx + t, hy, h]));
        parts.push(box_between([hx - t, -hy, base_h], [hx, hy, h]));
        parts.push(box_between(
            [-hx + t * 0.5, -hy, base_h],
            [hx - t * 0.5, hy, base_h + t],
        ));
        parts.push(box_between(
            [-hx + t * 0.5, -hy, h - t],
            [hx - t * 0.5, hy, h],
        ));
        parts.push(box_between(
            [-hx + t * 0.5, hy - 0.008, base_h + t * 0.5],
            [hx - t * 0.5, hy, h - t * 0.5],
        ));
        for i in 1..=n_shelves {
            let z = base_h + (h - base_h) * i as f64 / (n_shelves + 1) as f64;
            parts.push(box_between(
                [-hx + t * 0.5, -hy + 0.01, z - t / 2.0],
                [hx - t * 0.5, hy - 0.004, z + t / 2.0],
            ));
        }
    } else {
        parts.push(box_between([-hx, -hy, base_h], [hx, hy, h]));
        let span = fz1 - fz0;
        match style {
            "doors" => door(&mut parts, fz0, fz1),
            "drawers" => {
                drawers_used = n_drawers.min(((span / 0.1) as usize).max(1));
                let dh = span / drawers_used as f64;
                for i in 0..drawers_used {
                    drawer(&mut parts, fz0 + dh * i as f64, fz0 + dh * (i + 1) as f64);
                }
            }
            _ => {
                drawers_used = if span > 0.6 { 2 } else { 1 };
                let dh = (span * 0.2).min(0.2);
                let split = fz1 - dh * drawers_used as f64;
                for i in 0..drawers_used {
                    drawer(
                        &mut parts,
                        split + dh * i as f64,
                        split + dh * (i + 1) as f64,
                    );
                }
                door(&mut parts, fz0, split);
            }
        }
    }
    let total_h = if overhang > 0.0 {
        parts.push(box_between(
            [-hx - overhang, -hy - overhang - ft, h - 0.002],
            [hx + overhang, hy, h + top_t],
        ));
        h + top_t
    } else {
        h
    };
    (
        settle(parts),
        json!({
            "style": style, "base": base, "width": w, "depth": d, "height": total_h,
            "body_height": h, "base_height": base_h, "doors": n_doors,
            "drawers": drawers_used, "shelves": if style == "open_shelf" { n_shelves } else { 0 },
            "top_overhang": overhang,
        }),
    )
}

/// A sofa: a seat base, a backrest at +y, 0-2 arms, seat cushions (one per seat) and optional
/// back cushions, on legs or on the floor; the sectional adds a chaise extension towards -y.
pub(crate) fn sofa<R: RngCore + ?Sized>(rng: &mut R) -> (Mesh, Value) {
    let style = pick(
        rng,
        &["three_seater", "loveseat", "armless", "chaise", "sectional"],
    );
    let (seats, arms) = match style {
        "three_seater" | "sectional" => (3, 2),
        "loveseat" => (2, 2),
        "armless" => (int(rng, 2, 3), 0),
        _ => (int(rng, 2, 3), 1),
    };
    let seat_w = length(rng, 0.5, 0.7);
    let arm_w = length(rng, 0.1, 0.28);
    let d = length(rng, 0.8, 1.0);
    let leg_h = if chance(rng, 0.6) {
        length(rng, 0.05, 0.15)
    } else {
        0.0
    };
    let seat_h = length(rng, 0.4, 0.48);
    let cush_t = length(rng, 0.1, 0.18);
    let back_t = length(rng, 0.15, 0.3);
    let back_top = length(rng, 0.7, 0.95);
    let arm_top = len(seat_h + length(rng, 0.1, 0.25));
    let rolled_arms = chance(rng, 0.4);
    let back_cushions = chance(rng, 0.6);
    let e = ratio(rng, 0.15, 0.3);
    let ext = length(rng, 0.5, 0.8);
    let ext_right = chance(rng, 0.5);

    let inner = seats as f64 * seat_w;
    let w = inner + arms as f64 * arm_w;
    let x0 = -w / 2.0;
    let xs0 = x0 + if arms > 0 { arm_w } else { 0.0 };
    let hy = d / 2.0;
    let base_top = seat_h - cush_t;
    let mut parts = vec![
        box_between([xs0, -hy, leg_h], [xs0 + inner, hy, base_top]),
        box_between([x0, hy - back_t, leg_h], [-x0, hy, back_top]),
    ];
    for a in 0..arms {
        let ax0 = if a == 0 { x0 } else { -x0 - arm_w };
        parts.push(box_between([ax0, -hy, leg_h], [ax0 + arm_w, hy, arm_top]));
        if rolled_arms {
            parts.push(rounded_box(
                [ax0 - 0.02, -hy, arm_top - 0.06],
                [ax0 + arm_w + 0.02, hy, arm_top + 0.06],
                1.0,
                0.3,
            ));
        }
    }
    for i in 0..seats {
        let cx0 = xs0 + seat_w * i as f64 + 0.005;
        parts.push(rounded_box(
            [cx0, -hy + 0.01, base_top - 0.01],
            [cx0 + seat_w - 0.01, hy - back_t + 0.01, seat_h],
            e,
            e,
        ));
        if back_cushions {
            parts.push(rounded_box(
                [cx0, hy - back_t - 0.15, seat_h - 0.02],
                [cx0 + seat_w - 0.01, hy - back_t + 0.03, back_top - 0.03],
                e,
                e,
            ));
        }
    }
    let mut legs = vec![
        (x0 + 0.06, -hy + 0.06),
        (-x0 - 0.06, -hy + 0.06),
        (x0 + 0.06, hy - 0.06),
        (-x0 - 0.06, hy - 0.06),
    ];
    if style == "sectional" {
        let ex0 = if ext_right { xs0 + inner - seat_w } else { xs0 };
        parts.push(box_between(
            [ex0, -hy - ext, leg_h],
            [ex0 + seat_w, -hy + 0.01, base_top],
        ));
        parts.push(rounded_box(
            [ex0 + 0.005, -hy - ext + 0.01, base_top - 0.01],
            [ex0 + seat_w - 0.005, -hy + 0.02, seat_h],
            e,
            e,
        ));
        legs.push((ex0 + 0.06, -hy - ext + 0.06));
        legs.push((ex0 + seat_w - 0.06, -hy - ext + 0.06));
    }
    if leg_h > 0.0 {
        for (x, y) in legs {
            parts.push(cylinder_z(x, y, 0.0, 0.025, leg_h + 0.005, 16));
        }
    }
    (
        settle(parts),
        json!({
            "style": style, "seats": seats, "arms": arms, "seat_width": seat_w,
            "arm_width": arm_w, "depth": d, "leg_height": leg_h, "seat_height": seat_h,
            "cushion_thickness": cush_t, "back_thickness": back_t, "back_top": back_top,
            "arm_top": arm_top, "rolled_arms": rolled_arms, "back_cushions": back_cushions,
            "extension": if style == "sectional" { ext } else { 0.0 },
        }),
    )
}
