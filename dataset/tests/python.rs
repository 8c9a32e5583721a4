//! A shard decodes in Python with the PyPI `mcap` and `mcap-protobuf-support` packages alone.
//!
//! Skipped (with a message) when python3 lacks them, unless `UOP_REQUIRE_PYTHON_MCAP=1`, which
//! CI sets after installing them, so a broken install cannot pass silently.

mod common;

use common::*;
use std::process::Command;

#[test]
fn python_mcap_decodes_every_message_of_a_shard() {
    let required = std::env::var("UOP_REQUIRE_PYTHON_MCAP").is_ok_and(|v| v == "1");
    let probe = Command::new("python3")
        .args(["-c", "import mcap, mcap_protobuf.decoder"])
        .output();
    let available = matches!(&probe, Ok(o) if o.status.success());
    if !available {
        let why = match &probe {
            Ok(o) => String::from_utf8_lossy(&o.stderr).trim().to_string(),
            Err(e) => e.to_string(),
        };
        assert!(
            !required,
            "UOP_REQUIRE_PYTHON_MCAP=1 but python3 cannot import mcap_protobuf: {why}"
        );
        eprintln!(
            "skipping: python3 with mcap + mcap-protobuf-support not available \
             (python3 -m pip install mcap mcap-protobuf-support protobuf): {why}"
        );
        return;
    }

    let dir = tempdir();
    let recs = records(4, 150, 3);
    let info = write_shard(dir.path(), 0, &recs);
    let a0 = &recs[0].annotation;
    let s0 = &recs[0].surface;
    let views: usize = recs.iter().map(|r| r.views.len()).sum();
    let expect = serde_json::json!({
        "counts": {
            "/uop/annotation": 4,
            "/uop/surface": 4,
            "/uop/view": views,
            "/foxglove/surface": 4,
            "/foxglove/planes": 4,
        },
        "object_ids": recs.iter().map(|r| r.object_id()).collect::<Vec<_>>(),
        "first": {
            "scale": a0.scale,
            "source": a0.source,
            "mass_source": a0.mass_source,
            "mass_source_name": uop_dataset::MassSource::try_from(a0.mass_source).unwrap().as_str_name(),
            "planes": a0.planes.len(),
            "plane0_normal": a0.planes[0].normal,
            "instability_present": a0.planes[0].tilt_trials.iter().map(|t| t.instability.is_some()).collect::<Vec<_>>(),
            "drops_total": a0.drops.as_ref().unwrap().total,
            "mesh_vertices": a0.mesh_stats.as_ref().unwrap().vertices,
            "params_json": a0.params_json,
            // f32 → f64 is exact, and Python reads float fields as the same doubles.
            "surface_point0": s0.points[..3].iter().map(|x| *x as f64).collect::<Vec<_>>(),
            "surface_instance5": &s0.instance[..5],
            "surface_stable5": &s0.stable[..5],
            "surface_mask5": &s0.plane_mask[..5],
            "view0_fx": recs[0].views.first().and_then(|v| v.intrinsics.as_ref()).map(|i| i.fx),
            "view0_hits": recs[0].views.first().map(|v| v.hits),
        }
    });
    let expect_path = dir.path().join("expect.json");
    std::fs::write(&expect_path, serde_json::to_vec_pretty(&expect).unwrap()).unwrap();

    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/python/decode_shard.py");
    let out = Command::new("python3")
        .arg(script)
        .arg(dir.path().join(&info.file))
        .arg(&expect_path)
        .output()
        .expect("running python3");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "decode_shard.py failed\nstdout:\n{stdout}\nstderr:\n{stderr}"
    );
    assert!(stdout.contains("decode_shard: OK"), "{stdout}");
    eprintln!("{}", stdout.trim());
}
