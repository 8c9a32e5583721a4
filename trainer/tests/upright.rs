//! Upright-Net: its labels and base plane through the loader's transforms, its loss against
//! hand-computed values, its placement rule, and a training run on shards labelled by the real
//! pipeline.

mod common;

use std::sync::Arc;

use burn::prelude::*;
use glam::DVec3;
use uop_synth::ShapeKind;
use uop_trainer::data::{epoch_batches, AugmentConfig, Cloud, DataConfig, Labels, ObjectData};
use uop_trainer::infer::upright::{upright_placement, UprightPredictor};
use uop_trainer::infer::{InferParams, Predictor};
use uop_trainer::loss::{one_hot_stable, upright_loss, BaseTargets, UprightLossConfig};
use uop_trainer::model::Arch;
use uop_trainer::run::{train_dir, DeviceKind};
use uop_trainer::train::{RunOptions, TrainConfig};
use uop_trainer::CpuBackend;

/// Points on the faces of the box `[−hx, hx] × [−hy, hy] × [z0, z0 + h]`, with outward normals.
fn box_surface(
    hx: f32,
    hy: f32,
    z0: f32,
    h: f32,
    per_side: usize,
) -> (Vec<[f32; 3]>, Vec<[f32; 3]>) {
    let (mut pts, mut normals) = (Vec::new(), Vec::new());
    let t = |i: usize| (i as f32 + 0.5) / per_side as f32;
    for i in 0..per_side {
        for j in 0..per_side {
            let (u, v) = (t(i), t(j));
            let x = -hx + 2.0 * hx * u;
            let y = -hy + 2.0 * hy * v;
            let z = z0 + h * v;
            for (p, n) in [
                ([x, y, z0], [0.0, 0.0, -1.0]),
                ([x, y, z0 + h], [0.0, 0.0, 1.0]),
                ([x, -hy, z], [0.0, -1.0, 0.0]),
                ([x, hy, z], [0.0, 1.0, 0.0]),
                ([-hx, -hy + 2.0 * hy * u, z], [-1.0, 0.0, 0.0]),
                ([hx, -hy + 2.0 * hy * u, z], [1.0, 0.0, 0.0]),
            ] {
                pts.push(p);
                normals.push(n);
            }
        }
    }
    (pts, normals)
}

fn box_object(id: &str) -> ObjectData {
    let (points, normals) = box_surface(1.0, 0.5, 0.2, 0.6, 24);
    let n = points.len();
    ObjectData {
        object_id: id.into(),
        views: Vec::new(),
        surface: Cloud {
            points,
            stable: vec![false; n],
            instance: vec![-1; n],
        },
        surface_normals: normals,
        plane_normals: Vec::new(),
    }
}

#[test]
fn the_base_plane_moves_with_the_cloud_through_normalisation_and_augmentation() {
    let objects = Arc::new(vec![box_object("a"), box_object("b")]);
    let cfg = DataConfig {
        points: 512,
        batch_size: 2,
        stored_views: false,
        synth_views: 3,
        labels: Labels::UPRIGHT,
        augment: AugmentConfig {
            rotate: true,
            shear: 0.1,
            jitter_sigma: 0.0,
            jitter_clip: 0.0,
            noise_sigma: 0.0,
            max_dropout: 0.2,
        },
        ..DataConfig::default()
    };
    let mut clouds = 0;
    let mut with_base = 0;
    let mut lowest_base = f64::MAX;
    for batch in epoch_batches(objects, cfg, 7, 0, true) {
        for bi in 0..batch.b {
            clouds += 1;
            let [nx, ny, nz, d] = batch.base_planes[bi].expect("upright labels give a plane");
            let normal = DVec3::new(nx, ny, nz);
            assert!((normal.length() - 1.0).abs() < 1e-9);
            let n = batch.n;
            let heights: Vec<f64> = batch.points[bi * n * 3..(bi + 1) * n * 3]
                .chunks_exact(3)
                .map(|p| {
                    // Height above the plane: −(n · x − d), the normal pointing down.
                    d - normal.dot(DVec3::new(
                        f64::from(p[0]),
                        f64::from(p[1]),
                        f64::from(p[2]),
                    ))
                })
                .collect();
            let top = heights.iter().copied().fold(f64::MIN, f64::max);
            // Nothing lies below the base plane, in any rotation or shear of the cloud.
            let lowest = heights.iter().copied().fold(f64::MAX, f64::min);
            assert!(lowest > -1e-5, "a point {lowest} below the base plane");
            for (h, &base) in heights.iter().zip(&batch.stable[bi]) {
                // The base is the bottom 5 % of the 0.6 high box: 0.03 of 0.6.
                if base {
                    assert!(*h <= 0.05 * top + 1e-5, "base point at {h} of {top}");
                } else {
                    assert!(
                        *h > 0.05 * top - 1e-5,
                        "point at {h} of {top} not labelled base"
                    );
                }
            }
            assert!(batch.instance[bi].iter().all(|&l| l == -1));
            if batch.stable[bi].iter().any(|&s| s) {
                with_base += 1;
                lowest_base = lowest_base.min(lowest);
            }
        }
    }
    assert_eq!(clouds, 6);
    assert!(with_base >= 1, "some synthesised view sees the bottom");
    // A view that sees the bottom face has points on the plane itself (a view from the side
    // sees only the sides' lowest rows, a little above it).
    assert!(
        lowest_base < 1e-4,
        "no labelled point on the base plane: {lowest_base}"
    );
}

/// A 1 × 1 × 1 cube's corners and face centres, base z = 0.
fn cube_points() -> Vec<[f32; 3]> {
    let mut pts = Vec::new();
    for z in [0.0f32, 1.0] {
        for x in [0.0f32, 0.5, 1.0] {
            for y in [0.0f32, 0.5, 1.0] {
                pts.push([x, y, z]);
            }
        }
    }
    pts
}

#[test]
fn the_geometric_terms_vanish_on_the_true_base_and_measure_a_wrong_one() {
    let device = Default::default();
    let pts = cube_points();
    let n = pts.len();
    let base: Vec<bool> = pts.iter().map(|p| p[2] == 0.0).collect();
    let targets = BaseTargets::<CpuBackend>::new(
        &[Some([0.0, 0.0, -1.0, 0.0])],
        std::slice::from_ref(&base),
        &device,
    );
    let points = Tensor::<CpuBackend, 3>::from_data(
        TensorData::new(
            pts.iter().flatten().copied().collect::<Vec<f32>>(),
            [1, n, 3],
        ),
        &device,
    );
    let loss_for = |on: &dyn Fn(usize) -> bool| {
        let logits: Vec<f32> = (0..n)
            .flat_map(|i| if on(i) { [-30.0, 30.0] } else { [30.0, -30.0] })
            .collect();
        let logits =
            Tensor::<CpuBackend, 3>::from_data(TensorData::new(logits, [1, n, 2]), &device);
        let l = upright_loss(
            logits,
            points.clone(),
            one_hot_stable(std::slice::from_ref(&base), &device),
            &targets,
            &UprightLossConfig::default(),
        );
        (
            l.semantic.into_scalar().elem::<f64>(),
            l.instance.into_scalar().elem::<f64>(),
        )
    };
    let (bce, geometric) = loss_for(&|i| base[i]);
    assert!(bce < 1e-6 && geometric.abs() < 1e-4, "{bce} {geometric}");
    // The top face: 1 away from the plane (× 0.1), the same centre once projected.
    let (_, geometric) = loss_for(&|i| !base[i]);
    assert!((geometric - 0.1).abs() < 1e-4, "{geometric}");
    // One corner of the bottom: on the plane, its centre √0.5 from the base's.
    let (_, geometric) = loss_for(&|i| i == 0);
    assert!((geometric - 0.5f64.sqrt()).abs() < 1e-4, "{geometric}");
}

#[test]
fn placement_fits_the_base_and_falls_back_to_the_centroid_rule() {
    let params = InferParams::default();
    let (pts, _) = box_surface(1.0, 0.5, 0.0, 0.6, 12);
    let pts: Vec<DVec3> = pts
        .iter()
        .map(|p| DVec3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2])))
        .collect();
    let bottom: Vec<f64> = pts
        .iter()
        .map(|p| if p.z == 0.0 { 0.9 } else { 0.1 })
        .collect();
    let n = upright_placement(&pts, &bottom, &params).expect("placement");
    assert!(n.angle_between(DVec3::NEG_Z).to_degrees() < 0.1, "{n}");
    // Two base points at one end of the bottom: away from the centroid through them.
    let mut two = vec![0.0; pts.len()];
    let ends: Vec<usize> = (0..pts.len())
        .filter(|&i| pts[i].z == 0.0 && pts[i].x > 0.9)
        .take(2)
        .collect();
    for &i in &ends {
        two[i] = 0.8;
    }
    let centroid = pts.iter().copied().sum::<DVec3>() / pts.len() as f64;
    let expected = ((pts[ends[0]] + pts[ends[1]]) * 0.5 - centroid).normalize();
    let n = upright_placement(&pts, &two, &params).expect("placement");
    assert!(n.angle_between(expected) < 1e-9);
    // None above the threshold: the likeliest point.
    let mut faint = vec![0.0; pts.len()];
    faint[ends[0]] = 0.3;
    let n = upright_placement(&pts, &faint, &params).expect("placement");
    assert!(n.angle_between(pts[ends[0]] - centroid) < 1e-9);
    assert_eq!(upright_placement(&[], &[], &params), None);
}

#[test]
fn upright_net_learns_the_base_of_labelled_objects_and_checkpoints_say_what_they_hold() {
    let data = tempfile::tempdir().unwrap();
    let kinds = [
        ShapeKind::Box,
        ShapeKind::Cylinder,
        ShapeKind::Prism,
        ShapeKind::LBlock,
    ];
    let records = common::write_shard(data.path(), &kinds, 2, 128);
    common::all_train_split(data.path(), &records);
    let mut cfg = TrainConfig {
        epochs: 30,
        warmup_epochs: 0,
        lr: 3e-3,
        patience: 1000,
        normal_check_clouds: 8,
        ..TrainConfig::default()
    };
    cfg.model.arch = Arch::UprightNet;
    cfg.model.k = 10;
    cfg.model.bn_momentum = 0.3;
    cfg.model.shared_dims = 128;
    cfg.model.attention_dims = 32;
    cfg.data.points = 128;
    cfg.data.batch_size = 8;
    cfg.data.synth_views = 0;
    cfg.data.augment = AugmentConfig::none();
    cfg.data.labels = Labels::UPRIGHT;
    cfg.infer.points = 128;

    let out = tempfile::tempdir().unwrap();
    let mismatched = TrainConfig {
        data: DataConfig {
            labels: Labels::Stable,
            ..cfg.data.clone()
        },
        ..cfg.clone()
    };
    let err = train_dir(
        data.path(),
        out.path(),
        &mismatched,
        DeviceKind::Cpu,
        &RunOptions::default(),
    )
    .expect_err("Upright-Net on stable labels");
    assert!(err.to_string().contains("upright-net"), "{err}");

    let s = train_dir(
        data.path(),
        out.path(),
        &cfg,
        DeviceKind::Cpu,
        &RunOptions::default(),
    )
    .expect("training");
    let (first, last) = (&s.history[0], s.history.last().unwrap());
    assert!(
        first.train_loss >= 3.0 * last.train_loss,
        "train loss {} → {}",
        first.train_loss,
        last.train_loss
    );
    assert!(
        last.val_accuracy > 0.95,
        "base accuracy {}",
        last.val_accuracy
    );
    assert!(
        last.val_stable_iou > 0.6,
        "base IoU {}",
        last.val_stable_iou
    );
    eprintln!(
        "upright: loss {} -> {}, accuracy {}, IoU {}, view placement error {}",
        first.train_loss,
        last.train_loss,
        last.val_accuracy,
        last.val_stable_iou,
        last.val_normal_error_deg
    );

    let meta = uop_trainer::checkpoint::read_meta(&s.best).expect("metadata");
    assert_eq!(meta.format, "upright-net/1");
    assert_eq!(meta.model.arch, Arch::UprightNet);
    let recipe = meta.provenance.expect("provenance").recipe;
    assert_eq!(recipe["data"]["labels"]["upright-base"]["fraction"], 0.05);
    let err = Predictor::load(&s.best).expect_err("UOP-Net's predictor refuses it");
    assert!(err.to_string().contains("upright-net"), "{err}");

    // Each whole surface is put down on its own bottom. (A partial view that sees only the
    // sides' lowest rows gets a RANSAC plane through those, which is Upright-Net's weakness on
    // partial clouds, so views are not asserted.)
    let predictor = UprightPredictor::load(&s.best).expect("load");
    for r in &records {
        let cloud: Vec<[f32; 3]> = r
            .surface
            .points
            .chunks_exact(3)
            .map(|c| [c[0], c[1], c[2]])
            .collect();
        let normal = predictor
            .place(&cloud)
            .expect("a usable cloud")
            .expect("a placement");
        let off = normal.angle_between(DVec3::NEG_Z).to_degrees();
        assert!(off < 5.0, "{}: placed {off}° from its base", r.object_id());
    }
}
