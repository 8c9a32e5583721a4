//! Device categories: camera, laptop and printer. Each faces -y (the lens, the keyboard's
//! front edge, the paper output).

use super::catalog::{chance, len, length, ratio};
use super::category::pick;
use super::parts::{
    cylinder_z, frustum_between, hull_or_box, parallelepiped, rod_between, rounded_box, scale,
    settle, slab_xz,
};
use super::primitives::box_between;
use rand::RngCore;
use serde_json::{json, Value};
use std::f64::consts::FRAC_PI_2;
use uop_geometry::mesh::Mesh;

/// A rectangle `x0..x1 × z0..z1` with its two top corners rounded by `r` (the bottom stays
/// square so the part stands flat), as convex polygon points.
fn top_rounded_rect(x0: f64, x1: f64, z0: f64, z1: f64, r: f64) -> Vec<[f64; 2]> {
    let mut pts = vec![[x0, z0], [x1, z0]];
    for (cx, t0) in [(x1 - r, 0.0), (x0 + r, FRAC_PI_2)] {
        for i in 0..=4 {
            let t = t0 + FRAC_PI_2 * i as f64 / 4.0;
            pts.push([cx + r * t.cos(), z1 - r + r * t.sin()]);
        }
    }
    pts
}

/// A camera: a body with rounded top corners, a lens (mount ring, barrel, optional hood),
/// a grip on +x, a viewfinder hump and a shutter button; the compact has a stepped, short
/// lens and no hump.
pub(crate) fn camera<R: RngCore + ?Sized>(rng: &mut R) -> (Mesh, Value) {
    let style = pick(rng, &["dslr", "mirrorless", "compact"]);
    let (w, h, d, lens_r, lens_l) = match style {
        "dslr" => (
            length(rng, 0.12, 0.15),
            length(rng, 0.09, 0.11),
            length(rng, 0.06, 0.08),
            length(rng, 0.028, 0.04),
            length(rng, 0.04, 0.12),
        ),
        "mirrorless" => (
            length(rng, 0.11, 0.13),
            length(rng, 0.065, 0.085),
            length(rng, 0.035, 0.05),
            length(rng, 0.022, 0.032),
            length(rng, 0.03, 0.09),
        ),
        _ => (
            length(rng, 0.09, 0.11),
            length(rng, 0.055, 0.065),
            length(rng, 0.02, 0.035),
            length(rng, 0.012, 0.02),
            length(rng, 0.005, 0.03),
        ),
    };
    let grip_w = len(w * ratio(rng, 0.18, 0.28));
    let grip_d = if style == "compact" {
        length(rng, 0.002, 0.006)
    } else {
        length(rng, 0.008, 0.02)
    };
    let hump = style == "dslr" || (style == "mirrorless" && chance(rng, 0.6));
    let hump_w = len(w * ratio(rng, 0.3, 0.45));
    let hump_h = len(h * ratio(rng, 0.2, 0.3));
    let lens_x = len(w * ratio(rng, -0.1, 0.0));
    let lens_z = len(h * ratio(rng, 0.45, 0.5));
    let lens_r = lens_r.min(len(lens_z - 0.004));
    let lens_hood = style != "compact" && chance(rng, 0.3);
    // A lens reaching well past the body would tip the camera forward; like a real camera
    // with a long lens, it then rests on the lens barrel too (the barrel's lowest edge on the
    // table: the ring vertex at the bottom lies exactly at z = lens_z - lens_r = 0).
    let reach = lens_l + if lens_hood { 0.03 } else { 0.0 };
    let on_lens = reach > d;
    let lens_z = if on_lens { lens_r } else { lens_z };
    let corner = if style == "compact" {
        length(rng, 0.005, 0.012)
    } else {
        length(rng, 0.002, 0.008)
    };

    let hd = d / 2.0;
    let mut parts = vec![slab_xz(
        &top_rounded_rect(-w / 2.0, w / 2.0, 0.0, h, corner),
        -hd,
        hd,
    )];
    parts.push(rounded_box(
        [w / 2.0 - grip_w, -hd - grip_d, 0.003],
        [w / 2.0 + 0.002, hd - 0.004, h * 0.92],
        0.4,
        0.4,
    ));
    if hump {
        let (y0, y1) = (-hd + 0.005, hd - 0.003);
        let mut pts = Vec::new();
        for (hw, z, ya) in [
            (hump_w / 2.0, h - 0.005, y0),
            (hump_w / 4.0, h + hump_h, -hd * 0.4),
        ] {
            for x in [lens_x - hw, lens_x + hw] {
                pts.push([x, ya, z]);
                pts.push([x, y1, z]);
            }
        }
        parts.push(hull_or_box(&pts));
    }
    let face = -hd + 0.003;
    let tip = -hd - lens_l;
    let at = |y: f64| [lens_x, y, lens_z];
    if style == "compact" {
        let step = len(lens_l * 0.5);
        parts.push(rod_between(at(face), at(-hd - step), lens_r, 32));
        parts.push(rod_between(
            at(-hd - step + 0.001),
            at(tip),
            lens_r * 0.8,
            32,
        ));
    } else {
        // Neither the mount ring nor the hood may reach below the barrel's lowest line (the
        // table, for a resting lens) or below the body's bottom.
        let widest = if on_lens {
            lens_r * 0.95
        } else {
            lens_z - 0.002
        };
        let ring = (lens_r * 1.1).min(widest);
        parts.push(rod_between(at(face), at(-hd - 0.008), ring, 32));
        parts.push(rod_between(at(-hd - 0.007), at(tip), lens_r, 32));
        if lens_hood {
            parts.push(frustum_between(
                at(tip + 0.002),
                at(tip - 0.03),
                lens_r * 0.95,
                (lens_r * 1.2).min(widest),
                32,
            ));
        }
    }
    let bx = w / 2.0 - grip_w / 2.0;
    parts.push(cylinder_z(
        bx,
        -hd * 0.3,
        h * 0.92 - 0.001,
        0.005,
        0.006,
        12,
    ));
    (
        settle(parts),
        json!({
            "style": style, "width": w, "height": h, "depth": d, "lens_radius": lens_r,
            "lens_length": lens_l, "lens_offset_x": lens_x, "lens_height": lens_z,
            "grip_width": grip_w, "grip_depth": grip_d, "viewfinder_hump": hump,
            "hump_height": if hump { hump_h } else { 0.0 }, "lens_hood": lens_hood,
            "rests_on_lens": on_lens,
        }),
    )
}

/// A laptop opened at a random angle (70-130°): a base (box, or a wedge for the ultrabook)
/// on optional feet, keyboard and trackpad slabs, and a screen slab whose bottom edge is
/// buried in the base's rear (the hinge), plus rear vents for the gaming style.
pub(crate) fn laptop<R: RngCore + ?Sized>(rng: &mut R) -> (Mesh, Value) {
    let style = pick(rng, &["classic", "ultrabook", "gaming"]);
    let (w, d, base_t, screen_t) = match style {
        "classic" => (
            length(rng, 0.32, 0.38),
            length(rng, 0.22, 0.26),
            length(rng, 0.018, 0.028),
            length(rng, 0.006, 0.01),
        ),
        "ultrabook" => (
            length(rng, 0.29, 0.34),
            length(rng, 0.19, 0.23),
            length(rng, 0.012, 0.017),
            length(rng, 0.004, 0.007),
        ),
        _ => (
            length(rng, 0.35, 0.4),
            length(rng, 0.25, 0.29),
            length(rng, 0.025, 0.035),
            length(rng, 0.008, 0.012),
        ),
    };
    let front_t = if style == "ultrabook" {
        len(base_t * ratio(rng, 0.5, 0.8))
    } else {
        base_t
    };
    let angle_deg = ratio(rng, 70.0, 130.0);
    let screen_h = len(d * ratio(rng, 0.9, 1.0));
    let feet = chance(rng, if style == "gaming" { 0.8 } else { 0.5 });
    let foot_h = if feet { length(rng, 0.002, 0.004) } else { 0.0 };
    let keyboard = chance(rng, 0.7);

    let (hw, hd) = (w / 2.0, d / 2.0);
    let z0 = foot_h;
    let base_pts: Vec<[f64; 3]> = [(-hd, front_t), (hd, base_t)]
        .iter()
        .flat_map(|&(y, t)| [[-hw, y, z0], [hw, y, z0], [-hw, y, z0 + t], [hw, y, z0 + t]])
        .collect();
    let mut parts = vec![hull_or_box(&base_pts)];
    if feet {
        for sy in [-1.0, 1.0] {
            for sx in [-1.0, 1.0] {
                let (x, y) = (sx * (hw - 0.025), sy * (hd - 0.02));
                parts.push(box_between(
                    [x - 0.01, y - 0.006, 0.0],
                    [x + 0.01, y + 0.006, z0 + 0.001],
                ));
            }
        }
    }
    // The deck's height at y (the wedge rises linearly from front to back).
    let deck = |y: f64| z0 + front_t + (base_t - front_t) * (y + hd) / d;
    if keyboard {
        let (y0, y1) = (-hd + 0.42 * d, hd - 0.025);
        parts.push(hull_or_box(&[
            [-hw * 0.85, y0, deck(y0) - 0.001],
            [hw * 0.85, y0, deck(y0) - 0.001],
            [-hw * 0.85, y1, deck(y1) - 0.001],
            [hw * 0.85, y1, deck(y1) - 0.001],
            [-hw * 0.85, y0, deck(y0) + 0.0015],
            [hw * 0.85, y0, deck(y0) + 0.0015],
            [-hw * 0.85, y1, deck(y1) + 0.0015],
            [hw * 0.85, y1, deck(y1) + 0.0015],
        ]));
    }
    if style == "gaming" {
        parts.push(box_between(
            [-hw * 0.4, hd - 0.01, z0],
            [hw * 0.4, hd + 0.015, z0 + base_t - 0.002],
        ));
    }
    // Opening angle θ between base and screen: `up` runs along the screen, `back` through it.
    let th = angle_deg.to_radians();
    let up = [0.0, -th.cos(), th.sin()];
    let back = [0.0, th.sin(), th.cos()];
    let hinge = [-hw + 0.002, hd - screen_t, z0 + 0.75 * base_t];
    parts.push(parallelepiped(
        hinge,
        [w - 0.004, 0.0, 0.0],
        scale(up, screen_h),
        scale(back, screen_t),
    ));
    (
        settle(parts),
        json!({
            "style": style, "width": w, "depth": d, "base_thickness": base_t,
            "front_thickness": front_t, "screen_thickness": screen_t,
            "screen_height": screen_h, "open_angle_deg": angle_deg, "feet": feet,
            "keyboard": keyboard,
        }),
    )
}

/// A printer: a body with rounded top edges (front and back), and by style a tilted rear
/// paper input and a front output tray (inkjet), a paper cassette and output bin lip
/// (laser), or a scanner lid with an optional document feeder, control panel and trays
/// (all-in-one).
pub(crate) fn printer<R: RngCore + ?Sized>(rng: &mut R) -> (Mesh, Value) {
    let style = pick(rng, &["inkjet", "laser", "all_in_one"]);
    let (w, d, h) = match style {
        "inkjet" => (
            length(rng, 0.4, 0.5),
            length(rng, 0.25, 0.35),
            length(rng, 0.13, 0.2),
        ),
        "laser" => (
            length(rng, 0.35, 0.42),
            length(rng, 0.35, 0.45),
            length(rng, 0.22, 0.35),
        ),
        _ => (
            length(rng, 0.4, 0.5),
            length(rng, 0.35, 0.45),
            length(rng, 0.25, 0.42),
        ),
    };
    let corner = length(rng, 0.005, 0.03);
    let feet = chance(rng, 0.5);
    let tilt = ratio(rng, 0.2, 0.5);
    let tray_in = length(rng, 0.1, 0.2);
    let tray_out = length(rng, 0.03, 0.18);
    let out_z = ratio(rng, 0.25, 0.45);
    let adf = chance(rng, 0.5);
    let adf_h = length(rng, 0.04, 0.07);
    let panel_tilt = ratio(rng, 0.3, 0.6);
    let manual_feed = chance(rng, 0.4);

    let (hw, hd) = (w / 2.0, d / 2.0);
    let z0 = if feet { 0.01 } else { 0.0 };
    let body_h = if style == "all_in_one" {
        len(h * 0.75)
    } else {
        h
    };
    // The body's profile (rounded front and back top edges) lies in the yz-plane and is
    // extruded along x.
    let profile = top_rounded_rect(-hd, hd, z0, body_h, corner);
    let pts: Vec<[f64; 3]> = profile
        .iter()
        .flat_map(|p| [[-hw, p[0], p[1]], [hw, p[0], p[1]]])
        .collect();
    let mut parts = vec![hull_or_box(&pts)];
    if feet {
        for sy in [-1.0, 1.0] {
            for sx in [-1.0, 1.0] {
                let (x, y) = (sx * (hw - 0.03), sy * (hd - 0.03));
                parts.push(box_between(
                    [x - 0.015, y - 0.015, 0.0],
                    [x + 0.015, y + 0.015, z0 + 0.002],
                ));
            }
        }
    }
    let output_tray = |parts: &mut Vec<Mesh>| {
        let z = z0 + body_h * out_z;
        parts.push(box_between(
            [-hw * 0.35, -hd - tray_out, z],
            [hw * 0.35, -hd + 0.05, z + 0.004],
        ));
    };
    let cassette = |parts: &mut Vec<Mesh>| {
        parts.push(box_between(
            [-hw * 0.45, -hd - 0.012, z0 + 0.01],
            [hw * 0.45, -hd + 0.05, z0 + body_h * 0.3],
        ));
    };
    match style {
        "inkjet" => {
            let dir = [0.0, tilt.sin(), tilt.cos()];
            let across = [0.0, tilt.cos(), -tilt.sin()];
            parts.push(parallelepiped(
                [-hw * 0.38, hd - 0.04, body_h - 0.03],
                [0.76 * w, 0.0, 0.0],
                scale(dir, tray_in),
                scale(across, 0.005),
            ));
            output_tray(&mut parts);
        }
        "laser" => {
            cassette(&mut parts);
            parts.push(box_between(
                [-hw * 0.3, -hd * 0.1, body_h - 0.002],
                [hw * 0.3, -hd * 0.1 + 0.015, body_h + 0.012],
            ));
            if manual_feed {
                let z = z0 + body_h * 0.45;
                parts.push(box_between(
                    [-hw * 0.3, -hd - tray_out, z],
                    [hw * 0.3, -hd + 0.01, z + 0.004],
                ));
            }
        }
        _ => {
            cassette(&mut parts);
            output_tray(&mut parts);
            parts.push(box_between(
                [-hw - 0.005, -hd - 0.005, body_h - 0.002],
                [hw + 0.005, hd, h],
            ));
            if adf {
                parts.push(box_between(
                    [-hw * 0.9, -hd * 0.5, h - 0.001],
                    [hw * 0.9, hd, h + adf_h],
                ));
            }
            let p_dir = [0.0, panel_tilt.cos(), panel_tilt.sin()];
            let p_n = [0.0, -panel_tilt.sin(), panel_tilt.cos()];
            let o = [-hw * 0.35, -hd - 0.03, body_h - 0.05];
            parts.push(parallelepiped(
                o,
                [0.5 * w, 0.0, 0.0],
                scale(p_dir, 0.07),
                scale(p_n, 0.012),
            ));
        }
    }
    let top = match style {
        "all_in_one" if adf => h + adf_h,
        "all_in_one" => h,
        _ => body_h,
    };
    (
        settle(parts),
        json!({
            "style": style, "width": w, "depth": d, "body_height": body_h, "height": top,
            "corner_radius": corner, "feet": feet, "input_tray": if style == "inkjet" { tray_in } else { 0.0 },
            "output_tray": tray_out, "document_feeder": style == "all_in_one" && adf,
            "manual_feed": style == "laser" && manual_feed,
        }),
    )
}
