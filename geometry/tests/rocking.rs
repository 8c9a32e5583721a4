//! The rocking-aware analytic verdict on hand-built hulls with known answers (the shared meshes
//! whose single-facet margins disagree with the simulation are in `shared_meshes.rs`).

use glam::DVec3;
use uop_geometry::hull::ConvexHull;
use uop_geometry::rocking::{rocking_verdict, RockingSettings, RockingVerdict};

const DEFAULT: RockingSettings = RockingSettings {
    tilt_deg: 10.0,
    max_rotation_deg: 2.0,
    trial_azimuths: 5,
};

/// The verdict for resting on `normal` with centre of mass `com`, and the single-facet margin.
fn verdict(
    points: &[DVec3],
    com: DVec3,
    normal: DVec3,
    s: &RockingSettings,
) -> (RockingVerdict, f64) {
    let hull = ConvexHull::new(points).expect("hull");
    let rel: Vec<DVec3> = hull.vertices.iter().map(|v| *v - com).collect();
    let rel_hull = ConvexHull::new(&rel).expect("hull");
    let (single, weakest) = rel_hull.tilt_margin(normal, DVec3::ZERO);
    (rocking_verdict(&rel, normal, weakest, s), single)
}

fn cuboid(sx: f64, sy: f64, sz: f64) -> Vec<DVec3> {
    let mut v = Vec::new();
    for i in 0..8 {
        v.push(DVec3::new(
            if i & 1 == 0 { -sx } else { sx } / 2.0,
            if i & 2 == 0 { -sy } else { sy } / 2.0,
            if i & 4 == 0 { -sz } else { sz } / 2.0,
        ));
    }
    v
}

fn angle_deg(a: DVec3, b: DVec3) -> f64 {
    a.angle_between(b).to_degrees()
}

#[test]
fn slabs_of_5_and_12_degrees_are_rejected_and_held() {
    for (margin, held) in [(5.0f64, false), (12.0, true)] {
        // Standing on its narrow end: half-width over centre-of-mass height = tan(margin).
        let h = 0.1;
        let pts = cuboid(2.0 * h * margin.to_radians().tan(), 0.1, 2.0 * h);
        let (v, single) = verdict(&pts, DVec3::ZERO, -DVec3::Z, &DEFAULT);
        assert_eq!(v.stable, held, "{margin}°: {v:?}");
        assert!((single - margin).abs() < 1e-6, "{single}");
        // Tipping over a box edge turns it by far more than 2°: the rocking margin is the
        // facet's own.
        assert!((v.margin_deg - margin).abs() < 0.01, "{margin}°: {v:?}");
        if held {
            let rest = v.rest_normal.expect("rests");
            assert!(angle_deg(rest, -DVec3::Z) < 1e-6, "{v:?}");
            assert!(v.rotation_deg.expect("rests") < 1e-6);
        } else {
            // On the 10° slope it tips over onto its broad side, which holds.
            let rest = v.rest_normal.expect("lands on its side");
            assert!(angle_deg(rest, -DVec3::Z) > 80.0, "{v:?}");
            assert!(v.rotation_deg.expect("lands") > 80.0);
        }
    }
}

#[test]
fn a_box_with_its_bottom_split_into_two_facets_rocks_half_a_degree_and_holds() {
    // A 10 cm cube whose bottom is two facets meeting at x = 0: the x < 0 half flat, the x > 0
    // half turned up by 0.5°. The centre of mass sits over the turned half.
    let s = 0.05;
    let lift = s * 0.5f64.to_radians().tan();
    let mut pts = Vec::new();
    for y in [-s, s] {
        pts.push(DVec3::new(-s, y, -s));
        pts.push(DVec3::new(0.0, y, -s));
        pts.push(DVec3::new(s, y, -s + lift));
        pts.push(DVec3::new(-s, y, s));
        pts.push(DVec3::new(s, y, s));
    }
    let com = DVec3::new(0.025, 0.0, 0.0);
    let (v, single) = verdict(&pts, com, -DVec3::Z, &DEFAULT);
    // Its own facet cannot hold it even level: the centre of mass is beyond its edge.
    assert!(single < 0.0, "{single}");
    assert!(v.stable, "{v:?}");
    let rot = v.rotation_deg.expect("rests");
    assert!((rot - 0.5).abs() < 0.01, "{v:?}");
    let turned_facet = DVec3::new(0.5f64.to_radians().sin(), 0.0, -0.5f64.to_radians().cos());
    let rest = v.rest_normal.expect("rests");
    assert!(angle_deg(rest, turned_facet) < 1e-6, "{v:?}");
    // On the turned facet the centre of mass is 2.5 cm inside the ridge, 5 cm up: ≈ 26.6°.
    assert!(v.margin_deg > 20.0 && v.margin_deg < 30.0, "{v:?}");
    // With no allowance for the rock it must be rejected.
    let strict = RockingSettings {
        max_rotation_deg: 0.25,
        ..DEFAULT
    };
    let (v, _) = verdict(&pts, com, -DVec3::Z, &strict);
    assert!(!v.stable && v.margin_deg == 0.0, "{v:?}");
}

#[test]
fn a_32_gon_cylinder_on_its_side_rolls_away_past_its_facet_margin() {
    // Axis along y, radius 5 cm, length 20 cm, resting on a side facet centred on −z.
    let (r, n) = (0.05, 32);
    let mut pts = Vec::new();
    for k in 0..n {
        let a = std::f64::consts::TAU * (k as f64 + 0.5) / n as f64;
        for y in [-0.1, 0.1] {
            pts.push(DVec3::new(r * a.sin(), y, -r * a.cos()));
        }
    }
    let facet = 180.0 / n as f64;
    for tilt in [6.0, 10.0, 20.0, 45.0] {
        // Even allowing any rotation it never comes to rest again.
        let s = RockingSettings {
            tilt_deg: tilt,
            max_rotation_deg: 89.0,
            trial_azimuths: 5,
        };
        let (v, single) = verdict(&pts, DVec3::ZERO, -DVec3::Z, &s);
        assert!((single - facet).abs() < 1e-6, "{single}");
        assert!(!v.stable, "{tilt}°: {v:?}");
        assert!(
            v.rest_normal.is_none() && v.rotation_deg.is_none(),
            "{tilt}°: {v:?}"
        );
    }
    let (v, _) = verdict(&pts, DVec3::ZERO, -DVec3::Z, &DEFAULT);
    assert!(!v.stable);
    assert!((v.margin_deg - facet).abs() < 0.01, "{v:?}");
}

#[test]
fn verdicts_are_deterministic() {
    let pts = cuboid(0.03, 0.1, 0.2);
    let (a, _) = verdict(&pts, DVec3::new(0.001, 0.002, -0.01), -DVec3::Z, &DEFAULT);
    let (b, _) = verdict(&pts, DVec3::new(0.001, 0.002, -0.01), -DVec3::Z, &DEFAULT);
    assert_eq!(format!("{a:?}"), format!("{b:?}"));
}
