//! Synthetic, internally consistent records for the tests: a box with six candidate planes whose
//! labels follow the same rules the labeller uses (support = outer 5 % along the normal,
//! instance = first stable plane whose support holds the point).
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use uop_dataset::{
    CameraIntrinsics, CameraPose, DropStats, MassSource, MeshStats, ObjectAnnotation, ObjectRecord,
    PartialView, Plane, ShardProvenance, ShardSummary, ShardWriter, SurfaceCloud, TiltTrial,
};

/// xorshift64*: deterministic and dependency-free.
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Rng(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1)
    }
    pub fn next_u64(&mut self) -> u64 {
        let mut x = self.0;
        x ^= x >> 12;
        x ^= x << 25;
        x ^= x >> 27;
        self.0 = x;
        x.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    /// Uniform in [0, 1).
    pub fn f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.f64()
    }
}

pub const NORMALS: [[f64; 3]; 6] = [
    [0.0, 0.0, -1.0],
    [0.0, 0.0, 1.0],
    [-1.0, 0.0, 0.0],
    [1.0, 0.0, 0.0],
    [0.0, -1.0, 0.0],
    [0.0, 1.0, 0.0],
];

pub struct Labels {
    pub instance: Vec<i32>,
    pub stable: Vec<bool>,
    pub plane_mask: Vec<u64>,
}

/// Labels of points (object frame) of a box with half sizes `half`.
pub fn label(points: &[f32], half: [f64; 3], stable: &[bool]) -> Labels {
    let n = points.len() / 3;
    let mut out = Labels {
        instance: Vec::with_capacity(n),
        stable: Vec::with_capacity(n),
        plane_mask: Vec::with_capacity(n),
    };
    for i in 0..n {
        let p = [
            points[3 * i] as f64,
            points[3 * i + 1] as f64,
            points[3 * i + 2] as f64,
        ];
        let mut mask = 0u64;
        for (k, nrm) in NORMALS.iter().enumerate() {
            let axis = nrm.iter().position(|c| *c != 0.0).unwrap();
            let height = p[axis] * nrm[axis];
            // Extent along the normal is 2·half; the support band is its outer 5 %.
            if height >= half[axis] - 0.05 * 2.0 * half[axis] {
                mask |= 1 << k;
            }
        }
        let inst = (0..NORMALS.len())
            .find(|&k| stable[k] && mask & (1 << k) != 0)
            .map_or(-1, |k| k as i32);
        out.instance.push(inst);
        out.stable.push(inst >= 0);
        out.plane_mask.push(mask);
    }
    out
}

/// Points on the box surface with outward normals.
pub fn box_surface(rng: &mut Rng, half: [f64; 3], n: usize) -> (Vec<f32>, Vec<f32>) {
    let mut pts = Vec::with_capacity(3 * n);
    let mut nrm = Vec::with_capacity(3 * n);
    for _ in 0..n {
        let face = (rng.next_u64() % 6) as usize;
        let normal = NORMALS[face];
        let axis = normal.iter().position(|c| *c != 0.0).unwrap();
        let mut p = [0.0; 3];
        for (a, pa) in p.iter_mut().enumerate() {
            *pa = if a == axis {
                normal[a] * half[a]
            } else {
                rng.range(-half[a], half[a])
            };
        }
        pts.extend(p.iter().map(|x| *x as f32));
        nrm.extend(normal.iter().map(|x| *x as f32));
    }
    (pts, nrm)
}

fn unit(v: [f64; 3]) -> Vec<f64> {
    let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    v.iter().map(|x| x / l).collect()
}

/// A complete record; `surface_points` and `views` control its size.
pub fn record(index: usize, surface_points: usize, views: usize) -> ObjectRecord {
    let mut rng = Rng::new(index as u64 + 7);
    let half = [
        rng.range(0.02, 0.1),
        rng.range(0.02, 0.1),
        rng.range(0.02, 0.1),
    ];
    let stable = [
        true,
        index.is_multiple_of(2),
        true,
        false,
        false,
        index.is_multiple_of(3),
    ];
    let id = format!(
        "{:016x}",
        0xabc0_0000_0000_0000u64 + index as u64 * 0x1_0001
    );
    let scale = rng.range(0.5, 2.0);
    let bbox_center = vec![
        rng.range(-1.0, 1.0),
        rng.range(-1.0, 1.0),
        rng.range(-1.0, 1.0),
    ];

    let (points, normals) = box_surface(&mut rng, half, surface_points);
    let l = label(&points, half, &stable);
    let planes = NORMALS
        .iter()
        .enumerate()
        .map(|(k, n)| Plane {
            normal: unit(*n),
            drops: 10 + k as u32,
            stable: stable[k],
            tilt_margin_deg: 5.0 + k as f64 * 3.5,
            analytic_stable: stable[k] || k == 4,
            rocking_margin_deg: if stable[k] { 10.5 + k as f64 } else { 4.0 },
            rocking_stable: stable[k],
            rocking_azimuth_deg: 22.5 * k as f64,
            rocking_rotation_deg: if k == 5 { None } else { Some(0.25 * k as f64) },
            rocking_rest_normal: if k == 5 { Vec::new() } else { unit(*n) },
            support_points: l.plane_mask.iter().filter(|m| *m & (1 << k) != 0).count() as u32,
            refined: k.is_multiple_of(2),
            weakest_direction: unit([n[1] + 0.5, n[2] + 0.25, n[0] + 0.125]),
            tilt_trials: (0..5)
                .map(|t| TiltTrial {
                    azimuth_deg: t as f64 * 72.0,
                    rotation_deg: rng.range(0.0, 3.0),
                    slide_m: rng.range(0.0, 0.01),
                    instability: if t == 3 {
                        None
                    } else {
                        Some(rng.range(0.0, 1e-4))
                    },
                    stable: stable[k] || t > 2,
                })
                .collect(),
        })
        .collect();

    let views = (0..views)
        .map(|v| {
            // A camera sees roughly the faces towards it: keep points with positive dot.
            let dir = unit([
                rng.range(-1.0, 1.0),
                rng.range(-1.0, 1.0),
                rng.range(0.1, 1.0),
            ]);
            let mut vp = Vec::new();
            let mut vi = Vec::new();
            let mut vs = Vec::new();
            let mut vm = Vec::new();
            for i in 0..points.len() / 3 {
                let d: f64 = (0..3).map(|c| normals[3 * i + c] as f64 * dir[c]).sum();
                if d > 0.0 {
                    vp.extend_from_slice(&points[3 * i..3 * i + 3]);
                    vi.push(l.instance[i]);
                    vs.push(l.stable[i]);
                    vm.push(l.plane_mask[i]);
                }
            }
            let n = vi.len() as u32;
            let q = unit([rng.range(-1.0, 1.0), rng.range(-1.0, 1.0), 1.0]);
            let w = 0.5f64;
            let s = (1.0 - w * w).sqrt();
            PartialView {
                object_id: id.clone(),
                view_index: v as u32,
                intrinsics: Some(CameraIntrinsics {
                    width: 640,
                    height: 576,
                    fx: 504.0 + v as f64,
                    fy: 503.5,
                    cx: 320.25,
                    cy: 288.75,
                }),
                camera_pose: Some(CameraPose {
                    position: dir.iter().map(|c| c * 0.5).collect(),
                    orientation: vec![q[0] * s, q[1] * s, q[2] * s, w],
                }),
                points: vp,
                instance: vi,
                stable: vs,
                plane_mask: vm,
                unique_points: n.saturating_sub(v as u32),
                hits: n * 4 + 1,
                noise_std_m: if v.is_multiple_of(2) { 0.0 } else { 0.001 },
            }
        })
        .collect::<Vec<_>>();

    let annotation = ObjectAnnotation {
        object_id: id.clone(),
        source: if index % 4 == 3 {
            "random_urdfs"
        } else {
            "synth"
        }
        .into(),
        source_path: format!("meshes/obj_{index:03}.obj"),
        mesh_sha256: format!("{:064x}", index as u128 * 0x1234_5678_9abc),
        scale,
        bbox_center,
        bbox_size: half.iter().map(|h| 2.0 * h / scale).collect(),
        mass_source: [
            MassSource::Volume,
            MassSource::UnionVoxels,
            MassSource::Hull,
        ][index % 3] as i32,
        mass_kg: rng.range(0.1, 2.0),
        volume_m3: rng.range(1e-5, 1e-3),
        center_of_mass: vec![0.1, -0.2, 0.3],
        inertia: vec![1e-4, 1e-7, -2e-7, 1e-7, 2e-4, 3e-8, -2e-7, 3e-8, 3e-4],
        params_sha256: "7".repeat(64),
        params_json: r#"{"density":500.0,"dt":0.004166666666666667,"seed":0,"tilt_deg":10.0}"#
            .into(),
        drops: Some(DropStats {
            total: 512,
            settled: 500,
            unsettled: 12,
            simulated: 26,
            mean_steps: 812.5,
        }),
        planes,
        num_views: views.len() as u32,
        num_surface_points: (points.len() / 3) as u32,
        generator_version: "uop-farm 0.1.0".into(),
        mesh_stats: Some(MeshStats {
            vertices: 8 + index as u32,
            triangles: 12,
            parts: 1,
            hull_vertices: 8,
            hull_facets: 6,
            shells: 1,
            closed_shells: 1,
            flipped_triangles: index as u32 % 2,
        }),
        seed: 42 + index as u64,
        uncovered_face_normals: if index % 3 == 1 {
            vec![0.0, 0.6, -0.8]
        } else {
            Vec::new()
        },
    };
    ObjectRecord {
        annotation,
        surface: SurfaceCloud {
            object_id: id,
            points,
            normals,
            instance: l.instance,
            stable: l.stable,
            plane_mask: l.plane_mask,
        },
        views,
        audit: None,
    }
}

pub fn records(count: usize, surface_points: usize, views: usize) -> Vec<ObjectRecord> {
    (0..count)
        .map(|i| record(i, surface_points, (views + i) % (views + 2)))
        .collect()
}

pub fn meta(shard_index: u64) -> ShardProvenance {
    ShardProvenance {
        shard_index,
        generator_version: "uop-farm 0.1.0".into(),
        params_json: r#"{"density":500.0,"seed":0}"#.into(),
        params_sha256: "7".repeat(64),
        seed: 0,
    }
}

pub fn write_shard(dir: &Path, shard_index: u64, recs: &[ObjectRecord]) -> ShardSummary {
    let mut w = ShardWriter::create(
        dir,
        &uop_dataset::shard_file_name(shard_index),
        meta(shard_index),
    )
    .unwrap();
    for r in recs {
        w.write(r).unwrap();
    }
    w.finish().unwrap()
}

pub fn tempdir() -> tempfile::TempDir {
    tempfile::tempdir().unwrap()
}

pub fn copy_to(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}
