#![allow(dead_code)]

use glam::{DQuat, DVec3};
use std::path::Path;

/// Points on the surface of an axis-aligned box centred at the origin, on a regular grid of
/// each face that includes its edges and corners (so the hull of the cloud is the box).
pub fn box_cloud(s: [f64; 3], per_side: usize) -> Vec<DVec3> {
    let mut out = Vec::new();
    let h = [s[0] / 2.0, s[1] / 2.0, s[2] / 2.0];
    let g = |k: usize| -1.0 + 2.0 * k as f64 / (per_side - 1) as f64;
    for axis in 0..3 {
        let (a, b) = ((axis + 1) % 3, (axis + 2) % 3);
        for sign in [-1.0, 1.0] {
            for i in 0..per_side {
                for j in 0..per_side {
                    let mut p = [0.0; 3];
                    p[axis] = sign * h[axis];
                    p[a] = g(i) * h[a];
                    p[b] = g(j) * h[b];
                    out.push(DVec3::from_array(p));
                }
            }
        }
    }
    out
}

/// The part of a box cloud a camera looking from `eye` sees (faces turned towards it).
pub fn visible(points: &[DVec3], s: [f64; 3], eye: DVec3) -> Vec<DVec3> {
    points
        .iter()
        .copied()
        .filter(|p| {
            (0..3).any(|k| {
                let h = s[k] / 2.0;
                let n = DVec3::from_array({
                    let mut a = [0.0; 3];
                    a[k] = p.to_array()[k].signum();
                    a
                });
                (p.to_array()[k].abs() - h).abs() < 1e-12 && n.dot(eye - *p) > 0.0
            })
        })
        .collect()
}

pub fn f32s(points: &[DVec3]) -> Vec<[f32; 3]> {
    points.iter().map(|p| p.as_vec3().to_array()).collect()
}

pub fn rotate(points: &[DVec3], q: DQuat) -> Vec<DVec3> {
    points.iter().map(|p| q * *p).collect()
}

pub fn angle_deg(a: DVec3, b: DVec3) -> f64 {
    a.normalize()
        .dot(b.normalize())
        .clamp(-1.0, 1.0)
        .acos()
        .to_degrees()
}

/// The smallest angle from `n` to any of the six axis directions turned by `q`.
pub fn off_face_deg(n: DVec3, q: DQuat) -> f64 {
    [
        DVec3::X,
        DVec3::Y,
        DVec3::Z,
        -DVec3::X,
        -DVec3::Y,
        -DVec3::Z,
    ]
    .iter()
    .map(|a| angle_deg(n, q * *a))
    .fold(f64::INFINITY, f64::min)
}

/// Labelling parameters small enough for tests: 2,000 surface points, two 512-point views.
pub fn small_params() -> uop_labeler::Params {
    let mut p = uop_labeler::Params {
        surface_points: 2000,
        ..uop_labeler::Params::default()
    };
    p.views.views = 2;
    p.views.points = 512;
    p
}

/// Three generated meshes (`uop synth`, with its manifest) labelled into one shard; returns
/// (meshes root, dataset dir).
pub fn dataset(root: &Path) -> (std::path::PathBuf, std::path::PathBuf) {
    let meshes = root.join("meshes");
    let data = root.join("data");
    std::fs::create_dir_all(&data).unwrap();
    let paths = uop_synth::write_dataset(&meshes, 3, 0).unwrap();
    let params = small_params();
    let meta = uop_dataset::ShardProvenance {
        shard_index: 0,
        generator_version: uop_labeler::encode::GENERATOR_VERSION.into(),
        params_json: serde_json::to_string(&params).unwrap(),
        params_sha256: params.hash_hex(),
        seed: params.seed,
    };
    let mut w = uop_dataset::ShardWriter::create(&data, "shard-00000.mcap", meta).unwrap();
    for p in &paths {
        let mut ann = uop_labeler::label_file(p, &params).unwrap();
        let rel = p.file_name().unwrap().to_string_lossy().into_owned();
        ann.mesh = rel.clone();
        w.write(&uop_labeler::encode::to_records(
            &ann,
            &format!("id-{rel}"),
            "meshes",
        ))
        .unwrap();
    }
    w.finish().unwrap();
    (meshes, data)
}
