//! Tables and plots from hand-made trials.

use uop_eval::protocol::MethodProtocol;
use uop_eval::report::{cell, tables, write_all};
use uop_eval::{EvalRun, PlacementSettings, Protocol, TrialOutcome, TrialRecord, ViewKind};
use uop_labeler::Params;

fn outcome(rot: f64, trans: f64) -> Option<TrialOutcome> {
    Some(TrialOutcome {
        rotation_deg: rot,
        translation_cm: trans,
        success: rot < 10.0,
        steps: 100,
        settled: true,
        curve: (0..51).map(|i| (rot * i as f64 / 50.0) as f32).collect(),
    })
}

fn trial(
    obj: &str,
    source: &str,
    seen: bool,
    view: ViewKind,
    method: &str,
    o: Option<TrialOutcome>,
) -> TrialRecord {
    TrialRecord {
        object_id: obj.into(),
        source: source.into(),
        category: if seen { "box" } else { "mug" }.into(),
        seen,
        view,
        view_index: 0,
        method: method.into(),
        failure: o.is_none().then(|| "no plane found".into()),
        outcome: o,
    }
}

/// 5 s placements on a 10° table, every method with its own settings line.
fn protocol(methods: &[&str]) -> Protocol {
    let settings = PlacementSettings::from_params(&Params::default(), 5.0, 10.0);
    let mut p = Protocol::new(
        &settings,
        methods
            .iter()
            .map(|m| MethodProtocol {
                name: m.to_string(),
                settings: format!("settings of {m}"),
            })
            .collect(),
    );
    p.count_physics(settings.physics);
    p.count_physics(settings.physics);
    p
}

fn run() -> EvalRun {
    let methods = ["chsa", "bbf", "rpf", "uop"];
    let mut trials = Vec::new();
    for (mi, m) in methods.iter().enumerate() {
        let k = mi as f64;
        for view in [ViewKind::Partial, ViewKind::Whole] {
            trials.push(trial("a", "synth", true, view, m, outcome(2.0 + k, 1.0)));
            trials.push(trial("a", "synth", true, view, m, outcome(4.0 + k, 3.0)));
            trials.push(trial("b", "ycb", false, view, m, outcome(20.0 + k, 5.0)));
            trials.push(trial("b", "ycb", false, view, m, None));
        }
    }
    EvalRun {
        methods: methods.iter().map(|s| s.to_string()).collect(),
        views: vec![ViewKind::Partial, ViewKind::Whole],
        protocol: protocol(&methods),
        trials,
        objects: 2,
        sim_steps: 0,
        busy: Default::default(),
    }
}

#[test]
fn cells_average_per_object_then_over_objects() {
    let r = run();
    let c = cell(
        r.trials
            .iter()
            .filter(|t| t.method == "chsa" && t.view == ViewKind::Partial),
    );
    assert_eq!((c.objects, c.trials, c.no_plane), (2, 4, 1));
    // Object a: (2 + 4) / 2 = 3°, (1 + 3) / 2 = 2 cm, 2 of 2 succeed. Object b: only its placed
    // trial counts for OS (20°, 5 cm); its no-plane trial fails: 0 of 2.
    assert!((c.rotation_deg.unwrap() - 11.5).abs() < 1e-12);
    assert!((c.translation_cm.unwrap() - 3.5).abs() < 1e-12);
    assert!((c.success_pct.unwrap() - 50.0).abs() < 1e-12);
    let empty = cell(std::iter::empty());
    assert_eq!(empty.rotation_deg, None);
    assert_eq!(empty.success_pct, None);
}

#[test]
fn tables_and_plots_hold_every_method_and_split() {
    let r = run();
    let ts = tables(&r);
    assert_eq!(ts.len(), 3);
    assert_eq!(ts[0].groups, ["synth", "ycb", "total"]);
    assert_eq!(ts[1].groups, ["partial", "whole"]);
    assert_eq!(
        ts[2].groups,
        [
            "partial seen",
            "partial unseen",
            "whole seen",
            "whole unseen"
        ]
    );
    // Partial, seen (object a) for bbf: 3° + 1.
    let bbf = &ts[2].rows[1];
    assert_eq!(bbf.0, "bbf");
    assert!((bbf.1[0].rotation_deg.unwrap() - 4.0).abs() < 1e-12);
    assert!((bbf.1[1].success_pct.unwrap() - 0.0).abs() < 1e-12);

    let dir = tempfile::tempdir().unwrap();
    let written = write_all(&r, dir.path()).unwrap();
    for name in [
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
        assert!(
            written.contains(&dir.path().join(name)),
            "{name} not written"
        );
    }
    let md = std::fs::read_to_string(dir.path().join("tables.md")).unwrap();
    for needle in [
        "Table I",
        "Table II",
        "Table III",
        "synth",
        "ycb",
        "total",
        "partial",
        "whole",
        "seen",
        "unseen",
    ] {
        assert!(md.contains(needle), "tables.md lacks {needle}");
    }
    for m in &r.methods {
        assert!(md.contains(&format!("| {m} |")), "tables.md lacks {m}");
        assert!(
            md.contains(&format!("Method {m}: settings of {m}.")),
            "tables.md lacks the settings of {m}"
        );
    }
    // The protocol: duration, tilt, early stop, and one physics line for the two objects.
    for needle in [
        "## Protocol",
        "5 s simulated",
        "table tilt 10°",
        "early stop: after 1 s at rest",
        "Physics (2 objects",
        "physics world of its own",
    ] {
        assert!(md.contains(needle), "tables.md lacks {needle}:\n{md}");
    }
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("protocol.json")).unwrap())
            .unwrap();
    assert_eq!(json["duration_s"], 5.0);
    assert_eq!(json["tilt_deg"], 10.0);
    assert_eq!(json["rest_hold_s"], 1.0);
    assert_eq!(json["physics"].as_array().unwrap().len(), 1);
    assert_eq!(json["methods"][3]["settings"], "settings of uop");
    for (file, groups) in [
        ("table_i.csv", vec!["synth", "ycb", "total"]),
        ("table_ii.csv", vec!["partial", "whole"]),
        (
            "table_iii.csv",
            vec![
                "partial seen",
                "partial unseen",
                "whole seen",
                "whole unseen",
            ],
        ),
    ] {
        let mut rd = csv::Reader::from_path(dir.path().join(file)).unwrap();
        let rows: Vec<csv::StringRecord> = rd.records().map(|r| r.unwrap()).collect();
        assert_eq!(rows.len(), groups.len() * r.methods.len(), "{file}");
        for g in &groups {
            for m in &r.methods {
                let row = rows
                    .iter()
                    .find(|row| &row[2] == *g && &row[3] == m)
                    .unwrap_or_else(|| panic!("{file}: {g}/{m}"));
                // Each row states the protocol it was measured under.
                assert_eq!(&row[10], "5");
                assert_eq!(&row[11], "10");
                assert_eq!(&row[12], "1");
                assert_eq!(&row[13], format!("settings of {m}"));
            }
        }
    }
    let trials = csv::Reader::from_path(dir.path().join("trials.csv"))
        .unwrap()
        .records()
        .count();
    assert_eq!(trials, r.trials.len());
    for name in ["success_rate", "stability"] {
        let png = std::fs::read(dir.path().join(format!("{name}.png"))).unwrap();
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
        // IHDR width and height.
        assert_eq!(u32::from_be_bytes(png[16..20].try_into().unwrap()), 960);
        assert_eq!(u32::from_be_bytes(png[20..24].try_into().unwrap()), 600);
        let svg = std::fs::read_to_string(dir.path().join(format!("{name}.svg"))).unwrap();
        assert!(svg.starts_with("<svg"));
        for m in &r.methods {
            assert!(svg.contains(m.as_str()), "{name}.svg lacks {m}");
        }
        for v in ["partial", "whole"] {
            assert!(svg.contains(v), "{name}.svg lacks {v}");
        }
    }
}
