//! Placement trials in the labeler's physics.

use glam::DVec3;
use uop_eval::trial::SUCCESS_DEG;
use uop_eval::{run_placements, PlacementSettings};
use uop_labeler::{prepare_object, Params};
use uop_synth::{box_mesh, prism};

fn settings(duration: f64, tilt: f64) -> PlacementSettings {
    PlacementSettings::from_params(&Params::default(), duration, tilt)
}

#[test]
fn a_box_on_each_true_face_stays_put() {
    let obj = prepare_object("box", &box_mesh(0.2, 0.12, 0.06), &Params::default()).unwrap();
    let faces = [
        DVec3::Z,
        -DVec3::Z,
        DVec3::X,
        -DVec3::X,
        DVec3::Y,
        -DVec3::Y,
    ];
    // Level table and the paper's 10° tilt (friction 0.5 > tan 10°).
    for tilt in [0.0, 10.0] {
        let out = run_placements(&obj.model, &faces, &settings(5.0, tilt));
        assert_eq!(out.len(), 6);
        for (n, o) in faces.iter().zip(&out) {
            assert!(
                o.success,
                "tilt {tilt}: face {n:?} turned {:.2}°",
                o.rotation_deg
            );
            assert!(o.rotation_deg < 1.0, "{n:?}: {:.3}°", o.rotation_deg);
            assert!(o.translation_cm < 0.5, "{n:?}: {:.3} cm", o.translation_cm);
            assert!(o.settled);
            assert_eq!(o.curve.len(), 51);
        }
    }
}

#[test]
fn a_cylinder_put_on_its_side_fails_but_on_its_cap_succeeds() {
    // 64 side facets: each is far too narrow to hold on a 10° table.
    let obj = prepare_object("cyl", &prism(64, 0.05, 0.2), &Params::default()).unwrap();
    // Put down on +y, the cylinder's axis lies across the slope (which falls along +x).
    let side = DVec3::Y;
    let out = run_placements(
        &obj.model,
        &[side, -DVec3::Z, DVec3::Z],
        &settings(5.0, 10.0),
    );
    assert!(
        !out[0].success,
        "the side rolled only {:.2}°",
        out[0].rotation_deg
    );
    assert!(out[0].rotation_deg > 90.0, "{:.1}°", out[0].rotation_deg);
    assert!(
        out[0].translation_cm > 10.0,
        "{:.1} cm",
        out[0].translation_cm
    );
    // Rolling without stopping, it runs the whole duration.
    assert!(!out[0].settled);
    assert_eq!(out[0].steps, 1200);
    // The curve rises: accumulated rotation never decreases.
    assert!(out[0].curve.windows(2).all(|w| w[1] >= w[0]));
    assert!(*out[0].curve.last().unwrap() as f64 > SUCCESS_DEG);
    for o in &out[1..] {
        assert!(
            o.success && o.rotation_deg < 1.0,
            "cap: {:.2}°",
            o.rotation_deg
        );
    }
}

#[test]
fn early_stop_changes_nothing() {
    // Stopping at rest must give the figures of the full run: compare both on placements that
    // settle after some rocking (a box tipped 20° off its face falls back onto it).
    let obj = prepare_object("box", &box_mesh(0.2, 0.12, 0.06), &Params::default()).unwrap();
    let tipped = [
        DVec3::new(20f64.to_radians().sin(), 0.0, -20f64.to_radians().cos()),
        -DVec3::Z,
        DVec3::new(0.0, 0.3, -1.0).normalize(),
    ];
    let mut full = settings(8.0, 0.0);
    full.rest_hold_s = None;
    let early = settings(8.0, 0.0);
    let a = run_placements(&obj.model, &tipped, &full);
    let b = run_placements(&obj.model, &tipped, &early);
    for (x, y) in a.iter().zip(&b) {
        assert!(y.steps < x.steps, "it should have stopped early");
        assert!(
            (x.rotation_deg - y.rotation_deg).abs() < 0.05,
            "{} vs {}",
            x.rotation_deg,
            y.rotation_deg
        );
        assert!((x.translation_cm - y.translation_cm).abs() < 0.01);
        assert_eq!(x.success, y.success);
        assert_eq!(x.curve.len(), y.curve.len());
        for (p, q) in x.curve.iter().zip(&y.curve) {
            assert!((p - q).abs() < 0.05);
        }
    }
    // The tipped box turned back by about the 20° it was tipped.
    assert!(a[0].rotation_deg > 15.0, "{}", a[0].rotation_deg);
}

#[test]
fn settings_are_checked() {
    assert!(settings(0.0, 0.0).validate().is_err());
    assert!(settings(5.0, 95.0).validate().is_err());
    assert!(settings(f64::NAN, 0.0).validate().is_err());
    assert!(settings(60.0, 10.0).validate().is_ok());
    assert_eq!(settings(60.0, 0.0).steps(), 14_400);
}
