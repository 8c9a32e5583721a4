//! Single-view partial point clouds: geometry, occlusion, labels, noise, determinism.

use glam::{DQuat, DVec3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rapier3d::parry::math::Vector;
use rapier3d::parry::query::PointQuery;
use rapier3d::parry::shape::TriMesh;
use uop_labeler::views::{
    look_at, DepthNoise, PartialView, SupportLabels, SupportPlane, ViewParams, ViewScene,
};
use uop_labeler::Mesh;
use uop_synth::{box_mesh, l_block, prism, uv_sphere};

const FRACTION: f64 = 0.05;

/// The six face planes of a centred box, in the order −z, +z, −x, +x, −y, +y, all stable,
/// each holding the bottom 5 % of the extent along its normal. Points near an edge lie in two
/// regions; the instance is the first stable plane, so the caps come first.
fn box_labels(sx: f64, sy: f64, sz: f64) -> SupportLabels {
    let half = [sx / 2.0, sy / 2.0, sz / 2.0];
    let mut planes = Vec::new();
    for axis in [2, 0, 1] {
        for sign in [-1.0, 1.0] {
            let mut n = DVec3::ZERO;
            n[axis] = sign;
            let h = half[axis];
            planes.push(SupportPlane::from_extent(n, -h, h, FRACTION, true));
        }
    }
    SupportLabels { planes }
}

const BOTTOM: i32 = 0;
const TOP: i32 = 1;

fn scene(mesh: &Mesh, labels: SupportLabels) -> ViewScene {
    ViewScene::new(mesh, labels).expect("scene")
}

fn render_at(scene: &ViewScene, position: DVec3, up: DVec3, params: &ViewParams) -> PartialView {
    let rot = look_at(position, DVec3::ZERO, up);
    scene.render(rot, position, params, &mut ChaCha8Rng::seed_from_u64(1))
}

fn pts(view: &PartialView) -> impl Iterator<Item = DVec3> + '_ {
    view.points
        .iter()
        .map(|p| DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64))
}

fn parry_mesh(mesh: &Mesh) -> TriMesh {
    let v = mesh
        .vertices
        .iter()
        .map(|v| Vector::new(v[0] as f32, v[1] as f32, v[2] as f32))
        .collect();
    TriMesh::new(v, mesh.triangles.clone()).expect("trimesh")
}

/// f32 output coordinates of a 0.2 m object: half an ulp at 0.1 m is ~4e-9 m.
const F32_TOL: f64 = 1e-7;

#[test]
fn camera_convention_is_opencv() {
    // Above the object, looking down, image "up" towards +y.
    let rot = look_at(DVec3::new(0.0, 0.0, 0.7), DVec3::ZERO, DVec3::Y);
    assert!(
        (rot * DVec3::Z - DVec3::NEG_Z).length() < 1e-12,
        "z forward"
    );
    assert!(
        (rot * DVec3::Y - DVec3::NEG_Y).length() < 1e-12,
        "y down the image"
    );
    assert!((rot * DVec3::X - DVec3::X).length() < 1e-12, "x right");
    // Degenerate hints still give a rotation looking at the target.
    let rot = look_at(DVec3::new(0.0, 0.0, 0.7), DVec3::ZERO, DVec3::Z);
    assert!((rot * DVec3::Z - DVec3::NEG_Z).length() < 1e-12);
    assert!((rot.length() - 1.0).abs() < 1e-12);
}

#[test]
fn box_from_above_shows_only_its_top_face() {
    // The top (z = 0.052) is not on a voxel boundary, so the face fills one layer of voxels.
    let (sx, sy, sz) = (0.2, 0.15, 0.104);
    let s = scene(&box_mesh(sx, sy, sz), box_labels(sx, sy, sz));
    let params = ViewParams::default();
    let view = render_at(&s, DVec3::new(0.0, 0.0, 0.7), DVec3::Y, &params);
    assert_eq!(view.points.len(), params.points);
    for p in pts(&view) {
        assert!(
            (p.z - sz / 2.0).abs() < F32_TOL,
            "point {p} is not on the top face"
        );
        assert!(p.x.abs() <= sx / 2.0 + F32_TOL && p.y.abs() <= sy / 2.0 + F32_TOL);
    }
    // The top face is 0.2 × 0.15 m: 40 × 30 voxels of 5 mm.
    assert!(
        (1000..=1300).contains(&view.unique_points),
        "unique points {}",
        view.unique_points
    );
    assert!(view.instance.iter().all(|&i| i == TOP));
    assert!(view
        .plane_mask
        .iter()
        .all(|&m| m & (1 << TOP) != 0 && m & (1 << BOTTOM) == 0));
    // Points near the rim are also in a side's region.
    assert!(view.plane_mask.iter().any(|&m| m.count_ones() > 1));
}

#[test]
fn elevation_band_at_the_pole_looks_straight_down() {
    let s = scene(&box_mesh(0.2, 0.2, 0.2), SupportLabels::default());
    let params = ViewParams {
        views: 4,
        min_elevation_deg: 90.0,
        max_elevation_deg: 90.0,
        ..ViewParams::default()
    };
    let views = s.render_views(&params, 3);
    assert_eq!(views.len(), 4);
    for v in &views {
        let d = v.position.length();
        assert!((0.5..=1.0).contains(&d), "distance {d}");
        assert!(v.position.x.abs() < 1e-9 && v.position.y.abs() < 1e-9);
        assert!(pts(v).all(|p| (p.z - 0.1).abs() < F32_TOL));
        // Unlabelled scene: nothing is stable.
        assert!(v.instance.iter().all(|&i| i == -1) && v.stable.iter().all(|&s| !s));
    }
}

#[test]
fn every_point_lies_on_the_surface() {
    let meshes = [
        box_mesh(0.2, 0.12, 0.08),
        prism(32, 0.1, 0.2),
        l_block(0.2, 0.1, 0.2, 0.05, 0.05),
        uv_sphere(0.1, 48, 24),
    ];
    let params = ViewParams::default();
    for (m, mesh) in meshes.iter().enumerate() {
        let s = scene(mesh, SupportLabels::default());
        let tm = parry_mesh(mesh);
        for view in s.render_views(&params, 11) {
            assert_eq!(view.points.len(), params.points, "mesh {m}");
            for p in &view.points {
                let d = tm.distance_to_local_point(Vector::new(p[0], p[1], p[2]), false);
                assert!(d < 1e-4, "mesh {m}: point {p:?} is {d} m off the surface");
            }
        }
    }
}

#[test]
fn bottom_face_seen_from_below_is_the_bottom_plane() {
    let (sx, sy, sz) = (0.2, 0.16, 0.12);
    let s = scene(&box_mesh(sx, sy, sz), box_labels(sx, sy, sz));
    let view = render_at(
        &s,
        DVec3::new(0.0, 0.0, -0.7),
        DVec3::Y,
        &ViewParams::default(),
    );
    assert_eq!(view.points.len(), 2048);
    assert!(
        view.instance.iter().all(|&i| i == BOTTOM),
        "all points on the −z plane"
    );
    assert!(view.stable.iter().all(|&s| s));
    assert!(view.plane_mask.iter().all(|&m| m & 0b11 == 1 << BOTTOM));
}

#[test]
fn a_box_from_the_side_shows_no_hidden_face() {
    let h = 0.1;
    let s = scene(
        &box_mesh(2.0 * h, 2.0 * h, 2.0 * h),
        SupportLabels::default(),
    );
    let view = render_at(
        &s,
        DVec3::new(0.7, 0.0, 0.0),
        DVec3::Z,
        &ViewParams::default(),
    );
    assert_eq!(view.points.len(), 2048);
    assert!(
        pts(&view).all(|p| p.x > h - F32_TOL),
        "only the +x face is visible"
    );
}

#[test]
fn the_foot_of_an_l_block_hides_the_bottom_of_its_upright() {
    // Foot: x in [-0.1, 0.1], z in [-0.1, -0.05]; upright: x in [-0.1, -0.05], z up to 0.1.
    let mesh = l_block(0.2, 0.1, 0.2, 0.05, 0.05);
    let s = scene(&mesh, SupportLabels::default());
    let cam = DVec3::new(0.6, 0.0, -0.08);
    let rot = look_at(cam, DVec3::new(0.0, 0.0, -0.08), DVec3::Z);
    let params = ViewParams {
        voxel_size: 0.002,
        ..ViewParams::default()
    };
    let view = s.render(rot, cam, &params, &mut ChaCha8Rng::seed_from_u64(5));
    let (mut foot, mut upright) = (0, 0);
    let mut lowest_upright = f64::MAX;
    for p in pts(&view) {
        if (p.x - 0.1).abs() < F32_TOL {
            assert!((-0.1 - F32_TOL..=-0.05 + F32_TOL).contains(&p.z));
            foot += 1;
        } else if (p.x + 0.05).abs() < F32_TOL {
            // The sight line crosses the foot's end (x = 0.1) above the foot's top.
            let f = (cam.x - 0.1) / (cam.x - p.x);
            let z_at_end = cam.z + f * (p.z - cam.z);
            assert!(z_at_end >= -0.05 - 1e-6, "{p} is behind the foot");
            lowest_upright = lowest_upright.min(p.z);
            upright += 1;
        } else {
            panic!("{p} is on a face the camera cannot see");
        }
    }
    assert!(
        foot > 100 && upright > 100,
        "foot {foot}, upright {upright}"
    );
    // The occlusion boundary on the upright is at z ≈ -0.041; the cloud reaches it.
    assert!(
        lowest_upright < -0.035,
        "lowest upright point {lowest_upright}"
    );
}

#[test]
fn views_are_deterministic_and_seeded() {
    let s = scene(&prism(24, 0.1, 0.2), SupportLabels::default());
    let params = ViewParams {
        depth_noise: Some(DepthNoise::default()),
        ..ViewParams::default()
    };
    let a = s.render_views(&params, 42);
    let b = s.render_views(&params, 42);
    assert_eq!(a, b);
    let bits = |v: &[PartialView]| -> Vec<u32> {
        v.iter()
            .flat_map(|v| v.points.iter().flatten().map(|c| c.to_bits()))
            .collect()
    };
    assert_eq!(bits(&a), bits(&b));
    let c = s.render_views(&params, 43);
    assert_ne!(a, c);
    assert_eq!(a.len(), 8);
    for v in &a {
        assert_eq!(v.points.len(), params.points);
        assert_eq!(v.stable.len(), params.points);
        assert_eq!(v.instance.len(), params.points);
        assert_eq!(v.plane_mask.len(), params.points);
        assert!(v.hits >= v.unique_points);
    }
    // Views differ from each other.
    assert_ne!(a[0].points, a[1].points);
}

#[test]
fn unique_points_are_plausible_for_a_box_at_tabletop_range() {
    let s = scene(&box_mesh(0.2, 0.2, 0.2), SupportLabels::default());
    let params = ViewParams {
        views: 16,
        min_distance: 0.7,
        max_distance: 0.7,
        ..ViewParams::default()
    };
    for v in s.render_views(&params, 9) {
        assert!(
            (300..=6000).contains(&v.unique_points),
            "unique points {}",
            v.unique_points
        );
        assert!(v.hits > v.unique_points);
        assert_eq!(v.points.len(), 2048);
    }
}

#[test]
fn few_points_are_resampled_and_every_distinct_point_is_kept() {
    let s = scene(&box_mesh(0.19, 0.19, 0.19), SupportLabels::default());
    let params = ViewParams {
        voxel_size: 0.02,
        ..ViewParams::default()
    };
    let view = render_at(&s, DVec3::new(0.0, 0.0, 0.7), DVec3::Y, &params);
    // 10 × 10 voxels of 2 cm on the top face.
    assert_eq!(view.unique_points, 100);
    assert_eq!(view.points.len(), 2048);
    let mut distinct: Vec<[u32; 3]> = view.points.iter().map(|p| p.map(f32::to_bits)).collect();
    distinct.sort_unstable();
    distinct.dedup();
    assert_eq!(distinct.len(), 100);
}

#[test]
fn depth_noise_moves_points_but_keeps_labels() {
    let (sx, sy, sz) = (0.2, 0.2, 0.1);
    let s = scene(&box_mesh(sx, sy, sz), box_labels(sx, sy, sz));
    let cam = DVec3::new(0.0, 0.0, -0.7);
    let clean = render_at(&s, cam, DVec3::Y, &ViewParams::default());
    // σ = 8 mm against a 5 mm band (5 % of 0.1 m): many noisy points leave the band.
    let noisy_params = ViewParams {
        depth_noise: Some(DepthNoise {
            sigma_m: 0.008,
            sigma_per_m2: 0.0,
        }),
        ..ViewParams::default()
    };
    let noisy = render_at(&s, cam, DVec3::Y, &noisy_params);
    assert_eq!(noisy.points.len(), 2048);
    assert_ne!(clean.points, noisy.points);
    assert!(noisy.instance.iter().all(|&i| i == BOTTOM));
    let clean_masks = |v: &PartialView| v.plane_mask.iter().all(|&m| m & 0b11 == 1 << BOTTOM);
    assert!(clean_masks(&noisy) && clean_masks(&clean));
    let band = &s.labels().planes[BOTTOM as usize];
    let outside = pts(&noisy)
        .filter(|p| band.normal.dot(*p) < band.threshold)
        .count();
    assert!(outside > 300, "only {outside} noisy points left the band");
}

#[test]
fn depth_noise_has_the_configured_sigma() {
    let (sx, sy, sz) = (0.2, 0.2, 0.1);
    let s = scene(&box_mesh(sx, sy, sz), SupportLabels::default());
    let noise = DepthNoise {
        sigma_m: 0.002,
        sigma_per_m2: 0.004,
    };
    // Voxels far below the pixel footprint keep every sample, so the noise is not reshaped.
    let params = ViewParams {
        depth_noise: Some(noise),
        voxel_size: 1e-5,
        ..ViewParams::default()
    };
    let cam = DVec3::new(0.0, 0.0, 0.6);
    let view = render_at(&s, cam, DVec3::Y, &params);
    assert_eq!(view.points.len(), 2048);
    // Looking straight down, every ray has unit z-component per unit depth.
    let depth = cam.z - sz / 2.0;
    let sigma = noise.sigma(depth);
    let errs: Vec<f64> = pts(&view).map(|p| p.z - sz / 2.0).collect();
    let n = errs.len() as f64;
    let mean = errs.iter().sum::<f64>() / n;
    let std = (errs.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
    assert!(mean.abs() < 4.0 * sigma / n.sqrt(), "mean {mean}");
    assert!((std / sigma - 1.0).abs() < 0.08, "std {std} vs σ {sigma}");
}

#[test]
fn nothing_in_view_gives_an_empty_view() {
    let s = scene(&box_mesh(0.2, 0.2, 0.2), SupportLabels::default());
    let params = ViewParams::default();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let cam = DVec3::new(0.0, 0.0, 0.7);
    let away = look_at(cam, cam + DVec3::Z, DVec3::Y);
    let v = s.render(away, cam, &params, &mut rng);
    assert_eq!((v.hits, v.unique_points, v.points.len()), (0, 0, 0));
    assert!(v.stable.is_empty() && v.instance.is_empty() && v.plane_mask.is_empty());
    // Inside a closed object only its inner walls are in front of the camera.
    let inside = s.render(
        DQuat::IDENTITY,
        DVec3::new(0.01, 0.02, 0.0),
        &params,
        &mut rng,
    );
    assert_eq!((inside.hits, inside.points.len()), (0, 0));
}

#[test]
fn winding_and_welding_do_not_change_what_is_seen() {
    let mesh = box_mesh(0.2, 0.2, 0.2);
    let mut flipped = mesh.clone();
    for t in &mut flipped.triangles {
        t.swap(1, 2);
    }
    // A triangle soup, as STL loaders produce.
    let mut soup = Mesh::new(Vec::new(), Vec::new());
    for t in &mesh.triangles {
        let base = soup.vertices.len() as u32;
        soup.vertices.extend(t.map(|i| mesh.vertices[i as usize]));
        soup.triangles.push([base, base + 1, base + 2]);
    }
    let soup = Mesh::new(soup.vertices, soup.triangles);
    let params = ViewParams::default();
    let reference = scene(&mesh, SupportLabels::default()).render_views(&params, 2);
    for m in [&flipped, &soup] {
        let s = scene(m, SupportLabels::default());
        let views = s.render_views(&params, 2);
        for (a, b) in views.iter().zip(&reference) {
            assert_eq!(a.points, b.points);
        }
        let inside = s.render(
            DQuat::IDENTITY,
            DVec3::ZERO,
            &params,
            &mut ChaCha8Rng::seed_from_u64(0),
        );
        assert_eq!(inside.hits, 0);
    }
}

#[test]
fn an_open_mesh_is_seen_from_both_sides() {
    // A single square: no inside, so the back is as visible as the front.
    let square = Mesh::new(
        vec![
            [-0.1, -0.1, 0.0],
            [0.1, -0.1, 0.0],
            [0.1, 0.1, 0.0],
            [-0.1, 0.1, 0.0],
        ],
        vec![[0, 1, 2], [0, 2, 3]],
    );
    let s = scene(&square, SupportLabels::default());
    let params = ViewParams::default();
    for z in [0.7, -0.7] {
        let v = render_at(&s, DVec3::new(0.0, 0.0, z), DVec3::Y, &params);
        assert_eq!(v.points.len(), 2048, "camera at z = {z}");
        assert!(pts(&v).all(|p| p.z.abs() < F32_TOL));
    }
}

#[test]
fn scene_rejects_broken_input() {
    let mut mesh = box_mesh(0.2, 0.2, 0.2);
    mesh.triangles[3][1] = 99;
    assert!(ViewScene::new(&mesh, SupportLabels::default()).is_err());
    let mut mesh = box_mesh(0.2, 0.2, 0.2);
    mesh.vertices[0][2] = f64::NAN;
    assert!(ViewScene::new(&mesh, SupportLabels::default()).is_err());
    assert!(ViewScene::new(&Mesh::new(vec![], vec![]), SupportLabels::default()).is_err());
    let labels = SupportLabels {
        planes: vec![SupportPlane {
            normal: DVec3::ZERO,
            threshold: 0.0,
            stable: true,
        }],
    };
    let err = ViewScene::new(&box_mesh(0.2, 0.2, 0.2), labels).unwrap_err();
    assert!(err.to_string().contains("plane 0"), "{err}");
}

#[test]
fn labels_pick_the_first_stable_plane_and_mask_every_plane() {
    let labels = SupportLabels {
        planes: vec![
            SupportPlane {
                normal: DVec3::NEG_Z,
                threshold: 0.0,
                stable: false,
            },
            SupportPlane {
                normal: DVec3::X,
                threshold: 0.0,
                stable: true,
            },
            SupportPlane {
                normal: DVec3::NEG_Z,
                threshold: 0.0,
                stable: true,
            },
        ],
    };
    assert_eq!(labels.label(DVec3::new(1.0, 0.0, -1.0)), (true, 1));
    assert_eq!(labels.mask(DVec3::new(1.0, 0.0, -1.0)), 0b111);
    assert_eq!(labels.label(DVec3::new(-1.0, 0.0, -1.0)), (true, 2));
    assert_eq!(labels.mask(DVec3::new(-1.0, 0.0, -1.0)), 0b101);
    assert_eq!(labels.label(DVec3::new(-1.0, 0.0, 1.0)), (false, -1));
    assert_eq!(labels.mask(DVec3::new(-1.0, 0.0, 1.0)), 0);
    // Planes past the 64th have no mask bit but can still be the instance.
    let mut many = SupportLabels::default();
    for _ in 0..70 {
        many.planes.push(SupportPlane {
            normal: DVec3::Z,
            threshold: 10.0,
            stable: true,
        });
    }
    many.planes[66].threshold = 0.0;
    assert_eq!(many.label(DVec3::Z), (true, 66));
    assert_eq!(many.mask(DVec3::Z), 0);
}

#[test]
fn validate_rejects_nonsense_and_names_the_field() {
    assert_eq!(ViewParams::default().validate(), Ok(()));
    let d = ViewParams::default;
    let cases: Vec<(ViewParams, &str)> = vec![
        (ViewParams { points: 0, ..d() }, "points"),
        (
            ViewParams {
                min_distance: -0.5,
                ..d()
            },
            "min_distance",
        ),
        (
            ViewParams {
                max_distance: -1.0,
                ..d()
            },
            "max_distance",
        ),
        (
            ViewParams {
                min_distance: 1.5,
                ..d()
            },
            "min_distance",
        ),
        (
            ViewParams {
                max_distance: f64::NAN,
                ..d()
            },
            "max_distance",
        ),
        (
            ViewParams {
                voxel_size: 0.0,
                ..d()
            },
            "voxel_size",
        ),
        (
            ViewParams {
                voxel_size: f64::INFINITY,
                ..d()
            },
            "voxel_size",
        ),
        (
            ViewParams {
                min_elevation_deg: -91.0,
                ..d()
            },
            "min_elevation_deg",
        ),
        (
            ViewParams {
                min_elevation_deg: 30.0,
                max_elevation_deg: 10.0,
                ..d()
            },
            "min_elevation_deg",
        ),
        (
            ViewParams {
                depth_noise: Some(DepthNoise {
                    sigma_m: -0.001,
                    sigma_per_m2: 0.0,
                }),
                ..d()
            },
            "depth_noise.sigma_m",
        ),
        (
            ViewParams {
                depth_noise: Some(DepthNoise {
                    sigma_m: 0.0,
                    sigma_per_m2: f64::NAN,
                }),
                ..d()
            },
            "depth_noise.sigma_per_m2",
        ),
    ];
    for (params, field) in cases {
        let err = params.validate().expect_err(field);
        assert_eq!(err.field, field, "{err}");
    }
    let mut p = d();
    p.intrinsics.width = 0;
    assert_eq!(p.validate().unwrap_err().field, "intrinsics.width");
    let mut p = d();
    p.intrinsics.fx = 0.0;
    assert_eq!(p.validate().unwrap_err().field, "intrinsics.fx");
    let mut p = d();
    p.intrinsics.cy = f64::NAN;
    assert_eq!(p.validate().unwrap_err().field, "intrinsics.cy");
}

#[test]
fn params_round_trip_and_reject_unknown_fields() {
    let p = ViewParams {
        depth_noise: Some(DepthNoise::default()),
        ..ViewParams::default()
    };
    let json = serde_json::to_string(&p).unwrap();
    assert_eq!(serde_json::from_str::<ViewParams>(&json).unwrap(), p);
    let partial: ViewParams = serde_json::from_str(r#"{"views": 3}"#).unwrap();
    assert_eq!(
        partial,
        ViewParams {
            views: 3,
            ..ViewParams::default()
        }
    );
    assert!(serde_json::from_str::<ViewParams>(r#"{"view": 3}"#).is_err());
    let k = ViewParams::default().intrinsics;
    let (h, v) = k.fov_deg();
    assert!(
        (h - 92.9).abs() < 0.2 && (v - 76.6).abs() < 0.2,
        "{h} × {v}"
    );
}
