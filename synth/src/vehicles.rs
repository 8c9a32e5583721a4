//! Vehicle categories: car, bus, helicopter and skateboard. They drive along x; wheels are
//! cylinders along y whose lowest edge lies exactly on z = 0 (see `parts::cylinder_y`), the
//! helicopter stands on skids.

use super::catalog::{chance, int, len, length, ratio};
use super::category::pick;
use super::parts::{
    beam_between, cylinder_x, cylinder_y, cylinder_z, frustum_between, hull_or_box, parallelepiped,
    rod_between, rotate_y, rotate_z, rounded_box, settle, slab_xz,
};
use super::primitives::{box_between, superquadric, translate};
use rand::RngCore;
use serde_json::{json, Value};
use std::f64::consts::{FRAC_PI_2, PI, TAU};
use uop_geometry::mesh::Mesh;

/// Segments around a wheel: a multiple of 4, so a ring vertex sits at the bottom.
const WHEEL_SEGMENTS: usize = 24;

/// `k + 1` points on the quarter ellipse centred at `(cx, cz)` with semi-axes `(ax, az)`, from
/// angle `t0` to `t0 + π/2`.
fn quarter(cx: f64, cz: f64, ax: f64, az: f64, t0: f64, k: usize) -> Vec<[f64; 2]> {
    (0..=k)
        .map(|i| {
            let t = t0 + FRAC_PI_2 * i as f64 / k as f64;
            [cx + ax * t.cos(), cz + az * t.sin()]
        })
        .collect()
}

/// Four (or more) wheels: one pair per axle position in `axles`, at `±y`.
fn wheels(axles: &[f64], y: f64, r: f64, w: f64) -> Vec<Mesh> {
    let mut out = Vec::with_capacity(2 * axles.len());
    for &x in axles {
        for sy in [-1.0, 1.0] {
            out.push(cylinder_y([x, sy * y, r], r, w, WHEEL_SEGMENTS));
        }
    }
    out
}

/// A car: a chamfered lower body, a cabin (a hull narrowing to the roof) and four wheels; the
/// styles differ in length, height, where the cabin sits and how its ends slope, and the
/// pickup has an open bed behind the cabin.
pub(crate) fn car<R: RngCore + ?Sized>(rng: &mut R) -> (Mesh, Value) {
    let style = pick(rng, &["sedan", "hatchback", "suv", "pickup", "van"]);
    let (l, h, wheel_r, clear) = match style {
        "sedan" => (
            length(rng, 4.2, 5.0),
            length(rng, 1.35, 1.55),
            length(rng, 0.29, 0.34),
            length(rng, 0.12, 0.18),
        ),
        "hatchback" => (
            length(rng, 3.6, 4.4),
            length(rng, 1.4, 1.6),
            length(rng, 0.28, 0.33),
            length(rng, 0.12, 0.17),
        ),
        "suv" => (
            length(rng, 4.3, 5.0),
            length(rng, 1.6, 1.85),
            length(rng, 0.33, 0.4),
            length(rng, 0.18, 0.26),
        ),
        "pickup" => (
            length(rng, 4.8, 5.8),
            length(rng, 1.75, 1.95),
            length(rng, 0.34, 0.41),
            length(rng, 0.2, 0.28),
        ),
        _ => (
            length(rng, 4.5, 5.5),
            length(rng, 1.85, 2.3),
            length(rng, 0.3, 0.36),
            length(rng, 0.14, 0.2),
        ),
    };
    let w = length(rng, 1.65, 2.0);
    let wheel_w = length(rng, 0.18, 0.28);
    let wb = len(l * ratio(rng, 0.56, 0.64));
    let shift = len(l * ratio(rng, -0.02, 0.02));
    let belt = len(clear + (h - clear) * ratio(rng, 0.35, 0.5));
    let cabin_h = h - belt;
    let (hood, trunk, ws, rear) = match style {
        "sedan" => (
            len(l * ratio(rng, 0.22, 0.3)),
            len(l * ratio(rng, 0.16, 0.24)),
            len(cabin_h * ratio(rng, 1.0, 1.6)),
            len(cabin_h * ratio(rng, 0.8, 1.4)),
        ),
        "hatchback" => (
            len(l * ratio(rng, 0.18, 0.26)),
            len(l * ratio(rng, 0.01, 0.05)),
            len(cabin_h * ratio(rng, 1.0, 1.5)),
            len(cabin_h * ratio(rng, 0.2, 0.6)),
        ),
        "suv" => (
            len(l * ratio(rng, 0.18, 0.25)),
            len(l * ratio(rng, 0.01, 0.04)),
            len(cabin_h * ratio(rng, 0.7, 1.2)),
            len(cabin_h * ratio(rng, 0.1, 0.3)),
        ),
        "pickup" => (
            len(l * ratio(rng, 0.18, 0.24)),
            len(l * ratio(rng, 0.3, 0.38)),
            len(cabin_h * ratio(rng, 0.7, 1.1)),
            len(cabin_h * ratio(rng, 0.05, 0.15)),
        ),
        _ => (
            len(l * ratio(rng, 0.06, 0.14)),
            0.0,
            len(cabin_h * ratio(rng, 0.5, 1.0)),
            len(cabin_h * ratio(rng, 0.05, 0.15)),
        ),
    };
    let nose = length(rng, 0.1, 0.3);
    let tail = length(rng, 0.05, 0.2);
    let side_in = length(rng, 0.03, 0.08);
    let tumble = length(rng, 0.08, 0.18);
    let bed_wall = length(rng, 0.35, 0.5);
    let roof_rack = style == "suv" && chance(rng, 0.4);

    let (hl, hw) = (l / 2.0, w / 2.0);
    let lower = [
        [-hl, clear + tail],
        [-hl + tail, clear],
        [hl - nose, clear],
        [hl, clear + nose * 0.8],
        [hl, belt - 0.08],
        [hl - 0.15, belt],
        [-hl + 0.05, belt],
        [-hl, belt - 0.05],
    ];
    let mut parts = vec![slab_xz(&lower, -hw, hw)];
    let xr = -hl + trunk;
    let xf = hl - hood;
    // The roof keeps at least half a metre: long windshields and rear slopes give way.
    let room = (xf - xr - 0.5).max(0.2);
    let k = (room / (ws + rear)).min(1.0);
    let (ws, rear) = (len(ws * k), len(rear * k));
    let (yb, yt) = (hw - side_in, hw - side_in - tumble);
    let z0 = belt - 0.05;
    let cabin = [
        [xr, -yb, z0],
        [xr, yb, z0],
        [xf, -yb, z0],
        [xf, yb, z0],
        [xr + rear, -yt, h],
        [xr + rear, yt, h],
        [xf - ws, -yt, h],
        [xf - ws, yt, h],
    ];
    parts.push(hull_or_box(&cabin));
    if style == "pickup" {
        let t = 0.06;
        for sy in [-1.0, 1.0] {
            let (ya, yb_) = (sy * yb, sy * (yb - t));
            parts.push(box_between(
                [-hl, ya.min(yb_), belt - 0.02],
                [xr + 0.02, ya.max(yb_), belt + bed_wall],
            ));
        }
        parts.push(box_between(
            [-hl, -yb, belt - 0.02],
            [-hl + t, yb, belt + bed_wall],
        ));
    }
    if roof_rack {
        for sy in [-1.0, 1.0] {
            let y = sy * (yt - 0.08);
            parts.push(box_between(
                [xr + rear + 0.1, y - 0.02, h - 0.01],
                [xf - ws - 0.1, y + 0.02, h + 0.05],
            ));
        }
    }
    parts.extend(wheels(
        &[shift - wb / 2.0, shift + wb / 2.0],
        hw - wheel_w / 2.0 - 0.02,
        wheel_r,
        wheel_w,
    ));
    (
        settle(parts),
        json!({
            "style": style, "length": l, "width": w, "height": h, "wheel_radius": wheel_r,
            "wheel_width": wheel_w, "wheelbase": wb, "ground_clearance": clear,
            "belt_height": belt, "hood": hood, "trunk": trunk, "windshield_run": ws,
            "rear_slope_run": rear, "roof_rack": roof_rack,
        }),
    )
}

/// A bus: a long body (flat, chamfered or rounded front; a school bus's bonnet; a double
/// decker's height), window bands, an optional roof unit and 4 or 6 wheels.
pub(crate) fn bus<R: RngCore + ?Sized>(rng: &mut R) -> (Mesh, Value) {
    let style = pick(rng, &["city", "coach", "double_decker", "school"]);
    let (l, h) = match style {
        "city" => (length(rng, 9.0, 12.0), length(rng, 2.9, 3.2)),
        "coach" => (length(rng, 11.0, 13.5), length(rng, 3.3, 3.8)),
        "double_decker" => (length(rng, 9.5, 11.5), length(rng, 4.1, 4.4)),
        _ => (length(rng, 8.0, 11.0), length(rng, 2.8, 3.2)),
    };
    let w = length(rng, 2.4, 2.55);
    let wheel_r = length(rng, 0.45, 0.55);
    let wheel_w = length(rng, 0.3, 0.4);
    let clear = length(rng, 0.3, 0.45);
    let rear_oh = length(rng, 2.5, 3.5);
    let (front_top_x, front_top_z) = match style {
        "coach" => (length(rng, 0.6, 1.5), length(rng, 0.5, 1.2)),
        _ => {
            let r = length(rng, 0.05, 0.3);
            (r, r)
        }
    };
    let front_bottom = length(rng, 0.1, 0.4);
    let hood_len = length(rng, 1.2, 1.6);
    let hood_h = length(rng, 0.9, 1.2);
    let front_oh = match style {
        "school" => length(rng, 0.7, 1.0),
        _ => length(rng, 2.0, 2.7),
    };
    let tandem = length(rng, 1.2, 1.5);
    let roof_unit = style != "double_decker" && chance(rng, 0.5);
    let unit_len = length(rng, 1.5, 3.0);

    let (hl, hw) = (l / 2.0, w / 2.0);
    let body_front = if style == "school" { hl - hood_len } else { hl };
    let mut profile = vec![[-hl, clear + 0.1], [-hl + 0.1, clear]];
    profile.extend(quarter(
        body_front - front_bottom,
        clear + front_bottom,
        front_bottom,
        front_bottom,
        -FRAC_PI_2,
        4,
    ));
    profile.extend(quarter(
        body_front - front_top_x,
        h - front_top_z,
        front_top_x,
        front_top_z,
        0.0,
        6,
    ));
    profile.extend([[-hl + 0.15, h], [-hl, h - 0.15]]);
    let mut parts = vec![slab_xz(&profile, -hw, hw)];
    if style == "school" {
        let r = 0.25;
        let mut hood = vec![[body_front - 0.1, clear], [hl - 0.1, clear]];
        hood.extend(quarter(hl - r, clear + hood_h - r, r, r, 0.0, 4));
        hood.push([body_front - 0.1, clear + hood_h]);
        parts.push(slab_xz(&hood, -hw * 0.85, hw * 0.85));
    }
    let bands: &[(f64, f64)] = if style == "double_decker" {
        &[(0.3, 0.45), (0.68, 0.88)]
    } else {
        &[(0.55, 0.85)]
    };
    for &(a, b) in bands {
        parts.push(box_between(
            [-hl + 0.5, -hw - 0.01, h * a],
            [body_front - front_top_x - 0.3, hw + 0.01, h * b],
        ));
    }
    if roof_unit {
        parts.push(box_between(
            [-unit_len / 2.0, -hw * 0.6, h - 0.02],
            [unit_len / 2.0, hw * 0.6, h + 0.3],
        ));
    }
    let x_f = hl - front_oh;
    let x_r = -hl + rear_oh;
    let axles = if style == "coach" {
        vec![x_r, x_r + tandem, x_f]
    } else {
        vec![x_r, x_f]
    };
    parts.extend(wheels(&axles, hw - wheel_w / 2.0 - 0.05, wheel_r, wheel_w));
    (
        settle(parts),
        json!({
            "style": style, "length": l, "width": w, "height": h, "wheel_radius": wheel_r,
            "wheel_width": wheel_w, "ground_clearance": clear, "front_overhang": front_oh,
            "rear_overhang": rear_oh, "axles": axles.len(), "front_top_x": front_top_x,
            "front_top_z": front_top_z, "roof_unit": roof_unit,
        }),
    )
}

/// Thin blades radiating from `(0, 0, z)`: `n` evenly spaced from `phase`, each `r` long, of
/// chord `c` and thickness `t`.
fn rotor(centre: [f64; 3], n: usize, r: f64, c: f64, t: f64, phase: f64) -> Vec<Mesh> {
    (0..n)
        .map(|i| {
            let blade = box_between([0.0, -c / 2.0, 0.0], [r, c / 2.0, t]);
            translate(rotate_z(blade, phase + TAU * i as f64 / n as f64), centre)
        })
        .collect()
}

/// A helicopter on two skids: a superquadric fuselage, a tapering tail boom with a fin and a
/// tail rotor, a mast and hub with 2-5 main blades (the light, utility styles), or a long
/// tandem-rotor transport with two rotors and no tail rotor.
pub(crate) fn helicopter<R: RngCore + ?Sized>(rng: &mut R) -> (Mesh, Value) {
    let style = pick(rng, &["light", "utility", "tandem"]);
    let (lf, wf, hf, boom, rotor_r, blades) = match style {
        "light" => (
            length(rng, 2.5, 3.5),
            length(rng, 1.2, 1.6),
            length(rng, 1.4, 1.8),
            length(rng, 3.0, 4.0),
            length(rng, 3.5, 4.5),
            int(rng, 2, 3),
        ),
        "utility" => (
            length(rng, 4.5, 7.0),
            length(rng, 1.6, 2.2),
            length(rng, 1.7, 2.3),
            length(rng, 4.0, 6.0),
            length(rng, 5.0, 8.0),
            int(rng, 4, 5),
        ),
        _ => (
            length(rng, 10.0, 15.0),
            length(rng, 2.5, 3.2),
            length(rng, 2.5, 3.2),
            0.0,
            length(rng, 6.0, 9.0),
            3,
        ),
    };
    let (e1, e2) = if style == "tandem" {
        (ratio(rng, 0.2, 0.4), ratio(rng, 0.2, 0.4))
    } else {
        (ratio(rng, 0.5, 1.0), ratio(rng, 0.5, 1.0))
    };
    let skid_gap = len(hf * ratio(rng, 0.25, 0.4));
    let skid_r = len(hf * ratio(rng, 0.025, 0.035));
    let track = len(wf * ratio(rng, 1.0, 1.4));
    let skid_len = len(lf * ratio(rng, 0.85, 1.05));
    let mast_h = len(hf * ratio(rng, 0.15, 0.3));
    let chord = len(rotor_r * ratio(rng, 0.05, 0.08));
    let phase = ratio(rng, 0.0, PI);
    let fin_h = len(hf * ratio(rng, 0.5, 0.8));
    let tail_r = len(hf * ratio(rng, 0.2, 0.3));

    let zc = skid_gap + hf / 2.0;
    let (rx, ry, rz) = (lf / 2.0, wf / 2.0, hf / 2.0);
    let mut parts = vec![translate(
        superquadric(rx, ry, rz, e1, e2, 32, 16),
        [0.0, 0.0, zc],
    )];
    // Skids run under the fuselage, shifted back a little towards the tail's weight.
    let skid_x = -lf * if style == "tandem" { 0.0 } else { 0.06 };
    for sy in [-1.0, 1.0] {
        let y = sy * track / 2.0;
        parts.push(cylinder_x([skid_x, y, skid_r], skid_r, skid_len, 12));
        for fx in [-0.35, 0.35] {
            let x = skid_x + fx * skid_len;
            let top = [x.clamp(-0.4 * rx, 0.4 * rx), sy * 0.35 * ry, zc - 0.6 * rz];
            parts.push(rod_between([x, y, skid_r], top, skid_r * 0.8, 8));
        }
    }
    let top = zc + rz;
    let hub_r = len(rotor_r * 0.05);
    let mut masts = Vec::new();
    if style == "tandem" {
        masts.push(([rx * 0.7, 0.0], mast_h));
        masts.push(([-rx * 0.7, 0.0], mast_h + hf * 0.3));
        // The rear rotor stands on a pylon, higher so the discs clear each other.
        parts.push(box_between(
            [-rx * 0.85, -ry * 0.4, zc],
            [-rx * 0.55, ry * 0.4, top + hf * 0.3],
        ));
    } else {
        masts.push(([lf * 0.05, 0.0], mast_h));
    }
    for (i, (xy, mh)) in masts.iter().enumerate() {
        let base = if style == "tandem" && i == 1 {
            top + hf * 0.3 - 0.1
        } else {
            top - 0.1 * hf
        };
        let head = base + mh;
        parts.push(rod_between(
            [xy[0], xy[1], base],
            [xy[0], xy[1], head],
            hub_r * 0.5,
            12,
        ));
        parts.push(cylinder_z(xy[0], xy[1], head - 0.05, hub_r, 0.2, 16));
        let ph = phase + i as f64 * PI / blades as f64;
        parts.extend(rotor(
            [xy[0], xy[1], head],
            blades,
            rotor_r,
            chord,
            0.05,
            ph,
        ));
    }
    if style != "tandem" {
        let start = [-rx * 0.6, 0.0, zc + rz * 0.2];
        let end = [-rx - boom, 0.0, zc + rz * 0.4];
        parts.push(frustum_between(start, end, tail_r, tail_r * 0.45, 16));
        let fin = [
            [end[0] - 0.1, end[2] - fin_h * 0.3],
            [end[0] + fin_h * 0.6, end[2] - fin_h * 0.2],
            [end[0] + fin_h * 0.3, end[2] + fin_h],
            [end[0] - 0.1 - fin_h * 0.2, end[2] + fin_h],
        ];
        parts.push(slab_xz(&fin, -0.04, 0.04));
        let tr = fin_h * 0.7;
        let hub = [end[0] + 0.1, 0.1, end[2] + fin_h * 0.5];
        parts.push(cylinder_y(hub, 0.08, 0.12, 8));
        for a in [0.3, 0.3 + FRAC_PI_2] {
            let d = [a.cos() * tr, 0.0, a.sin() * tr];
            parts.push(beam_between(
                [hub[0] - d[0], 0.14, hub[2] - d[2]],
                [hub[0] + d[0], 0.14, hub[2] + d[2]],
                0.06,
            ));
        }
    }
    (
        settle(parts),
        json!({
            "style": style, "fuselage_length": lf, "fuselage_width": wf,
            "fuselage_height": hf, "exponents": [e1, e2], "tail_boom": boom,
            "rotor_radius": rotor_r, "blades": blades, "rotors": masts.len(),
            "skid_gap": skid_gap, "skid_track": track, "skid_length": skid_len,
        }),
    )
}

/// A skateboard: a rounded deck (with two kicked tails, one, or none for a longboard), two
/// trucks (baseplate, kingpin block, hanger, axle) and four wheels.
pub(crate) fn skateboard<R: RngCore + ?Sized>(rng: &mut R) -> (Mesh, Value) {
    let style = pick(rng, &["popsicle", "cruiser", "longboard"]);
    let (l, w, wheel_r, wheel_w, wb) = match style {
        "popsicle" => (
            length(rng, 0.76, 0.84),
            length(rng, 0.19, 0.215),
            length(rng, 0.025, 0.03),
            length(rng, 0.03, 0.04),
            ratio(rng, 0.55, 0.6),
        ),
        "cruiser" => (
            length(rng, 0.6, 0.75),
            length(rng, 0.19, 0.25),
            length(rng, 0.028, 0.033),
            length(rng, 0.04, 0.05),
            ratio(rng, 0.55, 0.62),
        ),
        _ => (
            length(rng, 0.9, 1.2),
            length(rng, 0.22, 0.26),
            length(rng, 0.032, 0.04),
            length(rng, 0.045, 0.06),
            ratio(rng, 0.6, 0.7),
        ),
    };
    let t = length(rng, 0.011, 0.014);
    let truck_h = length(rng, 0.035, 0.05);
    let kick_angle = ratio(rng, 0.26, 0.38);
    let kick_len = len(l * ratio(rng, 0.12, 0.16));
    let e2 = ratio(rng, 0.3, 0.6);
    let wb = len(l * wb);

    let deck_z = wheel_r + truck_h;
    let kicks: &[f64] = match style {
        "popsicle" => &[-1.0, 1.0],
        "cruiser" => &[-1.0],
        _ => &[],
    };
    let mid_lo = if kicks.contains(&-1.0) {
        -l / 2.0 + kick_len
    } else {
        -l / 2.0
    };
    let mid_hi = if kicks.contains(&1.0) {
        l / 2.0 - kick_len
    } else {
        l / 2.0
    };
    let mut parts = vec![rounded_box(
        [mid_lo, -w / 2.0, deck_z],
        [mid_hi, w / 2.0, deck_z + t],
        0.2,
        if kicks.is_empty() { e2 } else { 0.2 },
    )];
    for &s in kicks {
        // The kick is a rounded slab hinged at the deck's end and tilted up by `kick_angle`.
        let joint = if s > 0.0 { mid_hi } else { mid_lo };
        let piece = rounded_box(
            [-0.25 * kick_len, -w / 2.0, -t / 2.0],
            [1.1 * kick_len, w / 2.0, t / 2.0],
            0.2,
            e2,
        );
        let piece = if s > 0.0 {
            rotate_y(piece, -kick_angle)
        } else {
            rotate_y(rotate_z(piece, PI), kick_angle)
        };
        parts.push(translate(piece, [joint, 0.0, deck_z + t / 2.0]));
    }
    let axle_half = len(w / 2.0 * 0.85);
    for sx in [-1.0, 1.0] {
        let x = sx * wb / 2.0;
        parts.push(box_between(
            [x - 0.04, -0.03, deck_z - 0.01],
            [x + 0.04, 0.03, deck_z + 0.001],
        ));
        parts.push(box_between(
            [x - 0.018, -0.02, wheel_r],
            [x + 0.018, 0.02, deck_z - 0.009],
        ));
        parts.push(parallelepiped(
            [x - 0.015, -axle_half + wheel_w, wheel_r - 0.008],
            [0.03, 0.0, 0.0],
            [0.0, 2.0 * (axle_half - wheel_w), 0.0],
            [0.0, 0.0, 0.02],
        ));
        parts.push(cylinder_y(
            [x, 0.0, wheel_r],
            0.004,
            2.0 * axle_half - 0.004,
            8,
        ));
    }
    parts.extend(wheels(
        &[-wb / 2.0, wb / 2.0],
        axle_half - wheel_w / 2.0,
        wheel_r,
        wheel_w,
    ));
    (
        settle(parts),
        json!({
            "style": style, "length": l, "width": w, "deck_thickness": t,
            "wheel_radius": wheel_r, "wheel_width": wheel_w, "wheelbase": wb,
            "truck_height": truck_h, "kicks": kicks.len(), "kick_angle": kick_angle,
            "kick_length": kick_len,
        }),
    )
}
