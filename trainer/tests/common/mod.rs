//! Test data made by the real pipeline: procedural meshes, labelled by the physics labeller,
//! written to an MCAP shard.
#![allow(dead_code)]

use std::path::Path;

use uop_labeler::params::OrientationSampling;
use uop_labeler::{label_mesh, Params, StageTimes};
use uop_synth::{generate_kind, ShapeKind};

/// Quick labelling: fewer drops and surface points, small views.
pub fn quick_params(views: usize, view_points: usize) -> Params {
    let mut p = Params {
        orientation_sampling: OrientationSampling::Sphere,
        drops: 48,
        surface_points: 3000,
        ..Params::default()
    };
    p.views.views = views;
    p.views.points = view_points;
    p
}

/// `kinds.len()` labelled objects in `dir/shard-00000.mcap`; returns the records.
pub fn write_shard(
    dir: &Path,
    kinds: &[ShapeKind],
    views: usize,
    view_points: usize,
) -> Vec<uop_dataset::ObjectRecord> {
    use rand::SeedableRng;
    let params = quick_params(views, view_points);
    let records: Vec<uop_dataset::ObjectRecord> = std::thread::scope(|s| {
        let handles: Vec<_> = kinds
            .iter()
            .enumerate()
            .map(|(i, kind)| {
                let params = &params;
                s.spawn(move || {
                    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(i as u64 + 11);
                    let mesh = generate_kind(*kind, &mut rng);
                    let name = format!("{i:03}_{}", kind.name());
                    let ann = label_mesh(&name, "", &mesh, params, &mut StageTimes::default())
                        .expect("label");
                    let id = format!("{:016x}", 0x5eed_0000u64 + i as u64);
                    uop_labeler::encode::to_records(&ann, &id, "synth")
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().expect("labelling thread"))
            .collect()
    });
    let meta = uop_dataset::ShardProvenance {
        shard_index: 0,
        generator_version: uop_labeler::encode::GENERATOR_VERSION.to_string(),
        params_json: serde_json::to_string(&params).expect("params json"),
        params_sha256: params.hash_hex(),
        seed: params.seed,
    };
    let mut w = uop_dataset::ShardWriter::create(dir, "shard-00000.mcap", meta).expect("writer");
    for r in &records {
        w.write(r).expect("write");
    }
    w.finish().expect("finish");
    records
}

/// A split that trains on every object and validates on none (so validation falls back to the
/// training objects).
pub fn all_train_split(dir: &Path, records: &[uop_dataset::ObjectRecord]) {
    let split = uop_dataset::split(
        records.iter().map(|r| (r.object_id(), "synth")),
        &uop_dataset::SplitConfig {
            train_ratio: 1.0,
            ..Default::default()
        },
    )
    .expect("split");
    split.write(dir).expect("split files");
}
