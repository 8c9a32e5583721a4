//! Manifests, verification and splits over a directory of shards.

mod common;

use common::*;
use std::collections::BTreeSet;
use uop_dataset::*;

fn dataset() -> (tempfile::TempDir, Vec<ShardSummary>, Vec<ObjectRecord>) {
    let dir = tempdir();
    let all = records(9, 40, 1);
    let infos: Vec<ShardSummary> = all
        .chunks(3)
        .enumerate()
        .map(|(k, recs)| write_shard(dir.path(), k as u64, recs))
        .collect();
    (dir, infos, all)
}

#[test]
fn scanned_manifest_matches_the_writers_and_round_trips() {
    let (dir, infos, all) = dataset();
    let from_writers = Manifest::from_shards(infos.clone());
    let scanned = Manifest::scan(dir.path()).unwrap();
    assert_eq!(scanned, from_writers);
    assert_eq!(scanned.format, MANIFEST_FORMAT);
    assert_eq!(scanned.total_shards, 3);
    assert_eq!(scanned.total_objects, 9);
    assert_eq!(
        scanned.total_views,
        all.iter().map(|r| r.views.len() as u64).sum::<u64>()
    );
    assert_eq!(
        scanned.params_sha256.as_deref(),
        Some("7".repeat(64).as_str())
    );
    assert_eq!(scanned.generator_version.as_deref(), Some("uop-farm 0.1.0"));
    assert_eq!(scanned.shards[1].file, "shard-00001.mcap");
    assert_eq!(scanned.shards[1].object_ids.len(), 3);
    assert_eq!(
        scanned.object_locations()[all[4].object_id()],
        "shard-00001.mcap"
    );

    let path = scanned.write(dir.path()).unwrap();
    assert_eq!(path, dir.path().join(MANIFEST_FILE));
    let text = std::fs::read_to_string(&path).unwrap();
    assert_eq!(text, scanned.to_json(), "written atomically, whole");
    assert_eq!(Manifest::load(dir.path()).unwrap(), scanned);
    assert_eq!(Manifest::load(&path).unwrap(), scanned);
    // Deterministic: scanning again writes the same bytes.
    assert_eq!(Manifest::scan(dir.path()).unwrap().to_json(), text);
    // The text written entry by entry is the one the manifest's own JSON always was, so
    // manifests of earlier versions and the coordinator's (written as it reads its store) agree.
    assert_eq!(text, serde_json::to_string_pretty(&scanned).unwrap() + "\n");

    assert_eq!(verify_dir(dir.path()).unwrap(), Vec::<Problem>::new());
    assert_eq!(verify(dir.path()).unwrap(), Vec::<Problem>::new());

    let leftovers: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains(".tmp-"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
}

#[test]
fn verify_names_what_disagrees_with_the_manifest() {
    let (dir, _infos, all) = dataset();
    Manifest::scan(dir.path())
        .unwrap()
        .write(dir.path())
        .unwrap();

    // A shard cut short.
    let p1 = dir.path().join("shard-00001.mcap");
    let bytes = std::fs::read(&p1).unwrap();
    std::fs::write(&p1, &bytes[..bytes.len() / 2]).unwrap();
    // A shard listed but gone.
    std::fs::remove_file(dir.path().join("shard-00002.mcap")).unwrap();
    // A shard present but not listed, holding an object id another shard has.
    write_shard(dir.path(), 7, &all[0..1]);

    let problems = verify_dir(dir.path()).unwrap();
    let text: Vec<String> = problems.iter().map(|p| p.to_string()).collect();
    let has = |shard: &str, needle: &str| {
        problems
            .iter()
            .any(|p| p.shard == shard && p.to_string().contains(needle))
    };
    assert!(has("shard-00001.mcap", "truncated"), "{text:#?}");
    assert!(has("shard-00001.mcap", "sha256"), "{text:#?}");
    assert!(has("shard-00001.mcap", "manifest says"), "{text:#?}");
    assert!(has("shard-00002.mcap", "missing"), "{text:#?}");
    assert!(has("shard-00007.mcap", "not listed"), "{text:#?}");
    assert!(
        has("shard-00007.mcap", "also in shard-00000.mcap"),
        "{text:#?}"
    );
    assert!(
        !problems.iter().any(|p| p.shard == "shard-00000.mcap"),
        "{text:#?}"
    );

    // The scan refuses to list a damaged shard, naming it.
    let e = Manifest::scan(dir.path()).unwrap_err().to_string();
    assert!(e.contains("shard-00001.mcap"), "{e}");
}

#[test]
fn bad_labels_are_named_by_shard_and_object() {
    let dir = tempdir();
    let mut r = record(0, 50, 1);
    r.annotation.planes[2].normal = vec![0.0, 0.1, 1.0];
    r.surface.plane_mask[3] |= 1 << 40;
    r.surface.stable[5] = !r.surface.stable[5];
    r.views[0].points[4] = f32::NAN;
    let mut w = ShardWriter::create(dir.path(), "bad.mcap", meta(0)).unwrap();
    w.set_validate(false);
    w.write(&r).unwrap();
    w.write(&record(1, 50, 1)).unwrap();
    let info = w.finish().unwrap();
    let problems = verify_shard(&dir.path().join(&info.file));
    let text: Vec<String> = problems.iter().map(|p| p.to_string()).collect();
    for needle in [
        "plane 2 normal has length",
        "bits beyond 6 planes",
        "point 5 has stable=",
        "view 0: point 1 is not finite",
    ] {
        assert!(
            problems
                .iter()
                .any(|p| p.object_id.as_deref() == Some(r.object_id())
                    && p.what.contains(needle)
                    && p.shard.ends_with("bad.mcap")),
            "{needle} not in {text:#?}"
        );
    }
    assert!(!problems
        .iter()
        .any(|p| p.object_id.as_deref() == Some(record(1, 50, 1).object_id())));
}

#[test]
fn splits_are_deterministic_and_order_independent() {
    let ids: Vec<String> = (0..2000)
        .map(|i| format!("{:016x}", i * 7919 + 13))
        .collect();
    let pairs: Vec<(&str, &str)> = ids
        .iter()
        .enumerate()
        .map(|(i, id)| {
            (
                id.as_str(),
                if i.is_multiple_of(10) {
                    "random_urdfs"
                } else {
                    "synth"
                },
            )
        })
        .collect();
    let cfg = SplitConfig::default();
    assert_eq!(cfg.train_ratio, 0.8);
    let a = split(pairs.iter().copied(), &cfg).unwrap();
    let b = split(pairs.iter().rev().copied(), &cfg).unwrap();
    assert_eq!(a, b);
    assert_eq!(a.train.len() + a.validation.len(), 2000);
    assert!(a.test.is_empty());
    let frac = a.train.len() as f64 / 2000.0;
    assert!((frac - 0.8).abs() < 0.03, "{frac}");
    assert!(a.train.windows(2).all(|w| w[0] < w[1]), "sorted");

    // Growing the dataset moves nobody.
    let more = split(pairs[..1000].iter().copied(), &cfg).unwrap();
    let train: BTreeSet<&String> = a.train.iter().collect();
    assert!(more.train.iter().all(|id| train.contains(id)));

    let other_seed = split(
        pairs.iter().copied(),
        &SplitConfig {
            seed: 1,
            ..cfg.clone()
        },
    )
    .unwrap();
    assert_ne!(other_seed.train, a.train);

    let held = split(
        pairs.iter().copied(),
        &SplitConfig {
            holdout_sources: vec!["random_urdfs".into()],
            ..cfg.clone()
        },
    )
    .unwrap();
    assert_eq!(held.test.len(), 200);
    let test: BTreeSet<&String> = held.test.iter().collect();
    for (i, id) in ids.iter().enumerate() {
        assert_eq!(test.contains(id), i.is_multiple_of(10));
    }
    assert!(held
        .train
        .iter()
        .chain(&held.validation)
        .all(|id| !test.contains(id)));
    // Held-out objects leave; the others keep their side.
    assert!(held.train.iter().all(|id| train.contains(id)));

    let half = split(
        pairs.iter().copied(),
        &SplitConfig {
            train_ratio: 0.5,
            ..cfg.clone()
        },
    )
    .unwrap();
    assert!(
        half.train.iter().all(|id| train.contains(id)),
        "a smaller ratio only moves ids out"
    );
    assert!(split(
        pairs.iter().copied(),
        &SplitConfig {
            train_ratio: 1.5,
            ..cfg
        }
    )
    .is_err());

    let dir = tempdir();
    let files = held.write(dir.path()).unwrap();
    assert_eq!(files.len(), 4);
    assert_eq!(Split::load(dir.path()).unwrap(), held);
    let test_txt = std::fs::read_to_string(dir.path().join("test.txt")).unwrap();
    assert_eq!(test_txt.lines().collect::<Vec<_>>(), held.test);

    let f = split_fraction("abc", 0);
    assert!((0.0..1.0).contains(&f));
    assert_eq!(f, split_fraction("abc", 0));
}

#[test]
fn directories_are_read_in_parallel() {
    let (dir, _infos, all) = dataset();
    std::fs::write(dir.path().join("shard-00009.mcap.tmp-123"), b"partial").unwrap();
    let shards = read_annotations_dir(dir.path()).unwrap();
    assert_eq!(shards.len(), 3);
    let ids: Vec<&str> = shards
        .iter()
        .flat_map(|s| {
            assert!(s.error.is_none());
            s.items.iter().map(|a| a.object_id.as_str())
        })
        .collect();
    assert_eq!(ids, all.iter().map(|r| r.object_id()).collect::<Vec<_>>());

    let paths = shard_paths(dir.path()).unwrap();
    let counts = par_shards(&paths, |r| r.read_objects().items.len());
    assert_eq!(
        counts
            .iter()
            .map(|(_, n)| *n.as_ref().unwrap())
            .collect::<Vec<_>>(),
        [3, 3, 3]
    );
}

#[test]
fn ply_export_carries_the_labels() {
    let dir = tempdir();
    let r = record(2, 30, 2);
    let files = ply::export_object(&r, &dir.path().join("out")).unwrap();
    assert_eq!(files.len(), 1 + r.views.len() + 1);
    let text = std::fs::read_to_string(&files[0]).unwrap();
    let (header, body) = text.split_once("end_header\n").unwrap();
    assert!(header.starts_with("ply\nformat ascii 1.0\n"));
    assert!(header.contains("element vertex 30\n"));
    assert!(header.contains("property int instance\n"));
    let first: Vec<&str> = body.lines().next().unwrap().split(' ').collect();
    assert_eq!(first.len(), 6 + 3 + 4);
    assert_eq!(first[0].parse::<f32>().unwrap(), r.surface.points[0]);
    assert_eq!(first[9].parse::<i32>().unwrap(), r.surface.instance[0]);
    assert_eq!(body.lines().count(), 30);
    let json = std::fs::read_to_string(files.last().unwrap()).unwrap();
    assert!(json.contains(&r.annotation.object_id));
}

#[test]
fn shards_and_manifests_sum_the_label_audit() {
    // The labeler counts each object's audit where it makes the labels; the writer, the
    // manifest and its scan only add the counts.
    let dir = tempdir();
    let mut recs = records(3, 40, 1);
    let one = LabelAudit {
        planes: 6,
        disagreements: 3,
        rocked_past_allowance: 1,
        slid: 1,
        never_settled: 0,
        held_but_tips: 1,
        no_candidate: 1,
    };
    recs[0].audit = Some(one);
    recs[1].audit = Some(LabelAudit {
        planes: 4,
        never_settled: 2,
        disagreements: 2,
        ..Default::default()
    });
    // A record without an audit (one not made by the labeler) adds nothing.
    recs[2].audit = None;
    let mut w = ShardWriter::create(dir.path(), &shard_file_name(0), meta(0)).unwrap();
    for r in &recs {
        w.write(r).unwrap();
    }
    let info = w.finish().unwrap();
    let expect = LabelAudit {
        planes: 10,
        disagreements: 5,
        rocked_past_allowance: 1,
        slid: 1,
        never_settled: 2,
        held_but_tips: 1,
        no_candidate: 1,
    };
    assert_eq!(info.audit, Some(expect));
    let m = Manifest::scan(dir.path()).unwrap();
    assert_eq!(m.shards[0].audit, Some(expect));
    assert_eq!(m.total_audit, Some(expect));
    assert_eq!(m, Manifest::from_shards(vec![info]));
    assert!(m.to_json().contains("\"held_but_tips\": 1"));
    assert_eq!(
        m.to_json(),
        serde_json::to_string_pretty(&m).unwrap() + "\n"
    );
    // The records read back carry no per-object audit: the shard's metadata holds the sum.
    let reader = ShardReader::open(dir.path().join(shard_file_name(0))).unwrap();
    assert!(reader.objects().all(|r| r.unwrap().audit.is_none()));
    // Shards whose records carry no audit have none, and the manifest omits it.
    let other = tempdir();
    write_shard(other.path(), 0, &records(1, 40, 1));
    let m = Manifest::scan(other.path()).unwrap();
    assert_eq!(m.total_audit, None);
    assert!(!m.to_json().contains("audit"));
}
