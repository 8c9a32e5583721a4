//! Stable planes against analytic answers.

use glam::DVec3;
use uop_labeler::{label_mesh, Annotation, Mesh, Params, StageTimes};
use uop_synth::{box_mesh, cone, hemisphere, prism, table, uv_sphere};

fn label(mesh: &Mesh, params: &Params) -> Annotation {
    label_mesh("test", "", mesh, params, &mut StageTimes::default()).expect("labels")
}

fn stable(a: &Annotation) -> Vec<DVec3> {
    a.planes
        .iter()
        .filter(|p| p.stable)
        .map(|p| DVec3::from_array(p.normal))
        .collect()
}

fn angle_deg(a: DVec3, b: DVec3) -> f64 {
    a.normalize()
        .dot(b.normalize())
        .clamp(-1.0, 1.0)
        .acos()
        .to_degrees()
}

fn has_normal(ns: &[DVec3], n: DVec3, tol_deg: f64) -> bool {
    ns.iter().any(|m| angle_deg(*m, n) < tol_deg)
}

/// The simulated verdict and the analytic tilt margin are independent checks of each other.
fn assert_verdicts_agree(a: &Annotation, tilt: f64) {
    for p in &a.planes {
        // Planes within a degree of the tilt are physically marginal; skip those.
        if (p.tilt_margin_deg - tilt).abs() > 1.0 {
            assert_eq!(
                p.stable,
                p.tilt_margin_deg > tilt,
                "plane {:?}: simulated {} but analytic margin {:.2}°",
                p.normal,
                p.stable,
                p.tilt_margin_deg
            );
        }
    }
}

#[test]
fn box_has_exactly_six_stable_faces() {
    let a = label(&box_mesh(0.1, 0.2, 0.3), &Params::default());
    let s = stable(&a);
    assert_eq!(s.len(), 6, "{:#?}", a.planes);
    for axis in [DVec3::X, DVec3::Y, DVec3::Z] {
        assert!(has_normal(&s, axis, 2.0) && has_normal(&s, -axis, 2.0));
    }
    assert_eq!(a.drops.total, 512);
    assert_eq!(a.drops.unsettled, 0);
    assert_verdicts_agree(&a, 10.0);
    // Margins: atan(half-width / half-height) for each face.
    let bottom = a.planes.iter().find(|p| p.normal[2] < -0.99).unwrap();
    assert!((bottom.tilt_margin_deg - (0.05f64 / 0.15).atan().to_degrees()).abs() < 0.1);
}

#[test]
fn cylinder_32_stands_only_on_its_caps_even_tilted() {
    let a = label(&prism(32, 0.05, 0.1), &Params::default());
    let s = stable(&a);
    assert_eq!(s.len(), 2, "{:#?}", a.planes);
    assert!(has_normal(&s, DVec3::Z, 2.0) && has_normal(&s, -DVec3::Z, 2.0));
    // The cap trials held on the 10° table, downhill towards the weakest side and around.
    for cap in a.planes.iter().filter(|p| p.stable) {
        assert!(cap.tilt_trials.len() >= 5);
        for t in &cap.tilt_trials {
            assert!(t.slide_m < 1e-3 && t.rotation_deg < 0.5, "{t:?}");
        }
    }
    // Its side facets were found and rejected: it rolls.
    assert!(a
        .planes
        .iter()
        .any(|p| !p.stable && p.normal[2].abs() < 0.01));
    assert_verdicts_agree(&a, 10.0);
}

/// The trap: stock parry contacts use 4 of the cap's 32 vertices. Measured here so the hook's
/// necessity stays proven: without it the cylinder does not stand on its cap on a 10° table.
#[test]
fn stock_contacts_lose_the_cylinder_caps() {
    let p = Params {
        full_support_contacts: false,
        ..Params::default()
    };
    let a = label(&prism(32, 0.05, 0.1), &p);
    let caps_stable = stable(&a).iter().filter(|n| n.z.abs() > 0.99).count();
    assert!(
        caps_stable < 2,
        "stock contacts unexpectedly held both caps"
    );
}

#[test]
fn prism_24_stands_on_its_large_faces() {
    let a = label(&prism(24, 0.05, 0.04), &Params::default());
    let s = stable(&a);
    assert!(
        has_normal(&s, DVec3::Z, 2.0) && has_normal(&s, -DVec3::Z, 2.0),
        "{s:?}"
    );
    assert_eq!(s.len(), 2);
}

#[test]
fn cone_base_only() {
    let a = label(&cone(32, 0.05, 0.12), &Params::default());
    let s = stable(&a);
    assert_eq!(s.len(), 1, "{:#?}", a.planes);
    assert!(has_normal(&s, -DVec3::Z, 2.0));
}

#[test]
fn sphere_has_no_stable_plane() {
    let a = label(&uv_sphere(0.05, 48, 24), &Params::default());
    assert!(stable(&a).is_empty(), "{:#?}", a.planes);
}

#[test]
fn hemisphere_flat_face_only() {
    let a = label(&hemisphere(0.05, 64, 32), &Params::default());
    let s = stable(&a);
    assert_eq!(s.len(), 1, "{:#?}", a.planes);
    assert!(has_normal(&s, -DVec3::Z, 1.0));
}

#[test]
fn four_legged_table_stands_on_the_implicit_plane_under_its_legs() {
    let a = label(&table(0.2, 0.12, 0.015, 0.1, 0.015), &Params::default());
    let under_legs = a
        .planes
        .iter()
        .find(|p| angle_deg(DVec3::from_array(p.normal), -DVec3::Z) < 1.0)
        .expect("implicit plane under the legs");
    assert!(under_legs.stable);
    assert!(
        under_legs.refined,
        "normal comes from the hull facet spanning the legs"
    );
    // Support points are only on the four leg ends.
    assert!(under_legs.support_points > 0);
}

#[test]
fn cylinder_16_side_facets_hold_at_10_but_tip_past_11_25_degrees() {
    // Adjacent side facets of a 16-gon meet at 22.5°: a facet rolls over only when the table
    // tilts past half of that, 11.25°.
    let mesh = prism(16, 0.04, 0.2);
    let at10 = label(&mesh, &Params::default());
    let sides: Vec<_> = at10
        .planes
        .iter()
        .filter(|p| p.normal[2].abs() < 0.01 && p.refined)
        .collect();
    assert!(sides.len() >= 4, "{:#?}", at10.planes);
    for s in &sides {
        assert!(
            (s.tilt_margin_deg - 11.25).abs() < 0.05,
            "{}",
            s.tilt_margin_deg
        );
        assert!(s.stable, "side facet {:?} fell at 10°", s.normal);
    }
    let at13 = label(
        &mesh,
        &Params {
            tilt_deg: 13.0,
            ..Params::default()
        },
    );
    for s in at13.planes.iter().filter(|p| p.normal[2].abs() < 0.01) {
        assert!(!s.stable, "side facet {:?} held at 13°", s.normal);
    }
}

#[test]
fn same_input_same_bytes() {
    let mesh = prism(7, 0.05, 0.08);
    let p = Params {
        seed: 42,
        ..Params::default()
    };
    let a = serde_json::to_vec(&label(&mesh, &p)).unwrap();
    let b = serde_json::to_vec(&label(&mesh, &p)).unwrap();
    assert_eq!(a, b);
    let other = serde_json::to_vec(&label(
        &mesh,
        &Params {
            seed: 43,
            ..Params::default()
        },
    ))
    .unwrap();
    assert_ne!(a, other, "the seed reaches the annotation");
}

/// The contact hook finds the vertices near the table by a search of the hull's edge graph; a
/// model without triangles makes it scan every vertex. Both must give the same simulation, bit
/// for bit, on the smooth generated meshes where the search skips most of the hull.
#[test]
fn contact_search_simulates_exactly_what_a_full_scan_does() {
    use glam::DQuat;
    use uop_labeler::physics::{run_trials, SimSettings};
    let params = Params::default();
    let mut checked = 0;
    for i in 0..40 {
        let o = uop_synth::generate(0, i);
        let p = uop_labeler::annotate::prepare_object(&o.name, &o.mesh, &params).unwrap();
        if p.model.hull.len() < 150 {
            continue;
        }
        let starts: Vec<DQuat> = (0..6)
            .map(|k| DQuat::from_euler(glam::EulerRot::XYZ, 0.7 * k as f64, 0.4 * k as f64, 0.1))
            .collect();
        // Drops on the level table; tilt trials, with and without held contacts, on the 10° one.
        for (gravity, held) in [
            (glam::DVec3::new(0.0, 0.0, -9.81), false),
            (uop_labeler::annotate::tilted_gravity(10.0), false),
            (uop_labeler::annotate::tilted_gravity(10.0), true),
        ] {
            let settings = SimSettings {
                dt: params.dt,
                gravity,
                friction: params.friction,
                solver_iterations: params.solver_iterations,
                window: params.window,
                stop_at_rest: true,
                eps_rest: params.eps_rest,
                max_steps: 600,
                gap: params.release_gap * p.size,
                abort_beyond: None,
                full_support_contacts: true,
                held_contacts: held,
            };
            let searched = run_trials(&p.model, &starts, &settings);
            let mut scan = p.model.clone();
            scan.triangles.clear();
            let scanned = run_trials(&scan, &starts, &settings);
            assert_eq!(searched, scanned, "{}", o.name);
        }
        checked += 1;
        if checked == 4 {
            break;
        }
    }
    assert!(checked >= 3, "generated meshes with large hulls: {checked}");
}

/// The generated prism whose hexagonal caps never came to rest on the 10° table (`uop synth
/// --seed 0`, object 75: README, "Why never_settled trials never rest"): with four slots the
/// contacts were re-chosen every step and left out the sinking downhill corner in a 12-step
/// cycle. The tilt trials now hold their contacts on eight slots, and every plane the rolled hull
/// holds by more than the audit's band is held by the simulation too, each trial at rest.
#[test]
fn the_generated_prism_rests_on_its_hexagonal_caps() {
    use uop_labeler::audit::{audit, Reason};
    let o = uop_synth::generate(0, 75);
    assert_eq!(o.name, "000075_prism");
    let params = Params::default();
    let a = label(&o.mesh, &params);
    let caps: Vec<_> = a
        .planes
        .iter()
        .filter(|p| p.rocking_margin_deg > params.tilt_deg + 2.0)
        .collect();
    assert!(caps.len() >= 2, "{:#?}", a.planes);
    for p in caps {
        assert!(p.stable, "{p:?}");
        for t in &p.tilt_trials {
            assert!(t.instability.is_some_and(|u| u < params.eps_tilt), "{t:?}");
        }
    }
    let never: Vec<_> = audit(&a)
        .into_iter()
        .filter(|d| d.reason == Reason::NeverSettled)
        .collect();
    assert!(never.is_empty(), "{never:?}");
}

/// Tall prisms with five to twelve sides: more cap corners than one manifold's four slots, and
/// caps whose margin (13–18°) is not far above the 10° table's, the shapes on which contacts
/// re-chosen every step left 7 of these 16 caps rocking to the end of some trial. Every trial on
/// every cap now comes to rest, unturned, and every cap is held.
#[test]
fn tall_prism_caps_with_more_corners_than_slots_come_to_rest_on_the_tilted_table() {
    let params = Params::default();
    let radius = 0.03;
    for n in 5..=12 {
        for height_over_radius in [6.0, 7.0] {
            let a = label(&prism(n, radius, height_over_radius * radius), &params);
            let caps: Vec<_> = a
                .planes
                .iter()
                .filter(|p| p.normal[2].abs() > 0.99)
                .collect();
            assert_eq!(
                caps.len(),
                2,
                "{n}-gon, h/r {height_over_radius}: {:#?}",
                a.planes
            );
            for cap in caps {
                assert!(cap.stable, "{n}-gon, h/r {height_over_radius}: {cap:?}");
                for t in &cap.tilt_trials {
                    assert!(
                        t.instability.is_some_and(|u| u < params.eps_tilt) && t.rotation_deg < 0.5,
                        "{n}-gon, h/r {height_over_radius}: {t:?}"
                    );
                }
            }
        }
    }
}
