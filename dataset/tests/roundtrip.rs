//! Shards written and read back: every field survives, the same records give the same bytes,
//! the metadata and statistics describe the shard, and bad records are refused.

mod common;

use common::*;
use prost::Message;
use std::collections::BTreeMap;
use uop_dataset::uop_proto::foxglove::{PointCloud, SceneUpdate};
use uop_dataset::*;

#[test]
fn every_field_of_every_record_survives_a_round_trip() {
    let dir = tempdir();
    let recs = records(5, 300, 3);
    let info = write_shard(dir.path(), 0, &recs);
    assert_eq!(info.objects, 5);
    assert_eq!(
        info.views,
        recs.iter().map(|r| r.views.len() as u64).sum::<u64>()
    );
    assert_eq!(
        info.object_ids,
        recs.iter()
            .map(|r| r.object_id().to_string())
            .collect::<Vec<_>>()
    );
    assert_eq!(info.file, "shard-00000.mcap");
    assert!(recs.iter().any(|r| r.views.is_empty()));

    let reader = ShardReader::open(dir.path().join(&info.file)).unwrap();
    assert!(reader.is_indexed());
    let got = reader.read_objects().into_result().unwrap();
    assert_eq!(got, recs);
    for (g, r) in got.iter().zip(&recs) {
        // Byte for byte: re-encoding the decoded records gives the bytes that were written.
        assert_eq!(g.annotation.encode_to_vec(), r.annotation.encode_to_vec());
        assert_eq!(g.surface.encode_to_vec(), r.surface.encode_to_vec());
        for (gv, rv) in g.views.iter().zip(&r.views) {
            assert_eq!(gv.encode_to_vec(), rv.encode_to_vec());
        }
    }

    let annotations = reader.read_annotations().into_result().unwrap();
    assert_eq!(
        annotations,
        recs.iter()
            .map(|r| r.annotation.clone())
            .collect::<Vec<_>>()
    );
    let views = reader.read_views().into_result().unwrap();
    assert_eq!(
        views,
        recs.iter()
            .flat_map(|r| r.views.clone())
            .collect::<Vec<_>>()
    );
    let surfaces = reader.read_surfaces().into_result().unwrap();
    assert_eq!(surfaces.len(), 5);

    for r in &recs {
        assert_eq!(&reader.get(r.object_id()).unwrap(), r);
    }
    match reader.get("nope") {
        Err(DatasetError::NotFound { object_id, .. }) => assert_eq!(object_id, "nope"),
        other => panic!("{other:?}"),
    }
}

#[test]
fn shard_metadata_and_statistics_describe_the_shard() {
    let dir = tempdir();
    let recs = records(4, 100, 2);
    let info = write_shard(dir.path(), 17, &recs);
    let reader = ShardReader::open(dir.path().join(&info.file)).unwrap();
    let m = reader.metadata().unwrap();
    assert_eq!(m.format, SHARD_FORMAT);
    assert_eq!(m.shard_index, 17);
    assert_eq!(m.generator_version, "uop-farm 0.1.0");
    assert_eq!(m.params_sha256, "7".repeat(64));
    assert_eq!(m.params_json, r#"{"density":500.0,"seed":0}"#);
    assert_eq!(m.objects, 4);
    assert_eq!(m.views, info.views);
    assert_eq!(m.object_ids, info.object_ids);
    assert_eq!(m.planes, 24);
    assert_eq!(
        m.stable_planes,
        recs.iter()
            .map(|r| r.annotation.planes.iter().filter(|p| p.stable).count() as u64)
            .sum::<u64>()
    );
    assert_eq!(m.surface_points, 400);
    assert_eq!(m.sources.get("synth"), Some(&3));
    assert_eq!(m.sources.get("random_urdfs"), Some(&1));

    let counts = reader.message_counts().unwrap();
    assert_eq!(counts[&Topic::Annotation], 4);
    assert_eq!(counts[&Topic::Surface], 4);
    assert_eq!(counts[&Topic::FoxgloveSurface], 4);
    assert_eq!(counts[&Topic::FoxglovePlanes], 4);
    assert_eq!(counts[&Topic::View], info.views);
    // One chunk of schemas, then two per object.
    assert_eq!(reader.chunk_count(), Some(1 + 2 * 4));
    assert!(verify_shard(&dir.path().join(&info.file)).is_empty());
}

#[test]
fn the_same_records_give_the_same_bytes() {
    let a = tempdir();
    let b = tempdir();
    let recs = records(3, 200, 2);
    let ia = write_shard(a.path(), 3, &recs);
    let ib = write_shard(b.path(), 3, &recs);
    assert_eq!(
        std::fs::read(a.path().join(&ia.file)).unwrap(),
        std::fs::read(b.path().join(&ib.file)).unwrap()
    );
    assert_eq!(ia.sha256, ib.sha256);
    assert_eq!(
        ia.bytes,
        std::fs::metadata(a.path().join(&ia.file)).unwrap().len()
    );
}

#[test]
fn no_temporary_file_is_left_behind() {
    let dir = tempdir();
    write_shard(dir.path(), 0, &records(2, 50, 1));
    {
        let mut w = ShardWriter::create(dir.path(), "shard-00001.mcap", meta(1)).unwrap();
        w.write(&record(9, 50, 1)).unwrap();
        // Dropped unfinished: must leave nothing.
    }
    let names: Vec<String> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(names, ["shard-00000.mcap"]);
}

#[test]
fn inconsistent_records_are_refused() {
    let dir = tempdir();
    let mut w = ShardWriter::create(dir.path(), "x.mcap", meta(0)).unwrap();
    let good = record(1, 60, 2);

    let mut r = good.clone();
    r.surface.object_id = "other".into();
    assert!(matches!(
        w.write(&r),
        Err(DatasetError::InvalidRecord { .. })
    ));

    let mut r = good.clone();
    r.annotation.num_views = 5;
    assert!(matches!(
        w.write(&r),
        Err(DatasetError::InvalidRecord { .. })
    ));

    let mut r = good.clone();
    r.annotation.planes[0].normal = vec![0.0, 0.0, -0.9];
    let e = w.write(&r).unwrap_err().to_string();
    assert!(e.contains("plane 0 normal has length"), "{e}");

    let mut r = good.clone();
    r.surface.instance[0] = 9;
    let e = w.write(&r).unwrap_err().to_string();
    assert!(e.contains("instance 9"), "{e}");

    w.write(&good).unwrap();
    assert!(w.write(&good).is_err(), "duplicate ids are refused");
    assert_eq!(w.finish().unwrap().objects, 1);
}

#[test]
fn foxglove_topics_show_the_surface_and_planes() {
    let dir = tempdir();
    let recs = records(2, 120, 1);
    let info = write_shard(dir.path(), 0, &recs);
    let bytes = std::fs::read(dir.path().join(&info.file)).unwrap();

    // An independent reader: the mcap crate's own message stream.
    let mut by_topic: BTreeMap<String, Vec<(u64, Vec<u8>)>> = BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let schema = m.channel.schema.as_ref().unwrap();
        assert_eq!(schema.encoding, "protobuf");
        assert_eq!(m.channel.message_encoding, "protobuf");
        assert_eq!(
            schema.name,
            Topic::from_name(&m.channel.topic).unwrap().schema_name()
        );
        by_topic
            .entry(m.channel.topic.clone())
            .or_default()
            .push((m.log_time, m.data.into_owned()));
    }
    assert_eq!(by_topic[TOPIC_ANNOTATION].len(), 2);
    assert_eq!(by_topic[TOPIC_ANNOTATION][1].0, OBJECT_TIME_NS);

    let pc = PointCloud::decode(by_topic[TOPIC_FOXGLOVE_SURFACE][0].1.as_slice()).unwrap();
    assert_eq!(pc.frame_id, FRAME_ID);
    assert_eq!(pc.point_stride, 20);
    assert_eq!(pc.data.len(), 20 * 120);
    let names: Vec<&str> = pc.fields.iter().map(|f| f.name.as_str()).collect();
    assert_eq!(names, ["x", "y", "z", "instance", "stable"]);
    let x0 = f32::from_le_bytes(pc.data[0..4].try_into().unwrap());
    assert_eq!(x0, recs[0].surface.points[0]);
    let inst = i32::from_le_bytes(pc.data[12..16].try_into().unwrap());
    assert_eq!(inst, recs[0].surface.instance[0]);
    assert_eq!(pc.timestamp.unwrap().nanos, 3);

    let su = SceneUpdate::decode(by_topic[TOPIC_FOXGLOVE_PLANES][1].1.as_slice()).unwrap();
    let e = &su.entities[0];
    assert_eq!(e.id, recs[1].object_id());
    assert_eq!(e.frame_id, FRAME_ID);
    assert_eq!(e.arrows.len(), 6);
    for (a, p) in e.arrows.iter().zip(&recs[1].annotation.planes) {
        let green = a.color.as_ref().unwrap().g > 0.5;
        assert_eq!(green, p.stable);
    }
    assert_eq!(su.deletions.len(), 1);
}
