//! The `uop` binary as a user runs it.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn uop(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_uop"))
        .args(args)
        .output()
        .expect("run uop")
}

fn write_box(dir: &Path) -> PathBuf {
    let path = dir.join("box.obj");
    let mut f = std::fs::File::create(&path).unwrap();
    uop_synth::write_obj(&uop_synth::box_mesh(0.1, 0.2, 0.3), &mut f).unwrap();
    path
}

#[test]
fn label_json_has_the_documented_fields() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = write_box(dir.path());
    let out = uop(&["label", mesh.to_str().unwrap(), "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("one JSON document");
    for key in [
        "mesh",
        "mesh_sha256",
        "scale",
        "mass_source",
        "center_of_mass",
        "drops",
        "planes",
        "params",
    ] {
        assert!(v.get(key).is_some(), "missing {key}");
    }
    assert_eq!(v["drops"]["total"], 512);
    assert!(v["drops"]["settled"].as_u64().unwrap() <= 512);
    assert_eq!(v["mass_source"], "volume");
    assert_eq!(v["mesh_sha256"].as_str().unwrap().len(), 64);
    // 0.2 m / 0.3 m.
    assert!((v["scale"].as_f64().unwrap() - 0.2 / 0.3).abs() < 1e-9);
    let planes = v["planes"].as_array().unwrap();
    let stable: Vec<_> = planes.iter().filter(|p| p["stable"] == true).collect();
    assert_eq!(stable.len(), 6);
    for p in planes {
        for key in [
            "normal",
            "drops",
            "stable",
            "tilt_margin_deg",
            "support_points",
        ] {
            assert!(p.get(key).is_some(), "plane misses {key}");
        }
    }
    assert_eq!(v["params"]["tilt_deg"], 10.0);
}

#[test]
fn label_is_byte_identical_across_runs() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = write_box(dir.path());
    let a = uop(&["label", mesh.to_str().unwrap(), "--json", "--seed", "3"]);
    let b = uop(&["label", mesh.to_str().unwrap(), "--json", "--seed", "3"]);
    assert!(a.status.success());
    assert_eq!(a.stdout, b.stdout);
}

#[test]
fn params_file_and_flags_are_applied_and_checked() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = write_box(dir.path());
    let params = dir.path().join("p.toml");
    std::fs::write(&params, "tilt_deg = 5.0\nsurface_points = 2000\n").unwrap();
    let out = uop(&[
        "label",
        mesh.to_str().unwrap(),
        "--json",
        "--params",
        params.to_str().unwrap(),
        "--friction",
        "0.7",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["params"]["tilt_deg"], 5.0);
    assert_eq!(v["params"]["surface_points"], 2000);
    assert_eq!(v["params"]["friction"], 0.7);

    std::fs::write(&params, "tilt_degrees = 5.0\n").unwrap();
    let out = uop(&[
        "label",
        mesh.to_str().unwrap(),
        "--params",
        params.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("tilt_degrees"));

    let out = uop(&["label", mesh.to_str().unwrap(), "--tilt-deg", "95"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("tilt_deg"));
}

#[test]
fn bad_meshes_fail_with_the_reason_and_the_others_still_label() {
    let dir = tempfile::tempdir().unwrap();
    write_box(dir.path());
    std::fs::write(
        dir.path().join("nan.obj"),
        "v nan 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",
    )
    .unwrap();
    std::fs::write(dir.path().join("garbage.stl"), [0x13u8; 300]).unwrap();

    let out = uop(&["label", dir.path().join("nan.obj").to_str().unwrap()]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("nan.obj") && err.contains("not finite"),
        "{err}"
    );

    let jsonl = dir.path().join("out.jsonl");
    let out = uop(&[
        "label",
        dir.path().to_str().unwrap(),
        "--out",
        jsonl.to_str().unwrap(),
    ]);
    assert!(
        !out.status.success(),
        "a failed mesh makes the run exit non-zero"
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("garbage.stl") && err.contains("nan.obj"),
        "{err}"
    );
    let text = std::fs::read_to_string(&jsonl).unwrap();
    assert_eq!(text.lines().count(), 1, "the good mesh is still labelled");

    let out = uop(&["label", "/nonexistent/mesh.obj"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/mesh.obj"));
}

#[test]
fn synth_is_deterministic_and_labels() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    for d in [&a, &b] {
        let out = uop(&[
            "synth",
            "--out",
            d.to_str().unwrap(),
            "--count",
            "4",
            "--seed",
            "9",
        ]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let mut names: Vec<_> = std::fs::read_dir(&a)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    names.sort();
    assert_eq!(names.len(), 5, "4 meshes and synth.json: {names:?}");
    for n in &names {
        assert_eq!(
            std::fs::read(a.join(n)).unwrap(),
            std::fs::read(b.join(n)).unwrap()
        );
    }
    let jsonl = dir.path().join("labels.jsonl");
    let out = uop(&[
        "label",
        a.to_str().unwrap(),
        "--out",
        jsonl.to_str().unwrap(),
        "--surface-points",
        "500",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(std::fs::read_to_string(&jsonl).unwrap().lines().count(), 4);
}

#[test]
fn synth_writes_the_table_iii_category_split() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("split");
    let o = out.to_str().unwrap();
    let r = uop(&[
        "synth",
        "--categories",
        "--train",
        "2",
        "--eval",
        "1",
        "--out",
        o,
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let split: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("split.json")).unwrap()).unwrap();
    let text = split.to_string();
    // 22 categories of 3; each file there and a mesh the labeller reads.
    let mut files = Vec::new();
    for o in split["objects"].as_array().expect("objects") {
        files.push(o["file"].as_str().unwrap().to_string());
    }
    assert_eq!(files.len(), 66, "{text}");
    for f in [
        "bed/bed_000.obj",
        "helicopter/helicopter_002.obj",
        "mug/mug_001.obj",
    ] {
        assert!(files.iter().any(|x| x == f), "{f}: {files:?}");
    }
    let label = uop(&[
        "label",
        out.join("sofa/sofa_000.obj").to_str().unwrap(),
        "--json",
    ]);
    assert!(
        label.status.success(),
        "{}",
        String::from_utf8_lossy(&label.stderr)
    );
    // Wrong flags are said, not guessed at.
    let both = uop(&["synth", "--categories", "--count", "5", "--out", o]);
    assert!(!both.status.success());
    let alone = uop(&["synth", "--train", "5", "--out", o]);
    assert!(!alone.status.success());
    assert!(
        String::from_utf8_lossy(&alone.stderr).contains("--categories"),
        "{}",
        String::from_utf8_lossy(&alone.stderr)
    );
}

#[test]
fn output_bytes_do_not_depend_on_the_thread_count() {
    let dir = tempfile::tempdir().unwrap();
    let meshes = dir.path().join("m");
    let out = uop(&["synth", "--out", meshes.to_str().unwrap(), "--count", "6"]);
    assert!(out.status.success());
    let mut outputs = Vec::new();
    for threads in ["1", "2"] {
        let f = dir.path().join(format!("t{threads}.jsonl"));
        let out = uop(&[
            "label",
            meshes.to_str().unwrap(),
            "--out",
            f.to_str().unwrap(),
            "--threads",
            threads,
            "--surface-points",
            "300",
        ]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        outputs.push(std::fs::read(&f).unwrap());
    }
    assert_eq!(outputs[0], outputs[1]);
}

#[test]
fn help_explains_the_commands() {
    let out = uop(&["--help"]);
    let text = String::from_utf8_lossy(&out.stdout);
    for cmd in ["synth", "label", "bench"] {
        assert!(text.contains(cmd));
    }
    let out = uop(&["label", "--help"]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("--params") && text.contains("--json") && text.contains("--tilt-deg"));
}

#[test]
fn label_into_an_mcap_shard_that_verifies_and_decodes() {
    let dir = tempfile::tempdir().unwrap();
    let meshes = dir.path().join("m");
    assert!(
        uop(&["synth", "--out", meshes.to_str().unwrap(), "--count", "3"])
            .status
            .success()
    );
    let shard = dir.path().join("one.mcap");
    let out = uop(&[
        "label",
        meshes.to_str().unwrap(),
        "--out",
        shard.to_str().unwrap(),
        "--surface-points",
        "1000",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v = uop(&["dataset", "verify", shard.to_str().unwrap()]);
    assert!(v.status.success(), "{}", String::from_utf8_lossy(&v.stdout));
    let cat = uop(&[
        "dataset",
        "cat",
        shard.to_str().unwrap(),
        "--topic",
        "annotation",
    ]);
    assert!(cat.status.success());
    let lines: Vec<serde_json::Value> = String::from_utf8_lossy(&cat.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 3);
    for l in &lines {
        assert_eq!(l["source"], "m");
        assert!(l["source_path"].as_str().unwrap().ends_with(".obj"));
        assert_eq!(l["num_views"], 8);
    }
    // A cut shard fails verification, naming it.
    let bytes = std::fs::read(&shard).unwrap();
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
    let v = uop(&["dataset", "verify", cut.to_str().unwrap()]);
    assert!(!v.status.success());
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&v.stdout),
        String::from_utf8_lossy(&v.stderr)
    );
    assert!(text.contains("cut.mcap"), "{text}");
}
