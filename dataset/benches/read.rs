//! Read throughput of whole-object annotation records (annotation topic only), one thread.
//!
//!     cargo bench -p uop-dataset --bench read
//!
//! The shard holds objects shaped like real labels: six candidate planes with five tilt trials
//! each, a ~0.6 KB parameter JSON, and a surface cloud plus views in the (skipped) cloud chunks.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use std::hint::black_box;
use uop_dataset::*;

const OBJECTS: usize = 1000;
const SURFACE_POINTS: usize = 2000;

fn params_json() -> String {
    let mut s = String::from("{");
    for (i, k) in [
        "target_size",
        "density",
        "orientation_sampling",
        "drops",
        "dedupe_yaw",
        "release_gap",
        "release_jitter_deg",
        "dt",
        "max_steps",
        "window",
        "eps_rest",
        "friction",
        "restitution",
        "cluster_eps_deg",
        "cluster_min_drops",
        "tilt_deg",
        "tilt_azimuths",
        "tilt_steps",
        "eps_tilt",
        "tilt_max_rotation_deg",
        "tilt_max_slide",
        "surface_points",
        "support_fraction",
        "seed",
        "keep_units",
    ]
    .iter()
    .enumerate()
    {
        if i > 0 {
            s.push(',');
        }
        s.push_str(&format!("\"{k}\":{}", 0.001 * (i as f64 + 1.0) * 1234.5678));
    }
    s.push('}');
    s
}

fn record(i: usize, params: &str) -> ObjectRecord {
    let id = format!("{:016x}", (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
    let normals = [
        [0.0, 0.0, -1.0],
        [0.0, 0.0, 1.0],
        [-1.0, 0.0, 0.0],
        [1.0, 0.0, 0.0],
        [0.0, -1.0, 0.0],
        [0.0, 1.0, 0.0],
    ];
    let planes: Vec<Plane> = normals
        .iter()
        .enumerate()
        .map(|(k, n)| Plane {
            normal: n.to_vec(),
            drops: 20 + k as u32,
            stable: k < 3,
            tilt_margin_deg: 12.5 + k as f64,
            analytic_stable: k < 3,
            rocking_margin_deg: 13.0 + k as f64,
            rocking_stable: k < 3,
            rocking_azimuth_deg: 22.5 * k as f64,
            rocking_rotation_deg: Some(0.2 * k as f64),
            rocking_rest_normal: n.to_vec(),
            support_points: 300,
            refined: true,
            weakest_direction: vec![n[1], n[2], n[0]],
            tilt_trials: (0..5)
                .map(|t| TiltTrial {
                    azimuth_deg: 72.0 * t as f64,
                    rotation_deg: 0.013 * t as f64,
                    slide_m: 1.5e-5 * t as f64,
                    instability: Some(3.2e-6 * (t + 1) as f64),
                    stable: k < 3,
                })
                .collect(),
        })
        .collect();
    // Points on the z = -0.05 face support plane 0 only; the rest support nothing.
    let mut points = Vec::with_capacity(3 * SURFACE_POINTS);
    let mut instance = Vec::with_capacity(SURFACE_POINTS);
    for p in 0..SURFACE_POINTS {
        let on_base = p.is_multiple_of(4);
        let u = (p as f32 * 0.618).fract() * 0.08 - 0.04;
        let v = (p as f32 * 0.414).fract() * 0.08 - 0.04;
        points.extend([u, v, if on_base { -0.05 } else { 0.0 }]);
        instance.push(if on_base { 0 } else { -1 });
    }
    let stable: Vec<bool> = instance.iter().map(|i| *i >= 0).collect();
    let plane_mask: Vec<u64> = instance
        .iter()
        .map(|i| if *i == 0 { 1 } else { 0 })
        .collect();
    let views = (0..2)
        .map(|v| PartialView {
            object_id: id.clone(),
            view_index: v,
            intrinsics: Some(CameraIntrinsics {
                width: 640,
                height: 576,
                fx: 504.0,
                fy: 504.0,
                cx: 320.0,
                cy: 288.0,
            }),
            camera_pose: Some(CameraPose {
                position: vec![0.0, 0.0, 0.5],
                orientation: vec![1.0, 0.0, 0.0, 0.0],
            }),
            points: points[..1500].to_vec(),
            instance: instance[..500].to_vec(),
            stable: stable[..500].to_vec(),
            plane_mask: plane_mask[..500].to_vec(),
            unique_points: 500,
            hits: 2100,
            noise_std_m: 0.0,
        })
        .collect::<Vec<_>>();
    ObjectRecord {
        annotation: ObjectAnnotation {
            object_id: id.clone(),
            source: "random_urdfs".into(),
            source_path: format!("random_urdfs/{i:03}/{i:03}.obj"),
            mesh_sha256: format!("{:064x}", i as u128 * 0x1234_5678_9abc_def1),
            scale: 0.8731,
            bbox_center: vec![0.01, -0.02, 0.11],
            bbox_size: vec![0.2, 0.15, 0.1],
            mass_source: MassSource::UnionVoxels as i32,
            mass_kg: 0.4,
            volume_m3: 8e-4,
            center_of_mass: vec![0.011, -0.019, 0.1],
            inertia: vec![1e-3, 0.0, 0.0, 0.0, 2e-3, 0.0, 0.0, 0.0, 3e-3],
            params_sha256: "ab".repeat(32),
            params_json: params.to_string(),
            drops: Some(DropStats {
                total: 512,
                settled: 511,
                unsettled: 1,
                simulated: 26,
                mean_steps: 700.0,
            }),
            planes,
            num_views: 2,
            num_surface_points: SURFACE_POINTS as u32,
            generator_version: "uop-farm 0.1.0".into(),
            mesh_stats: Some(MeshStats {
                vertices: 5000,
                triangles: 10000,
                parts: 3,
                hull_vertices: 200,
                hull_facets: 396,
                shells: 3,
                closed_shells: 3,
                flipped_triangles: 0,
            }),
            seed: 0,
            uncovered_face_normals: Vec::new(),
        },
        surface: SurfaceCloud {
            object_id: id,
            normals: points.iter().map(|_| 0.577).collect(),
            points,
            instance,
            stable,
            plane_mask,
        },
        views,
        audit: None,
    }
}

fn bench(c: &mut Criterion) {
    let dir = tempfile::tempdir().expect("temp dir");
    let params = params_json();
    let mut w = ShardWriter::create(
        dir.path(),
        "shard-00000.mcap",
        ShardProvenance {
            shard_index: 0,
            generator_version: "uop-farm 0.1.0".into(),
            params_json: params.clone(),
            params_sha256: "ab".repeat(32),
            seed: 0,
        },
    )
    .expect("create shard");
    for i in 0..OBJECTS {
        w.write(&record(i, &params)).expect("write");
    }
    let path = w.path().to_path_buf();
    let info = w.finish().expect("finish");
    eprintln!(
        "shard: {} objects, {} bytes ({} per object)",
        info.objects,
        info.bytes,
        info.bytes / info.objects
    );

    let mut g = c.benchmark_group("read");
    g.throughput(Throughput::Elements(OBJECTS as u64));
    g.bench_function("annotations (open + read, 1 thread)", |b| {
        b.iter(|| {
            let r = ShardReader::open(&path).expect("open");
            let got = r.read_annotations();
            assert!(got.error.is_none());
            black_box(got.items.len())
        })
    });
    let reader = ShardReader::open(&path).expect("open");
    g.bench_function("annotations (open reader, 1 thread)", |b| {
        b.iter(|| black_box(reader.annotations().filter(|a| a.is_ok()).count()))
    });
    g.sample_size(10);
    g.bench_function("whole objects (1 thread)", |b| {
        b.iter(|| black_box(reader.objects().filter(|o| o.is_ok()).count()))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
