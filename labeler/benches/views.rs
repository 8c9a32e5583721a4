//! Partial-view rendering throughput: `cargo bench -p uop-labeler --bench views`.
//!
//! Each iteration renders the default K = 8 views (512×384, 0.5–1.0 m, 5 mm voxels, 2048
//! points) of one object normalised to a 0.2 m largest side on one thread; criterion's
//! `elem/s` is views per second per core.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use glam::DVec3;
use std::hint::black_box;
use uop_labeler::views::{SupportLabels, SupportPlane, ViewParams, ViewScene};
use uop_labeler::Mesh;
use uop_synth::{box_mesh, uv_sphere, ShapeKind};

/// Largest side 0.2 m, bounding-box centre at the origin, as the pipeline hands meshes over.
fn normalised(mut mesh: Mesh) -> Mesh {
    let (lo, hi) = mesh.bounds().expect("vertices");
    let centre = (DVec3::from_array(lo) + DVec3::from_array(hi)) * 0.5;
    let scale = 0.2 / mesh.max_extent();
    for v in &mut mesh.vertices {
        *v = ((DVec3::from_array(*v) - centre) * scale).to_array();
    }
    mesh
}

/// Six axis planes, as a labelled object would carry a handful.
fn labels() -> SupportLabels {
    let planes = [
        DVec3::X,
        DVec3::NEG_X,
        DVec3::Y,
        DVec3::NEG_Y,
        DVec3::Z,
        DVec3::NEG_Z,
    ]
    .map(|n| SupportPlane::from_extent(n, -0.1, 0.1, 0.05, true));
    SupportLabels {
        planes: planes.to_vec(),
    }
}

fn bench_views(c: &mut Criterion) {
    let mut rng = uop_synth::object_rng(0, 0);
    let objects = [
        ("box", box_mesh(0.2, 0.2, 0.2)),
        ("sphere", normalised(uv_sphere(0.1, 64, 32))),
        (
            "mug",
            normalised(uop_synth::generate_kind(ShapeKind::Mug, &mut rng)),
        ),
        (
            "chair",
            normalised(uop_synth::generate_kind(ShapeKind::Chair, &mut rng)),
        ),
    ];
    let params = ViewParams::default();
    let mut group = c.benchmark_group("views");
    group.throughput(Throughput::Elements(params.views as u64));
    for (name, mesh) in &objects {
        let scene = ViewScene::new(mesh, labels()).expect("scene");
        let id = format!("{name}_{}tri", mesh.triangles.len());
        let mut seed = 0u64;
        group.bench_function(id, |b| {
            b.iter(|| {
                // A fresh seed each time: the cost over many random camera poses.
                seed += 1;
                black_box(scene.render_views(&params, seed))
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench_views);
criterion_main!(benches);
