//! The cap category: a hollow crown (a revolved shell, open at the bottom) with a brim. It
//! rests the way a cap lies on a table: on the crown's rim and the brim.

use super::catalog::{chance, len, length, ratio};
use super::category::pick;
use super::parts::{cylinder_z, hull_or_box, revolve, settle, shell};
use super::primitives::{translate, uv_sphere};
use rand::RngCore;
use serde_json::{json, Value};
use std::f64::consts::{FRAC_PI_2, PI};
use uop_geometry::mesh::Mesh;

/// Profile of a crown of rim radius `r`, height `crown`, shell thickness `w`, raised by `z0`:
/// a super-ellipse arc `(r cos^e t, crown sin^e t)` inside and out, so the inner surface is
/// the outer one scaled down (strictly inside for `e <= 1`). Runs from the inner top down to
/// the rim and back up the outside: counter-clockwise with the material on the left.
fn crown_profile(r: f64, crown: f64, w: f64, e: f64, z0: f64, k: usize) -> Vec<[f64; 2]> {
    let arc = |a: f64, b: f64, t: f64| [a * t.cos().powf(e), z0 + b * t.sin().powf(e)];
    let mut p = vec![[0.0, z0 + crown - w]];
    for i in 1..=k {
        let t = FRAC_PI_2 * (1.0 - i as f64 / k as f64);
        p.push(if i == k {
            [r - w, z0]
        } else {
            arc(r - w, crown - w, t)
        });
    }
    p.push([r, z0]);
    for i in 1..k {
        p.push(arc(r, crown, FRAC_PI_2 * i as f64 / k as f64));
    }
    p.push([0.0, z0 + crown]);
    p
}

/// A cap: a baseball cap (front brim), a flat-brim snapback (taller crown, wider brim), a
/// bucket hat (a brim all round sloping down to the table) or a beanie (tall crown, cuff,
/// maybe a pompom).
pub(crate) fn cap<R: RngCore + ?Sized>(rng: &mut R) -> (Mesh, Value) {
    let style = pick(rng, &["baseball", "flat_brim", "bucket", "beanie"]);
    let r = length(rng, 0.085, 0.1);
    let crown = len(r * match style {
        "baseball" => ratio(rng, 0.75, 1.0),
        "flat_brim" => ratio(rng, 0.95, 1.2),
        "bucket" => ratio(rng, 0.7, 0.95),
        _ => ratio(rng, 1.1, 1.4),
    });
    let e = ratio(rng, 0.6, 1.0);
    let w = length(rng, 0.002, 0.004);
    let brim_len = match style {
        "baseball" => length(rng, 0.06, 0.08),
        "flat_brim" => length(rng, 0.07, 0.09),
        "bucket" => length(rng, 0.04, 0.07),
        _ => 0.0,
    };
    let brim_t = length(rng, 0.003, 0.006);
    let brim_w = len(r * if style == "flat_brim" {
        ratio(rng, 0.95, 1.05)
    } else {
        ratio(rng, 0.8, 0.95)
    });
    let drop = if style == "bucket" {
        length(rng, 0.01, 0.03)
    } else {
        0.0
    };
    let topper = chance(rng, 0.7);
    let pompom_r = length(rng, 0.025, 0.045);
    let cuff_h = length(rng, 0.03, 0.06);
    let cuff_t = length(rng, 0.004, 0.008);
    let n = 48;

    let mut parts = vec![revolve(&crown_profile(r, crown, w, e, drop, 10), n)];
    let top = drop + crown;
    match style {
        "bucket" => {
            // A ring whose inner edge meets the crown's rim and whose outer edge rests on z = 0.
            parts.push(revolve(
                &[
                    [r - w / 2.0, drop],
                    [r + brim_len, 0.0],
                    [r + brim_len, brim_t],
                    [r - w / 2.0, drop + brim_t],
                ],
                n,
            ));
        }
        "beanie" => {
            parts.push(shell(
                r + cuff_t,
                r + cuff_t,
                0.0,
                cuff_h,
                cuff_t + w / 2.0,
                n,
            ));
        }
        _ => {
            // The brim: the hull of the rim's front arc and a half-ellipse reaching forward
            // (-y), a flat slab on the table.
            let mut pts = Vec::new();
            for z in [0.0, brim_t] {
                for i in 0..=8 {
                    let a = PI + 0.35 + (PI - 0.7) * i as f64 / 8.0;
                    pts.push([(r - w / 2.0) * a.cos(), (r - w / 2.0) * a.sin(), z]);
                }
                for i in 0..=12 {
                    let a = PI * i as f64 / 12.0;
                    pts.push([
                        brim_w * a.cos(),
                        -(r * 0.3 + (brim_len + r * 0.7) * a.sin()),
                        z,
                    ]);
                }
            }
            parts.push(hull_or_box(&pts));
        }
    }
    if topper {
        if style == "beanie" {
            parts.push(translate(
                uv_sphere(pompom_r, 16, 8),
                [0.0, 0.0, top + pompom_r * 0.7],
            ));
        } else {
            parts.push(cylinder_z(0.0, 0.0, top - 0.003, 0.007, 0.006, 16));
        }
    }
    (
        settle(parts),
        json!({
            "style": style, "radius": r, "crown_height": crown, "crown_exponent": e,
            "shell": w, "brim_length": brim_len, "brim_thickness": brim_t,
            "brim_half_width": if brim_len > 0.0 && style != "bucket" { brim_w } else { 0.0 },
            "brim_drop": drop, "topper": topper,
        }),
    )
}
