//! The lamp category: a heavy base, a stem (straight, or bent in 2-3 segments with ball
//! joints) and a shade, in desk or floor proportions.

use super::catalog::{chance, int, len, length, ratio};
use super::category::pick;
use super::parts::{
    cup, cylinder_z, frustum_between, mirror_z, revolve, rod_between, settle, shell,
};
use super::primitives::{box_between, translate, uv_sphere};
use rand::RngCore;
use serde_json::{json, Value};
use uop_geometry::mesh::Mesh;

/// A lamp. Straight lamps carry a drum or cone shell (held by a cross of bars) or, on a desk,
/// a closed cone or cylinder; bent lamps hang a hood (a shell closed on top) from the end of
/// the arm, whose reach stays within about the base's radius so the lamp stands.
pub(crate) fn lamp<R: RngCore + ?Sized>(rng: &mut R) -> (Mesh, Value) {
    let floor = chance(rng, 0.4);
    let bent = chance(rng, 0.5);
    let style = match (floor, bent) {
        (false, false) => "desk_straight",
        (false, true) => "desk_bent",
        (true, false) => "floor_straight",
        (true, true) => "floor_bent",
    };
    let (base_r, base_t, height, shade_r, shade_h, stem_r) = if floor {
        (
            length(rng, 0.13, 0.22),
            length(rng, 0.025, 0.05),
            length(rng, 1.3, 1.8),
            length(rng, 0.15, 0.25),
            length(rng, 0.18, 0.32),
            length(rng, 0.01, 0.016),
        )
    } else {
        (
            length(rng, 0.06, 0.11),
            length(rng, 0.015, 0.03),
            length(rng, 0.3, 0.6),
            length(rng, 0.08, 0.16),
            length(rng, 0.1, 0.2),
            length(rng, 0.006, 0.012),
        )
    };
    // A bent lamp's weight hangs off-axis: its base is made heavier.
    let base_t = if bent { len(base_t * 1.5) } else { base_t };
    // A hanging hood keeps clear of the base, whatever the arm's path.
    let shade_h = if bent {
        len(shade_h.min((height - base_t) * 0.4))
    } else {
        shade_h
    };
    let base = pick(rng, &["disc", "square", "dome"]);
    let shade = if bent {
        "hood"
    } else if floor {
        pick(rng, &["drum", "cone_shell"])
    } else {
        pick(rng, &["drum", "cone_shell", "closed"])
    };
    let top_ratio = if bent {
        ratio(rng, 0.25, 0.6)
    } else {
        ratio(rng, 0.5, 1.0)
    };
    let wall = length(rng, 0.002, 0.004);
    let segments = int(rng, 2, 3);
    let reach = len(base_r * ratio(rng, 0.5, 1.1));
    let lean = len(base_r * ratio(rng, 0.0, 0.4));
    let elbow = ratio(rng, 0.45, 0.7);
    let bulb = chance(rng, 0.6);

    let mut parts = vec![match base {
        "square" => box_between(
            [-base_r * 0.9, -base_r * 0.9, 0.0],
            [base_r * 0.9, base_r * 0.9, base_t],
        ),
        "dome" => revolve(
            &[
                [0.0, 0.0],
                [base_r, 0.0],
                [base_r, base_t * 0.4],
                [base_r * 0.3, base_t],
                [0.0, base_t],
            ],
            40,
        ),
        _ => cylinder_z(0.0, 0.0, 0.0, base_r, base_t, 40),
    }];
    let foot = [0.0, 0.0, base_t - 0.002];
    if bent {
        let p1 = [-lean, 0.0, height * elbow];
        let mut path = vec![foot, p1];
        if segments == 3 {
            path.push([reach * 0.5, 0.0, height]);
            path.push([reach, 0.0, height - shade_h * 0.5]);
        } else {
            path.push([reach, 0.0, height]);
        }
        for pair in path.windows(2) {
            parts.push(rod_between(pair[0], pair[1], stem_r, 12));
        }
        for j in &path[1..path.len() - 1] {
            parts.push(translate(uv_sphere(stem_r * 1.4, 12, 6), *j));
        }
        let end = path[path.len() - 1];
        // A cup mirrored upside down: closed on top (where the arm ends), open below.
        let floor_t = wall * 1.5;
        let hood = mirror_z(
            cup(shade_r * top_ratio, shade_r, shade_h, wall, floor_t, 40),
            shade_h / 2.0,
        );
        parts.push(translate(
            hood,
            [end[0], end[1], end[2] - shade_h + floor_t / 2.0],
        ));
    } else {
        let zb = height - shade_h;
        let attach = zb + shade_h * 0.55;
        let r_top = shade_r * top_ratio;
        parts.push(rod_between(foot, [0.0, 0.0, attach + 0.01], stem_r, 12));
        if shade == "closed" {
            parts.push(frustum_between(
                [0.0, 0.0, zb],
                [0.0, 0.0, height],
                shade_r,
                r_top,
                40,
            ));
        } else {
            let r1 = if shade == "drum" { shade_r } else { r_top };
            parts.push(shell(shade_r, r1, zb, height, wall, 40));
            let ra = shade_r + (r1 - shade_r) * (attach - zb) / shade_h - wall / 2.0;
            parts.push(box_between(
                [-ra, -0.003, attach - 0.003],
                [ra, 0.003, attach + 0.003],
            ));
            parts.push(box_between(
                [-0.003, -ra, attach - 0.003],
                [0.003, ra, attach + 0.003],
            ));
            if bulb {
                let rb = (ra * 0.35).min(0.035);
                parts.push(translate(uv_sphere(rb, 16, 8), [0.0, 0.0, attach - rb]));
            }
        }
    }
    (
        settle(parts),
        json!({
            "style": style, "base": base, "shade": shade, "base_radius": base_r,
            "base_thickness": base_t, "height": height, "shade_radius": shade_r,
            "shade_height": shade_h, "shade_top_ratio": top_ratio, "stem_radius": stem_r,
            "segments": if bent { segments } else { 1 }, "reach": if bent { reach } else { 0.0 },
        }),
    )
}
