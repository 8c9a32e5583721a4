//! The three baselines on analytic clouds.

mod common;

use common::*;
use glam::{DQuat, DVec3};
use uop_eval::methods::bbf::box_faces;
use uop_eval::methods::chsa::analyse;
use uop_eval::{Bbf, Chsa, MethodError, PlacementMethod, Rpf};

const SIZE: [f64; 3] = [0.2, 0.12, 0.06];

fn methods() -> Vec<Box<dyn PlacementMethod>> {
    vec![Box::new(Chsa), Box::new(Bbf), Box::new(Rpf::with_seed(7))]
}

fn normal(m: &dyn PlacementMethod, cloud: &[DVec3]) -> DVec3 {
    let p = m
        .place(&f32s(cloud))
        .unwrap()
        .unwrap_or_else(|| panic!("{} found no plane", m.name()));
    DVec3::from_array(p.normal)
}

/// Solid angle of an a×b rectangle seen from distance d along its central normal.
fn rect_solid_angle(a: f64, b: f64, d: f64) -> f64 {
    4.0 * (a * b / ((a * a + 4.0 * d * d) * (b * b + 4.0 * d * d)).sqrt()).asin()
}

#[test]
fn every_baseline_puts_a_turned_box_on_a_true_face() {
    let cloud = box_cloud(SIZE, 21);
    for q in [
        DQuat::IDENTITY,
        DQuat::from_euler(glam::EulerRot::XYZ, 0.3, -0.7, 1.1),
        DQuat::from_axis_angle(DVec3::new(1.0, 1.0, 1.0).normalize(), 2.0),
    ] {
        let turned = rotate(&cloud, q);
        for m in methods() {
            let n = normal(m.as_ref(), &turned);
            assert!(
                off_face_deg(n, q) < 1.0,
                "{} answered {n:?}, {:.2}° off every face",
                m.name(),
                off_face_deg(n, q)
            );
            assert!((n.length() - 1.0).abs() < 1e-9);
        }
    }
}

#[test]
fn partial_box_views_still_give_true_faces() {
    let cloud = box_cloud(SIZE, 31);
    // A camera above and to the side sees the top and two side faces. RPF segments the faces
    // it sees; PCA of such a view is skewed by the uneven sampling of the faces, so BBF's box
    // need not be the object's (this is why it does badly on partial views).
    let seen = visible(&cloud, SIZE, DVec3::new(0.6, 0.4, 0.8));
    assert!(seen.len() < cloud.len());
    let n = normal(&Rpf::with_seed(1), &seen);
    assert!(off_face_deg(n, DQuat::IDENTITY) < 2.0, "{n:?}");
    let b = normal(&Bbf, &seen);
    assert!(off_face_deg(b, DQuat::IDENTITY) > 2.0, "{b:?}");
}

#[test]
fn bbf_puts_the_largest_face_down() {
    let q = DQuat::from_euler(glam::EulerRot::ZYX, 0.4, 0.2, -0.9);
    let cloud = rotate(&box_cloud(SIZE, 21), q);
    let faces = box_faces(&cloud);
    assert_eq!(faces.len(), 6);
    // Largest faces: 0.2 × 0.12, normal along the box's z axis (its thinnest side).
    assert!(
        (faces[0].area - 0.2 * 0.12).abs() < 1e-9,
        "{}",
        faces[0].area
    );
    assert!((faces[1].area - faces[0].area).abs() < 1e-9);
    assert!((faces[2].area - 0.2 * 0.06).abs() < 1e-9);
    assert!((faces[4].area - 0.12 * 0.06).abs() < 1e-9);
    let n = normal(&Bbf, &cloud);
    assert!(angle_deg(n, q * DVec3::Z).min(angle_deg(n, q * -DVec3::Z)) < 1e-3);
}

#[test]
fn chsa_on_a_whole_box_matches_the_hull_analysis() {
    let (a, b, c) = (SIZE[0], SIZE[1], SIZE[2]);
    let h = analyse(&box_cloud(SIZE, 11)).expect("a box has a hull");
    assert!(h.center_of_mass.length() < 1e-9, "{:?}", h.center_of_mass);
    assert_eq!(h.hull.facets.len(), 6);
    // Every face of a box holds its centre of mass: six resting poses, each as likely as the
    // solid angle it subtends from the centre.
    assert_eq!(h.poses.len(), 6);
    let total: f64 = h.poses.iter().map(|p| p.probability).sum();
    assert!((total - 1.0).abs() < 1e-9);
    let expect = |n: DVec3| {
        let w = if n.z.abs() > 0.9 {
            rect_solid_angle(a, b, c / 2.0)
        } else if n.y.abs() > 0.9 {
            rect_solid_angle(a, c, b / 2.0)
        } else {
            rect_solid_angle(b, c, a / 2.0)
        };
        w / (4.0 * std::f64::consts::PI)
    };
    for p in &h.poses {
        assert!(
            // The cloud is f32: the hull's corners are off by ~1e-9 m.
            (p.probability - expect(p.normal)).abs() < 1e-6,
            "{:?}: {} vs {}",
            p.normal,
            p.probability,
            expect(p.normal)
        );
    }
    // The two big faces come first and are what CHSA answers.
    assert!(h.poses[0].normal.z.abs() > 0.999 && h.poses[1].normal.z.abs() > 0.999);
    let n = normal(&Chsa, &box_cloud(SIZE, 11));
    assert!(n.z.abs() > 0.999);
}

#[test]
fn chsa_hands_an_unstable_facet_to_the_face_it_tips_onto() {
    // A wedge (right-triangle cross-section: base 0.2 along x, back 0.05 tall, 0.1 deep) with
    // its top corner cut by a 4 mm flat facet facing up. Upside down on that facet the centre
    // of mass (x ≈ 0.067) lies far outside it, so the object tips towards +x about the facet's
    // edge onto the sloped face, which inherits the facet's chance.
    let mut pts = Vec::new();
    for &y in &[-0.05, 0.05] {
        pts.push(DVec3::new(0.0, y, 0.0));
        pts.push(DVec3::new(0.2, y, 0.0));
        pts.push(DVec3::new(0.0, y, 0.05));
        pts.push(DVec3::new(0.004, y, 0.05));
    }
    let h = analyse(&pts).expect("hull");
    assert_eq!(h.hull.facets.len(), 6);
    let facet = |n: DVec3| {
        h.hull
            .facets
            .iter()
            .position(|f| angle_deg(f.normal, n) < 1e-6)
            .unwrap_or_else(|| panic!("no facet {n:?}"))
    };
    let top = facet(DVec3::Z);
    let slope_n = DVec3::new(0.05, 0.196, 0.0).normalize();
    let slope_n = DVec3::new(slope_n.x, 0.0, slope_n.y);
    let slope = facet(slope_n);
    assert_eq!(
        h.poses.len(),
        5,
        "all but the top facet hold the centre of mass"
    );
    assert!(h.poses.iter().all(|p| angle_deg(p.normal, DVec3::Z) > 1.0));
    let on_slope = h
        .poses
        .iter()
        .find(|p| angle_deg(p.normal, slope_n) < 1e-6)
        .expect("the slope is a resting pose");
    let want = h.facet_probability[slope] + h.facet_probability[top];
    assert!((on_slope.probability - want).abs() < 1e-12);
    assert!(h.facet_probability[top] > 0.0);
    let total: f64 = h.poses.iter().map(|p| p.probability).sum();
    assert!((total - 1.0).abs() < 1e-9, "{total}");
    for p in &h.poses {
        let (margin, _) = h.hull.tilt_margin(p.normal, h.center_of_mass);
        assert!(
            margin > 0.0,
            "{:?} does not hold the centre of mass",
            p.normal
        );
    }
}

#[test]
fn regular_tetrahedron_rests_on_each_face_equally() {
    let pts = [
        DVec3::new(1.0, 1.0, 1.0),
        DVec3::new(1.0, -1.0, -1.0),
        DVec3::new(-1.0, 1.0, -1.0),
        DVec3::new(-1.0, -1.0, 1.0),
    ]
    .map(|p| p * 0.05);
    let h = analyse(&pts).expect("hull");
    assert_eq!(h.poses.len(), 4);
    for p in &h.poses {
        assert!((p.probability - 0.25).abs() < 1e-9);
    }
}

#[test]
fn rpf_ignores_outliers_and_is_deterministic() {
    let mut cloud = box_cloud(SIZE, 21);
    // A few stray returns far off the object.
    for k in 0..10 {
        cloud.push(DVec3::new(0.5 + 0.01 * k as f64, 0.4, -0.3));
    }
    let rpf = Rpf::with_seed(3);
    let kept = rpf.remove_outliers(&cloud);
    assert!(kept.iter().all(|p| p.x < 0.2), "outliers were kept");
    let n = normal(&rpf, &cloud);
    assert!(n.z.abs() > 0.999, "{n:?}");
    assert_eq!(normal(&rpf, &cloud), n, "same seed and cloud, same answer");
}

#[test]
fn bad_clouds_are_errors_and_flat_ones_have_no_plane() {
    for m in methods() {
        assert_eq!(m.place(&[]), Err(MethodError::EmptyCloud));
        let mut c = f32s(&box_cloud(SIZE, 5));
        c[3][1] = f32::NAN;
        assert_eq!(m.place(&c), Err(MethodError::NonFinite { index: 3 }));
        assert!(matches!(
            m.place(&c[..2]),
            Err(MethodError::TooFewPoints { got: 2, .. })
        ));
    }
    // Points on one plane enclose nothing: CHSA finds no pose.
    let flat: Vec<[f32; 3]> = (0..50)
        .map(|i| [(i % 7) as f32 * 0.01, (i / 7) as f32 * 0.01, 0.0])
        .collect();
    assert_eq!(Chsa.place(&flat), Ok(None));
}
