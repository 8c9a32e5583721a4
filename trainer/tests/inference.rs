//! Post-processing without a trained network: given per-point stable probabilities and
//! embeddings, mean-shift + RANSAC + scoring must return the known planes.

use glam::{DQuat, DVec3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use uop_trainer::infer::settle::RestingHull;
use uop_trainer::infer::{
    extract_planes, planes_of, rest_planes, InferError, InferParams, PointEvidence, Prediction,
    Predictor,
};
use uop_trainer::model::ModelConfig;
use uop_trainer::train::init_model;

struct Synthetic {
    points: Vec<DVec3>,
    prob: Vec<f64>,
    emb: Vec<f32>,
    bottom: DVec3,
    side: DVec3,
    pose: DQuat,
}

/// A box's partial view (0.2 × 0.1 × 0.06 m): its bottom (600 points, stable, embeddings
/// around e₀) and one side (200 points, stable, around 3·e₁) are placement planes; its top
/// (400 points) is unstable with scattered embeddings. Posed by a rotation and a translation,
/// with 1 mm noise.
fn synthetic() -> Synthetic {
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    let pose = DQuat::from_euler(glam::EulerRot::XYZ, 0.4, -0.7, 1.1);
    let shift = DVec3::new(0.3, -0.2, 0.5);
    let mut s = Synthetic {
        points: vec![],
        prob: vec![],
        emb: vec![],
        bottom: pose * DVec3::NEG_Z,
        side: pose * DVec3::X,
        pose,
    };
    let mut push = |rng: &mut ChaCha8Rng, p: DVec3, prob: f64, centre: [f32; 4], spread: f32| {
        let noise = DVec3::new(
            rng.gen_range(-1e-3..1e-3),
            rng.gen_range(-1e-3..1e-3),
            rng.gen_range(-1e-3..1e-3),
        );
        s.points.push(pose * (p + noise) + shift);
        s.prob.push(prob);
        s.emb
            .extend(centre.map(|c| c + rng.gen_range(-spread..spread)));
    };
    for _ in 0..600 {
        let p = DVec3::new(rng.gen_range(-0.1..0.1), rng.gen_range(-0.05..0.05), -0.03);
        let prob = rng.gen_range(0.7..1.0);
        push(&mut rng, p, prob, [0.0, 0.0, 0.0, 0.0], 0.1);
    }
    for _ in 0..200 {
        let p = DVec3::new(0.1, rng.gen_range(-0.05..0.05), rng.gen_range(-0.03..0.03));
        let prob = rng.gen_range(0.6..0.9);
        push(&mut rng, p, prob, [0.0, 3.0, 0.0, 0.0], 0.1);
    }
    for _ in 0..400 {
        let p = DVec3::new(rng.gen_range(-0.1..0.1), rng.gen_range(-0.05..0.05), 0.03);
        let prob = rng.gen_range(0.0..0.3);
        push(&mut rng, p, prob, [5.0, 5.0, 5.0, 5.0], 3.0);
    }
    s
}

#[test]
fn known_planes_come_back_within_three_degrees() {
    let s = synthetic();
    let params = InferParams::default();
    let planes = extract_planes(
        &PointEvidence {
            points: &s.points,
            stable_prob: &s.prob,
            embeddings: &s.emb,
            dim: 4,
        },
        &params,
    );
    assert_eq!(planes.len(), 2, "{planes:?}");
    let best = DVec3::from_array(planes[0].normal);
    let second = DVec3::from_array(planes[1].normal);
    assert!(
        best.angle_between(s.bottom).to_degrees() < 3.0,
        "best {best} vs {}",
        s.bottom
    );
    assert!(
        second.angle_between(s.side).to_degrees() < 3.0,
        "second {second} vs {}",
        s.side
    );
    assert_eq!(planes[0].members, 600);
    assert_eq!(planes[1].members, 200);
    assert!(planes[0].inliers >= 590 && planes[0].inliers <= 600);
    // Score = mean confidence × membership × inliers; the confidences are ~0.85 and ~0.75.
    let want0 = 0.85 * 600.0 / 800.0 * planes[0].inliers as f64;
    assert!(
        (planes[0].score / want0 - 1.0).abs() < 0.05,
        "{}",
        planes[0].score
    );
    assert!(planes[0].score > planes[1].score);
    // The plane's point lies on the true bottom face.
    let p = DVec3::from_array(planes[0].point);
    let on_bottom = s.pose.inverse() * (p - DVec3::new(0.3, -0.2, 0.5));
    assert!((on_bottom.z + 0.03).abs() < 2e-3, "{on_bottom}");

    // The rotation puts the best normal onto gravity, i.e. the box on its bottom.
    let pred = Prediction::from_planes(planes);
    let q = pred.rotation.expect("a rotation");
    let q = DQuat::from_xyzw(q[0], q[1], q[2], q[3]);
    assert!((q * best).angle_between(DVec3::NEG_Z) < 1e-9);
    assert!((q * s.bottom).angle_between(DVec3::NEG_Z).to_degrees() < 3.0);
}

#[test]
fn nothing_stable_means_no_plane_and_no_rotation() {
    let s = synthetic();
    let none = vec![0.1; s.points.len()];
    let planes = extract_planes(
        &PointEvidence {
            points: &s.points,
            stable_prob: &none,
            embeddings: &s.emb,
            dim: 4,
        },
        &InferParams::default(),
    );
    assert!(planes.is_empty());
    assert_eq!(Prediction::from_planes(planes).rotation, None);
}

#[test]
fn bad_clouds_give_clear_errors() {
    let cfg = ModelConfig {
        k: 8,
        ..ModelConfig::default()
    };
    let p = Predictor::from_model(
        init_model(&cfg, 0, &Default::default()),
        InferParams {
            points: 64,
            ..InferParams::default()
        },
    );
    assert_eq!(p.predict(&[]), Err(InferError::EmptyCloud));
    assert_eq!(
        p.predict(&[[0.0; 3]; 5]),
        Err(InferError::TooFewPoints { got: 5, min: 8 })
    );
    let mut cloud = vec![[0.01f32, 0.02, 0.03]; 40];
    cloud[17][1] = f32::NAN;
    assert_eq!(p.predict(&cloud), Err(InferError::NonFinite { index: 17 }));
    // A valid cloud is an answer whatever the untrained network says (maybe "no plane").
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let ok: Vec<[f32; 3]> = (0..100)
        .map(|_| [0; 3].map(|_: u8| rng.gen_range(-0.1..0.1)))
        .collect();
    let pred = p.predict(&ok).expect("an answer");
    assert_eq!(pred.rotation.is_some(), !pred.planes.is_empty());
}

/// The fallback lowers the threshold only when nothing clears it: probabilities scaled down to
/// a fifth give no plane at 0.5, and the same bottom face once the threshold is halved enough.
#[test]
fn fallback_finds_the_plane_a_timid_network_points_at() {
    let s = synthetic();
    let timid: Vec<f64> = s.prob.iter().map(|p| p / 5.0).collect();
    let e = PointEvidence {
        points: &s.points,
        stable_prob: &timid,
        embeddings: &s.emb,
        dim: 4,
    };
    let strict = InferParams::default();
    assert!(planes_of(&e, &strict).is_empty());
    let lenient = InferParams {
        fallback: true,
        ..InferParams::default()
    };
    let planes = planes_of(&e, &lenient);
    let best = DVec3::from_array(planes.first().expect("a plane").normal);
    assert!(best.angle_between(s.bottom).to_degrees() < 3.0, "{best}");
    // Where the threshold is cleared, the fallback changes nothing.
    let full = PointEvidence {
        stable_prob: &s.prob,
        ..e
    };
    assert_eq!(planes_of(&full, &lenient), extract_planes(&full, &strict));
    // Nothing near stable anywhere: still no plane, after the last halving.
    let none = vec![0.01; s.points.len()];
    assert!(planes_of(
        &PointEvidence {
            stable_prob: &none,
            ..e
        },
        &lenient
    )
    .is_empty());
}

/// Points on the surface of a box of half-extents `h`, centred on the origin, posed by `pose`.
fn box_surface(h: DVec3, pose: DQuat, n: usize, seed: u64) -> Vec<DVec3> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|i| {
            let mut p = DVec3::new(
                rng.gen_range(-h.x..h.x),
                rng.gen_range(-h.y..h.y),
                rng.gen_range(-h.z..h.z),
            );
            // Push one coordinate onto a face, cycling through the six.
            let axis = i % 3;
            let sign = if (i / 3) % 2 == 0 { 1.0 } else { -1.0 };
            p[axis] = sign * h[axis];
            pose * p
        })
        .collect()
}

/// A box set down on a plane 15° off its bottom rocks back onto the bottom face: the resting step
/// returns the face's normal exactly, where the tilted plane would have failed the 10° success
/// angle.
#[test]
fn resting_step_rocks_a_tilted_plane_back_onto_the_face() {
    let pose = DQuat::from_euler(glam::EulerRot::XYZ, 0.4, -0.7, 1.1);
    let cloud = box_surface(DVec3::new(0.1, 0.05, 0.03), pose, 3000, 7);
    let hull = RestingHull::of(&cloud).expect("a box spans a volume");
    let bottom = pose * DVec3::NEG_Z;
    for axis in [DVec3::X, DVec3::Y, DVec3::new(1.0, 1.0, 0.0).normalize()] {
        let tilted = pose * (DQuat::from_axis_angle(axis, 15f64.to_radians()) * DVec3::NEG_Z);
        let rested = hull.rest(tilted).expect("a box comes to rest");
        assert!(
            rested.angle_between(bottom).to_degrees() < 0.01,
            "from {tilted}: {rested}"
        );
    }
}

/// A tall, thin box (2 × 2 × 20 cm) cannot stand 40° off its base: the centre of mass is far
/// outside the edge it lands on, so it falls onto the side it leans towards, as the analytic
/// tipping angle atan(1/10) = 5.7° says.
#[test]
fn resting_step_lets_a_tall_box_fall_onto_its_side() {
    let cloud = box_surface(DVec3::new(0.01, 0.01, 0.1), DQuat::IDENTITY, 3000, 8);
    let hull = RestingHull::of(&cloud).expect("a volume");
    // Leaning towards +x: the bottom normal turned 40° about −y moves it towards +x.
    let lean = DQuat::from_axis_angle(DVec3::NEG_Y, 40f64.to_radians()) * DVec3::NEG_Z;
    assert!(lean.x > 0.0);
    let rested = hull.rest(lean).expect("it comes to rest on a side");
    assert!(
        rested.angle_between(DVec3::X).to_degrees() < 0.01,
        "{rested}"
    );
    // Within the tipping angle it rocks back onto its base.
    let near = DQuat::from_axis_angle(DVec3::NEG_Y, 4f64.to_radians()) * DVec3::NEG_Z;
    let back = hull.rest(near).expect("it rests on its base");
    assert!(
        back.angle_between(DVec3::NEG_Z).to_degrees() < 0.01,
        "{back}"
    );
}

/// Resting keeps each plane's fitted normal and the order of the planes, and replaces the
/// placement normal with the face's; without a hull (a flat cloud) nothing changes.
#[test]
fn rest_planes_snaps_fitted_planes_onto_hull_faces() {
    let s = synthetic();
    let e = PointEvidence {
        points: &s.points,
        stable_prob: &s.prob,
        embeddings: &s.emb,
        dim: 4,
    };
    let planes = extract_planes(&e, &InferParams::default());
    assert!(!planes.is_empty());
    let hull = RestingHull::of(&s.points);
    let rested = rest_planes(planes.clone(), hull.as_ref());
    assert_eq!(rested.len(), planes.len());
    for (r, p) in rested.iter().zip(&planes) {
        assert_eq!(r.fitted_normal, p.fitted_normal);
        assert_eq!(r.score, p.score);
    }
    // The best plane rests on the hull facet of the (noisy) bottom: an extreme facet of the
    // cloud, not the fitted plane, so it is exactly a facet normal and within the noise of the
    // bottom.
    let best = DVec3::from_array(rested[0].normal);
    assert!(best.angle_between(s.bottom).to_degrees() < 1.0, "{best}");
    let facet = hull.as_ref().and_then(|h| h.rest(best)).expect("a facet");
    assert!(
        facet.angle_between(best) < 1e-9,
        "a facet normal rests on itself"
    );
    let flat: Vec<DVec3> = s.points.iter().map(|p| DVec3::new(p.x, p.y, 0.0)).collect();
    assert!(RestingHull::of(&flat).is_none());
    assert_eq!(rest_planes(planes.clone(), None), planes);
}
