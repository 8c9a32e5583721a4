//! Truncated and bit-flipped shards: the reader returns the whole objects and a typed error,
//! verification names the shard, nothing panics.

mod common;

use common::*;
use uop_dataset::*;

/// End offset of each object's last chunk (chunk 0 holds the schemas; object k owns chunks
/// 2k+1 and 2k+2).
fn object_ends(bytes: &[u8]) -> Vec<u64> {
    let summary = mcap::Summary::read(bytes).unwrap().unwrap();
    let mut chunks: Vec<_> = summary
        .chunk_indexes
        .iter()
        .map(|c| c.chunk_start_offset + c.chunk_length)
        .collect();
    chunks.sort();
    chunks.iter().skip(2).step_by(2).copied().collect()
}

fn shard() -> (tempfile::TempDir, Vec<ObjectRecord>, Vec<u8>) {
    let dir = tempdir();
    let recs = records(4, 80, 2);
    let info = write_shard(dir.path(), 0, &recs);
    let bytes = std::fs::read(dir.path().join(&info.file)).unwrap();
    (dir, recs, bytes)
}

#[test]
fn a_cut_shard_gives_back_every_whole_object() {
    let (dir, recs, bytes) = shard();
    let ends = object_ends(&bytes);
    assert_eq!(ends.len(), recs.len());
    let path = dir.path().join("cut.mcap");

    let mut cuts: Vec<usize> = (0..bytes.len()).step_by(13).collect();
    for e in &ends {
        let e = *e as usize;
        cuts.extend([e - 1, e, e + 1]);
    }
    cuts.extend([1, 7, 8, 9, bytes.len() - 1]);
    for cut in cuts {
        std::fs::write(&path, &bytes[..cut]).unwrap();
        let expect = ends.iter().filter(|e| **e as usize <= cut).count();

        let reader = match ShardReader::open(&path) {
            Ok(r) => r,
            Err(DatasetError::NotMcap { .. }) => panic!("cut {cut}: a prefix of MCAP is MCAP"),
            Err(e) => panic!("cut {cut}: {e}"),
        };
        assert!(!reader.is_indexed(), "cut {cut}");
        let got = reader.read_objects();
        assert_eq!(got.items.len(), expect, "cut {cut}");
        assert_eq!(got.items[..], recs[..expect], "cut {cut}");
        match &got.error {
            Some(DatasetError::Truncated {
                path: p,
                complete_objects,
                file_bytes,
                valid_bytes,
                ..
            }) => {
                assert_eq!(p, &path);
                assert_eq!(*complete_objects, expect);
                assert_eq!(*file_bytes, cut as u64);
                assert!(*valid_bytes <= cut as u64);
            }
            other => panic!("cut {cut}: expected Truncated, got {other:?}"),
        }
        let msg = got.error.as_ref().unwrap().to_string();
        assert!(
            msg.contains("cut.mcap") && msg.contains("truncated"),
            "{msg}"
        );

        // Annotation-only reads see at least the whole objects' annotations.
        let ann = reader.read_annotations();
        assert!(ann.items.len() >= expect, "cut {cut}");
        assert!(ann.error.is_some(), "cut {cut}");

        let problems = verify_shard(&path);
        assert!(!problems.is_empty(), "cut {cut}: verify passed");
        assert!(problems.iter().all(|p| p.shard.contains("cut.mcap")));
    }
}

/// Every byte of the record framing (the file header, the first and last bytes of each chunk and
/// the message indexes after it, the start and end of the summary, the footer), and a sample of
/// the rest, where a flip meets the same CRC wherever it lands.
fn flip_offsets(bytes: &[u8]) -> Vec<usize> {
    let summary = mcap::Summary::read(bytes).unwrap().unwrap();
    let footer = mcap::read::footer(bytes).unwrap();
    let mut v: Vec<usize> = (0..200).collect();
    for c in &summary.chunk_indexes {
        let (s, e) = (
            c.chunk_start_offset as usize,
            (c.chunk_start_offset + c.chunk_length) as usize,
        );
        v.extend(s..(s + 80).min(e));
        v.extend(e.saturating_sub(16)..(e + 64).min(bytes.len()));
    }
    let summary_start = footer.summary_start as usize;
    v.extend(summary_start.saturating_sub(64)..summary_start + 256);
    v.extend(bytes.len() - 256..bytes.len());
    v.extend((0..bytes.len()).step_by(97));
    v.sort();
    v.dedup();
    v
}

#[test]
fn every_flipped_bit_is_found_and_nothing_panics() {
    let (dir, recs, bytes) = shard();
    let path = dir.path().join("flip.mcap");
    let mut undetected = Vec::new();
    for offset in flip_offsets(&bytes) {
        let mut b = bytes.clone();
        b[offset] ^= 1 << (offset % 8);
        std::fs::write(&path, &b).unwrap();

        match ShardReader::open(&path) {
            Ok(reader) => {
                let got = reader.read_objects();
                // CRCs guard every chunk: whatever comes back is exactly what was written.
                for o in &got.items {
                    let original = recs.iter().find(|r| r.object_id() == o.object_id());
                    assert_eq!(Some(o), original, "flip at {offset}");
                }
                if got.items.len() < recs.len() {
                    assert!(
                        got.error.is_some(),
                        "flip at {offset}: objects lost silently"
                    );
                }
                let _ = reader.read_annotations();
                let _ = reader.read_views();
                let _ = reader.get(recs[2].object_id());
            }
            Err(e) => assert!(e.to_string().contains("flip.mcap"), "{e}"),
        }
        let problems = verify_shard(&path);
        if problems.is_empty() {
            undetected.push(offset);
        }
        assert!(problems.iter().all(|p| p.shard.contains("flip.mcap")));
    }
    assert!(
        undetected.is_empty(),
        "flips not detected at {undetected:?}"
    );
}

#[test]
fn a_damaged_chunk_costs_only_its_object() {
    let (dir, recs, bytes) = shard();
    let ends = object_ends(&bytes);
    // A byte in the middle of object 1's cloud chunk (just before its end, inside the data).
    let target = ends[1] as usize - 40;
    let mut b = bytes.clone();
    b[target] ^= 0xff;
    let path = copy_to(dir.path(), "bad.mcap", &b);
    let reader = ShardReader::open(&path).unwrap();
    let got = reader.read_objects();
    let ids: Vec<&str> = got.items.iter().map(|o| o.object_id()).collect();
    assert_eq!(
        ids,
        [
            recs[0].object_id(),
            recs[2].object_id(),
            recs[3].object_id()
        ]
    );
    match got.error {
        Some(DatasetError::Corrupt {
            complete_objects,
            reason,
            ..
        }) => {
            assert_eq!(complete_objects, 3);
            assert!(
                reason.contains("CRC") || reason.contains("zstd"),
                "{reason}"
            );
        }
        other => panic!("{other:?}"),
    }
    // Its annotation chunk is intact, so annotation reads still see all four.
    assert_eq!(reader.read_annotations().items.len(), 4);
    assert!(matches!(
        reader.get(recs[1].object_id()),
        Err(DatasetError::Corrupt { .. })
    ));
    assert_eq!(&reader.get(recs[3].object_id()).unwrap(), &recs[3]);
}

#[test]
fn not_mcap_and_empty_files() {
    let dir = tempdir();
    let p = copy_to(dir.path(), "text.mcap", b"hello world, not a shard");
    assert!(matches!(
        ShardReader::open(&p),
        Err(DatasetError::NotMcap { .. })
    ));
    assert!(!verify_shard(&p).is_empty());

    let p = copy_to(dir.path(), "empty.mcap", b"");
    let r = ShardReader::open(&p).unwrap();
    let got = r.read_objects();
    assert!(got.items.is_empty());
    assert!(matches!(got.error, Some(DatasetError::Truncated { .. })));
}
