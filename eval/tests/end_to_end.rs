//! A labelled dataset evaluated end to end: meshes, shards, trials, determinism, bad meshes.

use glam::DVec3;
use std::path::Path;
use uop_eval::{evaluate, Bbf, Chsa, EvalConfig, EvalError, PlacementMethod, Rpf, ViewSet};

mod common;
use common::dataset;

fn methods() -> Vec<Box<dyn PlacementMethod + Send + Sync>> {
    vec![Box::new(Chsa), Box::new(Bbf), Box::new(Rpf::with_seed(0))]
}

fn config(meshes: &Path) -> EvalConfig {
    let mut c = EvalConfig::new(meshes);
    c.duration_s = 2.0;
    c.views = ViewSet::Both;
    c
}

#[test]
fn dataset_evaluates_deterministically_and_bad_meshes_fail_clearly() {
    let tmp = tempfile::tempdir().unwrap();
    let (meshes, data) = dataset(tmp.path());

    // The clouds are in the frame of the mesh the physics uses: every surface point lies on
    // the normalised mesh's hull (inside it, and the cloud reaches each hull facet).
    let rec = uop_dataset::ShardReader::open(data.join("shard-00000.mcap"))
        .unwrap()
        .read_objects()
        .into_result()
        .unwrap();
    for r in &rec {
        let prepared = uop_eval::data::prepare(&meshes, &r.annotation).unwrap();
        let pts = uop_eval::data::points(&r.surface.points);
        for f in &prepared.hull.facets {
            let reach = pts
                .iter()
                .map(|p| {
                    f.normal
                        .dot(DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64))
                })
                .fold(f64::NEG_INFINITY, f64::max);
            assert!(reach <= f.offset + 1e-5, "a point lies outside the hull");
            if f.area > 1e-3 {
                assert!(
                    reach > f.offset - 2e-3,
                    "no point near a facet of area {}",
                    f.area
                );
            }
        }
    }

    let mut cfg = config(&meshes);
    cfg.unseen_categories.insert("bowl".into());
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let two = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    let a = one
        .install(|| evaluate(&data, &cfg, &methods(), &()))
        .unwrap();
    let b = two
        .install(|| evaluate(&data, &cfg, &methods(), &()))
        .unwrap();
    assert_eq!(a.trials, b.trials, "results depend on the thread count");
    assert_eq!(a.objects, 3);
    // Per object: 2 partial views + the whole cloud, 3 methods each.
    assert_eq!(a.trials.len(), 3 * 3 * 3);
    assert!(a.trials.iter().any(|t| !t.seen) && a.trials.iter().any(|t| t.seen));
    assert!(a.trials.iter().all(|t| t.seen == (t.category != "bowl")));
    // Categories are the kinds the synth manifest stores for each file.
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(meshes.join("synth.json")).unwrap()).unwrap();
    for o in manifest["objects"].as_array().unwrap() {
        let id = format!("id-{}", o["file"].as_str().unwrap());
        let kind = o["kind"].as_str().unwrap();
        assert!(a
            .trials
            .iter()
            .filter(|t| t.object_id == id)
            .all(|t| t.category == kind));
    }
    assert!(a.sim_steps > 0);
    // Whole clouds of these simple shapes: CHSA finds a stable face.
    let whole_chsa: Vec<_> = a
        .trials
        .iter()
        .filter(|t| t.method == "chsa" && t.view == uop_eval::ViewKind::Whole)
        .collect();
    assert_eq!(whole_chsa.len(), 3);
    assert!(whole_chsa.iter().filter(|t| t.success()).count() >= 2);
    let out = tmp.path().join("out");
    uop_eval::report::write_all(&a, &out).unwrap();
    assert!(out.join("tables.md").exists());

    // A missing catalog root.
    let err = evaluate(&data, &config(&tmp.path().join("nowhere")), &methods(), &()).unwrap_err();
    assert!(matches!(err, EvalError::MeshMissing { .. }), "{err}");
    assert!(err.to_string().contains("--meshes"));
    // A mesh that changed since it was labelled.
    let first = std::fs::read_dir(&meshes)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.extension().is_some_and(|e| e == "obj"))
        .unwrap();
    let mut text = std::fs::read_to_string(&first).unwrap();
    text.push_str("\n# edited\n");
    std::fs::write(&first, text).unwrap();
    let err = evaluate(&data, &config(&meshes), &methods(), &()).unwrap_err();
    assert!(matches!(err, EvalError::MeshChanged { .. }), "{err}");
}
