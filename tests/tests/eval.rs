//! `uop eval` as a user runs it.

use std::path::Path;
use std::process::{Command, Output};

fn uop(args: &[&str]) -> Output {
    Command::new(uop_tests::uop_bin())
        .args(args)
        .output()
        .expect("run uop")
}

fn ok(out: &Output) {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Two generated meshes labelled into `dir/shard-00000.mcap`, meshes in `dir/meshes` (the
/// layout of `uop farm local`).
fn dataset(dir: &Path) {
    let meshes = dir.join("meshes");
    ok(&uop(&[
        "synth",
        "--out",
        meshes.to_str().unwrap(),
        "--count",
        "2",
    ]));
    label(
        &meshes,
        "surface_points = 1500\n[views]\nviews = 2\npoints = 512\n",
        dir,
    );
}

/// `uop label` of `meshes` with the parameters `params_toml` into `dir/shard-00000.mcap`.
fn label(meshes: &Path, params_toml: &str, dir: &Path) -> std::path::PathBuf {
    let params = dir.join("params.toml");
    std::fs::write(&params, params_toml).unwrap();
    let shard = dir.join("shard-00000.mcap");
    ok(&uop(&[
        "label",
        meshes.to_str().unwrap(),
        "--out",
        shard.to_str().unwrap(),
        "--params",
        params.to_str().unwrap(),
    ]));
    shard
}

#[test]
fn eval_writes_tables_and_plots_and_is_deterministic() {
    let dir = tempfile::tempdir().unwrap();
    dataset(dir.path());
    let data = dir.path().to_str().unwrap();
    let run = |out: &str, threads: &str| {
        let out = dir.path().join(out);
        let o = uop(&[
            "eval",
            "--data",
            data,
            "--out",
            out.to_str().unwrap(),
            "--duration",
            "2",
            "--threads",
            threads,
            "--unseen-categories",
            "table",
        ]);
        ok(&o);
        (o, out)
    };
    let (o1, out1) = run("out1", "1");
    let (_, out2) = run("out2", "2");
    let md = String::from_utf8_lossy(&o1.stdout).into_owned();
    for m in [
        "| chsa |",
        "| bbf |",
        "| rpf |",
        "Table I",
        "Table II",
        "Table III",
    ] {
        assert!(md.contains(m), "stdout lacks {m}:\n{md}");
    }
    assert!(String::from_utf8_lossy(&o1.stderr).contains("trials per core-second"));
    for f in [
        "tables.md",
        "protocol.json",
        "table_i.csv",
        "table_ii.csv",
        "table_iii.csv",
        "trials.csv",
        "success_rate.png",
        "success_rate.svg",
        "stability.png",
        "stability.svg",
    ] {
        assert!(out1.join(f).is_file(), "{f} missing");
    }
    // 2 objects × (2 views + whole) × 3 methods, and the same with one thread or two.
    let t1 = std::fs::read_to_string(out1.join("trials.csv")).unwrap();
    assert_eq!(t1.lines().count(), 1 + 2 * 3 * 3);
    assert_eq!(
        t1,
        std::fs::read_to_string(out2.join("trials.csv")).unwrap()
    );
    assert!(t1.contains(",table,false,"), "the table counts as unseen");
}

#[test]
fn eval_explains_bad_arguments() {
    let dir = tempfile::tempdir().unwrap();
    dataset(dir.path());
    let data = dir.path().to_str().unwrap();
    let out = dir.path().join("out");
    let out = out.to_str().unwrap();
    let err = |args: &[&str]| {
        let o = uop(args);
        assert!(!o.status.success());
        String::from_utf8_lossy(&o.stderr).into_owned()
    };
    assert!(
        err(&["eval", "--data", data, "--out", out, "--model", "m.ckpt"])
            .contains("cannot load the UOP-Net model m.ckpt")
    );
    assert!(err(&[
        "eval",
        "--data",
        data,
        "--out",
        out,
        "--methods",
        "chsa,chsa"
    ])
    .contains("twice"));
    let e = err(&[
        "eval",
        "--data",
        data,
        "--out",
        out,
        "--methods",
        "upright",
        "--upright-model",
        "m.ckpt",
    ]);
    assert!(
        e.contains("cannot load the Upright-Net model m.ckpt"),
        "{e}"
    );
    // A UOP-Net checkpoint where a completion network is needed: refused by its architecture.
    let uop_net =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../trainer/model/uop-net.safetensors");
    let e = err(&[
        "eval",
        "--data",
        data,
        "--out",
        out,
        "--methods",
        "chsa-completion",
        "--completion-model",
        uop_net.to_str().unwrap(),
    ]);
    assert!(
        e.contains("architecture uop-net; this needs completion"),
        "{e}"
    );
    let e = err(&[
        "complete",
        "--data",
        dir.path().join("nowhere").to_str().unwrap(),
    ]);
    assert!(e.contains("nowhere"), "{e}");
    assert!(
        err(&["eval", "--data", data, "--out", out, "--methods", "foo"]).contains("invalid value")
    );
    assert!(err(&["eval", "--data", data, "--out", out, "--duration", "0"]).contains("duration"));
    let nowhere = dir.path().join("nowhere");
    assert!(err(&[
        "eval",
        "--data",
        data,
        "--out",
        out,
        "--meshes",
        nowhere.to_str().unwrap()
    ])
    .contains("is missing"));
    let e = err(&["eval", "--data", nowhere.to_str().unwrap(), "--out", out]);
    assert!(e.contains("no such dataset"), "{e}");
    let help = uop(&["eval", "--help"]);
    ok(&help);
    let h = String::from_utf8_lossy(&help.stdout);
    for w in [
        "--methods",
        "--views",
        "--duration",
        "--tilt-deg",
        "--meshes",
        "unseen",
    ] {
        assert!(h.contains(w), "help lacks {w}");
    }
}

/// The whole researcher's path: train a (tiny) UOP-Net on the shard, then evaluate it beside
/// the baselines; every method gets a row, and the trials are the same with one or two threads.
#[test]
fn eval_runs_a_trained_uop_net_beside_the_baselines() {
    let dir = tempfile::tempdir().unwrap();
    dataset(dir.path());
    let data = dir.path().to_str().unwrap();
    let model_dir = dir.path().join("model");
    ok(&uop(&[
        "train",
        "--data",
        data,
        "--out",
        model_dir.to_str().unwrap(),
        "--epochs",
        "1",
        "--batch-size",
        "4",
        "--points",
        "128",
        "--k",
        "8",
    ]));
    let trained = model_dir.join("best.safetensors");
    assert!(trained.is_file(), "training wrote no best.safetensors");
    // The researcher calibrates before evaluating: the printed grid marks its choice, and a
    // missing dataset is said, not a panic.
    let model = model_dir.join("calibrated.safetensors");
    let o = uop(&[
        "calibrate",
        "--model",
        trained.to_str().unwrap(),
        "--data",
        data,
        "--out",
        model.to_str().unwrap(),
        "--points",
        "128,256",
    ]);
    ok(&o);
    let printed = String::from_utf8_lossy(&o.stdout);
    assert_eq!(printed.matches("<- chosen").count(), 1, "{printed}");
    assert!(model.is_file(), "calibration wrote no checkpoint");
    let o = uop(&[
        "calibrate",
        "--model",
        trained.to_str().unwrap(),
        "--data",
        dir.path().join("absent").to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("calibrating"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let o = uop(&[
        "calibrate",
        "--model",
        trained.to_str().unwrap(),
        "--data",
        data,
        "--points",
        "4",
    ]);
    assert!(!o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("cannot resample to 4 points"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let run = |out: &str, threads: &str| {
        let out = dir.path().join(out);
        let o = uop(&[
            "eval",
            "--data",
            data,
            "--out",
            out.to_str().unwrap(),
            "--model",
            model.to_str().unwrap(),
            "--duration",
            "1",
            "--views",
            "partial",
            "--threads",
            threads,
        ]);
        ok(&o);
        (o, out)
    };
    let (o1, out1) = run("out1", "1");
    let (_, out2) = run("out2", "2");
    let md = String::from_utf8_lossy(&o1.stdout).into_owned();
    for m in ["| chsa |", "| bbf |", "| rpf |", "| uop |"] {
        assert!(md.contains(m), "stdout lacks {m}:\n{md}");
    }
    // 2 objects × 2 views × 4 methods.
    let t1 = std::fs::read_to_string(out1.join("trials.csv")).unwrap();
    assert_eq!(t1.lines().count(), 1 + 2 * 2 * 4);
    assert_eq!(
        t1,
        std::fs::read_to_string(out2.join("trials.csv")).unwrap()
    );
    assert_eq!(t1.lines().filter(|l| l.contains(",uop,")).count(), 4);
    // The tables name the checkpoint by its SHA-256.
    let hash = md
        .split_once("with SHA-256 ")
        .map(|(_, rest)| &rest[..64.min(rest.len())])
        .unwrap_or_default();
    assert!(
        hash.len() == 64 && hash.bytes().all(|b| b.is_ascii_hexdigit()),
        "no checkpoint SHA-256 in:\n{md}"
    );
}

/// What `trainer/model/check.json` records: the held-out set the shipped model is checked on,
/// the success rate it scored there when it was shipped, and the tolerance.
#[derive(serde::Deserialize)]
struct ShippedCheck {
    synth_count: usize,
    synth_seed: u64,
    kinds: Vec<String>,
    params_toml: String,
    duration_s: f64,
    trials: usize,
    success_rate_pct: f64,
    tolerance_pct: f64,
}

/// Per method in an evaluation's `trials.csv`: (successful placements, trials).
fn outcomes_by_method(out: &Path) -> std::collections::BTreeMap<String, (usize, usize)> {
    let trials = std::fs::read_to_string(out.join("trials.csv")).unwrap();
    let mut rows = csv::Reader::from_reader(trials.as_bytes());
    let header = rows.headers().unwrap().clone();
    let col = |name: &str| header.iter().position(|h| h == name).unwrap();
    let (method, success) = (col("method"), col("success"));
    let mut by = std::collections::BTreeMap::new();
    for r in rows.records() {
        let r = r.unwrap();
        let e: &mut (usize, usize) = by.entry(r[method].to_string()).or_default();
        e.0 += usize::from(&r[success] == "true");
        e.1 += 1;
    }
    by
}

/// The model shipped in the binary (no `--model`) places generated objects of kinds it never
/// saw in training as well as it did when it was shipped.
#[test]
fn shipped_model_scores_as_recorded() {
    let check_path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../trainer/model/check.json");
    let check: ShippedCheck =
        serde_json::from_str(&std::fs::read_to_string(&check_path).unwrap()).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let all = dir.path().join("all");
    ok(&uop(&[
        "synth",
        "--out",
        all.to_str().unwrap(),
        "--count",
        &check.synth_count.to_string(),
        "--seed",
        &check.synth_seed.to_string(),
    ]));
    // Only the held-out kinds, with a synth.json of their own so that eval knows their kinds.
    let meshes = dir.path().join("meshes");
    std::fs::create_dir_all(&meshes).unwrap();
    let mut manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(all.join("synth.json")).unwrap()).unwrap();
    let objects: Vec<serde_json::Value> = manifest["objects"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|o| check.kinds.iter().any(|k| o["kind"] == k.as_str()))
        .cloned()
        .collect();
    for o in &objects {
        let file = o["file"].as_str().unwrap();
        std::fs::copy(all.join(file), meshes.join(file)).unwrap();
    }
    manifest["count"] = objects.len().into();
    manifest["objects"] = objects.into();
    std::fs::write(meshes.join("synth.json"), manifest.to_string()).unwrap();
    let shard = label(&meshes, &check.params_toml, dir.path());
    let out = dir.path().join("eval");
    ok(&uop(&[
        "eval",
        "--data",
        shard.to_str().unwrap(),
        "--meshes",
        meshes.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--methods",
        "uop",
        "--views",
        "partial",
        "--duration",
        &check.duration_s.to_string(),
    ]));
    let outcomes = outcomes_by_method(&out);
    assert_eq!(outcomes.keys().collect::<Vec<_>>(), ["uop"]);
    let (won, trials) = outcomes["uop"];
    let rate = 100.0 * won as f64 / trials.max(1) as f64;
    eprintln!("shipped UOP-Net: {won} of {trials} partial-view placements succeeded ({rate:.1} %)");
    assert_eq!(trials, check.trials, "the held-out set changed");
    assert!(
        (rate - check.success_rate_pct).abs() <= check.tolerance_pct,
        "success rate {rate:.1} %, recorded {:.1} % ± {:.1}",
        check.success_rate_pct,
        check.tolerance_pct
    );
}

/// The recorded check of the Upright-Net and completion network shipped in the binary
/// (`trainer/model/table3-check.json`).
#[derive(serde::Deserialize)]
struct Table3Check {
    /// `uop synth --categories --train T --eval 1`: index T of every category, an object that
    /// neither model trained on (they trained on indices below 40) and outside the evaluation's.
    categories_train: usize,
    params_toml: String,
    duration_s: f64,
    /// Per method: trials and success rate over partial and whole clouds.
    methods: std::collections::BTreeMap<String, MethodCheck>,
    /// `uop complete --json`: the mean Chamfer distance of completed + observed views (mm).
    completed_and_observed_mean_mm: f64,
    /// Relative tolerance of the Chamfer figure.
    chamfer_tolerance: f64,
    tolerance_pct: f64,
}

#[derive(serde::Deserialize)]
struct MethodCheck {
    trials: usize,
    success_rate_pct: f64,
}

/// Upright-Net and CHSA on completed clouds, as shipped (no `--upright-model` or
/// `--completion-model`), place held-out objects of the category split as well as they did when
/// they were shipped, and the completion network's Chamfer distance is as recorded.
#[test]
fn shipped_table3_models_score_as_recorded() {
    let check_path =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../trainer/model/table3-check.json");
    let check: Table3Check =
        serde_json::from_str(&std::fs::read_to_string(&check_path).unwrap()).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let cats = dir.path().join("cats");
    ok(&uop(&[
        "synth",
        "--categories",
        "--train",
        &check.categories_train.to_string(),
        "--eval",
        "1",
        "--out",
        cats.to_str().unwrap(),
    ]));
    // Only the evaluation objects, in their category folders (which name the categories).
    let meshes = dir.path().join("meshes");
    let split: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(cats.join("split.json")).unwrap()).unwrap();
    for o in split["objects"].as_array().unwrap() {
        if o["split"] != "eval" {
            continue;
        }
        let file = o["file"].as_str().unwrap();
        let to = meshes.join(file);
        std::fs::create_dir_all(to.parent().unwrap()).unwrap();
        std::fs::copy(cats.join(file), to).unwrap();
    }
    let shard = label(&meshes, &check.params_toml, dir.path());
    let out = dir.path().join("eval");
    let methods: Vec<&str> = check.methods.keys().map(String::as_str).collect();
    ok(&uop(&[
        "eval",
        "--data",
        shard.to_str().unwrap(),
        "--meshes",
        meshes.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--methods",
        &methods.join(","),
        "--views",
        "both",
        "--duration",
        &check.duration_s.to_string(),
    ]));
    let outcomes = outcomes_by_method(&out);
    for (name, expected) in &check.methods {
        let (won, trials) = outcomes.get(name).copied().unwrap_or_default();
        let rate = 100.0 * won as f64 / trials.max(1) as f64;
        eprintln!("shipped {name}: {won} of {trials} placements ({rate:.1} %)");
        assert_eq!(trials, expected.trials, "{name}: the held-out set changed");
        assert!(
            (rate - expected.success_rate_pct).abs() <= check.tolerance_pct,
            "{name}: success rate {rate:.1} %, recorded {:.1} % ± {:.1}",
            expected.success_rate_pct,
            check.tolerance_pct
        );
    }
    let o = uop(&["complete", "--data", shard.to_str().unwrap(), "--json"]);
    ok(&o);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let mean = v["completed_and_observed"]["mean_mm"].as_f64().unwrap();
    let observed = v["observed_view"]["mean_mm"].as_f64().unwrap();
    eprintln!("shipped completion: Chamfer {mean:.2} mm with the views, {observed:.2} mm without");
    let recorded = check.completed_and_observed_mean_mm;
    assert!(
        (mean - recorded).abs() <= check.chamfer_tolerance * recorded,
        "Chamfer {mean:.2} mm, recorded {recorded:.2} mm ± {:.0} %",
        100.0 * check.chamfer_tolerance
    );
    assert!(
        mean < observed,
        "completion brings the views no closer: {mean} ≥ {observed}"
    );
}
