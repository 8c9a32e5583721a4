//! Verification of shards and dataset directories: every byte accounted for by a CRC or the
//! manifest checksum, every message decoded, every label range-checked.

use crate::manifest::Manifest;
use crate::reader::{shard_paths, ShardReader};
use crate::record::check_record;
use crate::writer::sha256_file;
use crate::{Result, Topic, MANIFEST_FILE};
use prost::Message;
use rayon::prelude::*;
use serde::Serialize;
use std::collections::{BTreeMap, HashMap, HashSet};
use std::fmt;
use std::path::Path;
use uop_proto::foxglove::{PointCloud, SceneUpdate};

/// One thing wrong, named by shard (and object, when it concerns one).
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Problem {
    /// File name of the shard.
    pub shard: String,
    /// The object concerned, if the problem is one object's.
    pub object_id: Option<String>,
    /// What is wrong.
    pub what: String,
}

impl fmt::Display for Problem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match &self.object_id {
            Some(id) => write!(f, "{}: object {id}: {}", self.shard, self.what),
            None => write!(f, "{}: {}", self.shard, self.what),
        }
    }
}

/// SHA-256 (hex) and length of a file.
type Checksum = Option<(String, u64)>;

/// What a shard turned out to hold, for comparison with its manifest entry.
struct Facts {
    objects: u64,
    views: u64,
    object_ids: Vec<String>,
}

/// Verifies a shard file, or a dataset directory (its manifest and every shard).
pub fn verify(path: &Path) -> Result<Vec<Problem>> {
    if path.is_dir() {
        verify_dir(path)
    } else {
        Ok(verify_shard(path))
    }
}

/// Verifies one shard on its own: structure, CRCs, decoding, labels, its metadata record.
pub fn verify_shard(path: &Path) -> Vec<Problem> {
    let name = path.display().to_string();
    verify_shard_named(path, &name).0
}

fn verify_shard_named(path: &Path, name: &str) -> (Vec<Problem>, Facts) {
    let mut problems = Vec::new();
    let mut facts = Facts {
        objects: 0,
        views: 0,
        object_ids: Vec::new(),
    };
    let mut add = |object_id: Option<&str>, what: String| {
        problems.push(Problem {
            shard: name.to_string(),
            object_id: object_id.map(str::to_string),
            what,
        })
    };
    let indexed = match ShardReader::open(path) {
        Ok(r) => r,
        Err(e) => {
            add(None, e.to_string());
            return (problems, facts);
        }
    };
    // The linear walk checks what indexed reads skip: the data-section CRC, message indexes,
    // records the summary does not point at.
    let linear = match ShardReader::open_linear(path) {
        Ok(r) => r,
        Err(e) => {
            add(None, e.to_string());
            return (problems, facts);
        }
    };

    let mut cursor = linear.cursor(&Topic::ALL, None);
    let mut asm = crate::reader::Assembler::default();
    let mut complete = Vec::new();
    let mut counts: HashMap<Topic, u64> = HashMap::new();
    let mut fox_problems: Vec<String> = Vec::new();
    while cursor.step(&mut |topic, _, data, offset, damage| {
        *counts.entry(topic).or_insert(0) += 1;
        match topic {
            Topic::FoxgloveSurface => match PointCloud::decode(data) {
                Ok(pc) => {
                    let stride = pc.point_stride as usize;
                    if stride == 0 || !pc.data.len().is_multiple_of(stride) {
                        fox_problems.push(format!(
                            "foxglove point cloud at byte {offset}: {} data bytes with stride {stride}",
                            pc.data.len()
                        ));
                    }
                }
                Err(e) => fox_problems.push(format!(
                    "{} message at byte {offset} does not decode: {e}",
                    topic.name()
                )),
            },
            Topic::FoxglovePlanes => {
                if let Err(e) = SceneUpdate::decode(data) {
                    fox_problems.push(format!(
                        "{} message at byte {offset} does not decode: {e}",
                        topic.name()
                    ));
                }
            }
            _ => {
                if let Some(o) = asm.push(topic, data, offset, damage) {
                    complete.push(o);
                }
            }
        }
    }) {}
    let leftovers = std::mem::take(&mut asm.pending);
    let truncated = cursor.is_cut();
    // Other readers (Python, Foxglove) find the decoder through these records alone.
    for t in Topic::ALL {
        let Some(c) = cursor
            .walk()
            .defined_channels
            .iter()
            .find(|c| c.topic == t.name())
        else {
            if !truncated {
                add(None, format!("no channel record for {}", t.name()));
            }
            continue;
        };
        if c.message_encoding != "protobuf" {
            add(
                None,
                format!("{} has message encoding {:?}", t.name(), c.message_encoding),
            );
        }
        match cursor
            .walk()
            .defined_schemas
            .iter()
            .find(|s| s.0 == c.schema_id)
        {
            Some((_, name, encoding)) => {
                if name != t.schema_name() || encoding != "protobuf" {
                    add(
                        None,
                        format!("{} has schema {name:?} ({encoding:?})", t.name()),
                    );
                }
            }
            None => add(None, format!("{} has no schema record", t.name())),
        }
    }
    for (id, p) in &leftovers {
        if !truncated {
            add(Some(id), format!("incomplete: missing {}", p.describe()));
        }
    }
    let incomplete = if truncated { leftovers.len() } else { 0 };
    let read_error = cursor.finish_error(complete.len(), incomplete);
    // Count mismatches against the metadata and statistics follow from damage already reported;
    // listing them too would bury the cause.
    let damaged = read_error.is_some() || !leftovers.is_empty();
    if let Some(e) = read_error {
        add(None, e.to_string());
    } else if let Some(why) = indexed.summary_problem() {
        add(None, format!("summary: {why}"));
    }
    for p in fox_problems {
        add(None, p);
    }

    let mut seen = HashSet::new();
    for o in &complete {
        let id = o.object_id();
        if !seen.insert(id.to_string()) {
            add(Some(id), "appears more than once".into());
        }
        for what in check_record(o) {
            add(Some(id), what);
        }
        facts.objects += 1;
        facts.views += o.views.len() as u64;
        facts.object_ids.push(id.to_string());
    }
    let objects = complete.len() as u64;
    for (topic, want) in [
        (Topic::FoxgloveSurface, objects),
        (Topic::FoxglovePlanes, objects),
    ] {
        let got = counts.get(&topic).copied().unwrap_or(0);
        if got != want && !damaged {
            add(
                None,
                format!("{} has {got} messages for {want} objects", topic.name()),
            );
        }
    }

    match (indexed.metadata(), indexed.metadata_problem()) {
        (Some(_), _) if damaged => {}
        (Some(m), _) => {
            if m.objects != facts.objects || m.views != facts.views {
                add(
                    None,
                    format!(
                        "metadata says {} objects and {} views, shard holds {} and {}",
                        m.objects, m.views, facts.objects, facts.views
                    ),
                );
            } else if m.object_ids != facts.object_ids {
                add(
                    None,
                    "metadata object ids differ from the shard's objects".into(),
                );
            }
        }
        (None, Some(p)) => add(None, format!("metadata record unreadable: {p}")),
        (None, None) if !truncated => add(None, "no uop.shard metadata record".into()),
        (None, None) => {}
    }
    if let Some(stats) = indexed.message_counts().filter(|_| !damaged) {
        for t in Topic::ALL {
            let (want, got) = (
                stats.get(&t).copied().unwrap_or(0),
                counts.get(&t).copied().unwrap_or(0),
            );
            if want != got {
                add(
                    None,
                    format!("statistics count {want} {} messages, found {got}", t.name()),
                );
            }
        }
    }
    (problems, facts)
}

/// Verifies a dataset directory: the manifest against the shards present (names, sizes,
/// checksums, counts, ids), every shard on its own, and object ids unique across shards.
pub fn verify_dir(dir: &Path) -> Result<Vec<Problem>> {
    let mut problems = Vec::new();
    let dir_problem = |what: String| Problem {
        shard: MANIFEST_FILE.to_string(),
        object_id: None,
        what,
    };
    let manifest = if dir.join(MANIFEST_FILE).exists() {
        match Manifest::load(dir) {
            Ok(m) => Some(m),
            Err(e) => {
                problems.push(dir_problem(e.to_string()));
                None
            }
        }
    } else {
        problems.push(dir_problem(format!(
            "{} missing (write it with `uop dataset manifest`)",
            dir.join(MANIFEST_FILE).display()
        )));
        None
    };

    let paths = shard_paths(dir)?;
    let names: Vec<String> = paths
        .iter()
        .map(|p| {
            p.file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default()
        })
        .collect();
    let results: Vec<(Vec<Problem>, Facts, Checksum)> = paths
        .par_iter()
        .zip(names.par_iter())
        .map(|(p, n)| {
            let (probs, facts) = verify_shard_named(p, n);
            let sum = if manifest.is_some() {
                sha256_file(p).ok()
            } else {
                None
            };
            (probs, facts, sum)
        })
        .collect();

    let mut owner: BTreeMap<String, String> = BTreeMap::new();
    let mut by_name: HashMap<&str, (&Facts, &Checksum)> = HashMap::new();
    for (name, (probs, facts, sum)) in names.iter().zip(&results) {
        problems.extend(probs.iter().cloned());
        for id in &facts.object_ids {
            if let Some(first) = owner.get(id) {
                problems.push(Problem {
                    shard: name.clone(),
                    object_id: Some(id.clone()),
                    what: format!("also in {first}"),
                });
            } else {
                owner.insert(id.clone(), name.clone());
            }
        }
        by_name.insert(name.as_str(), (facts, sum));
    }

    if let Some(m) = &manifest {
        let listed: HashSet<&str> = m.shards.iter().map(|s| s.file.as_str()).collect();
        for name in &names {
            if !listed.contains(name.as_str()) {
                problems.push(Problem {
                    shard: name.clone(),
                    object_id: None,
                    what: "present but not listed in the manifest".into(),
                });
            }
        }
        for e in &m.shards {
            let shard_problem = |what: String| Problem {
                shard: e.file.clone(),
                object_id: None,
                what,
            };
            let Some((facts, sum)) = by_name.get(e.file.as_str()) else {
                problems.push(shard_problem("listed in the manifest but missing".into()));
                continue;
            };
            match sum {
                Some((sha, bytes)) => {
                    if *bytes != e.bytes {
                        problems.push(shard_problem(format!(
                            "{bytes} bytes, manifest says {}",
                            e.bytes
                        )));
                    }
                    if *sha != e.sha256 {
                        problems.push(shard_problem(format!(
                            "sha256 {sha}, manifest says {}",
                            e.sha256
                        )));
                    }
                }
                None => problems.push(shard_problem("could not be checksummed".into())),
            }
            if facts.objects != e.objects || facts.views != e.views {
                problems.push(shard_problem(format!(
                    "holds {} objects and {} views, manifest says {} and {}",
                    facts.objects, facts.views, e.objects, e.views
                )));
            } else if facts.object_ids != e.object_ids {
                problems.push(shard_problem(
                    "object ids differ from the manifest's".into(),
                ));
            }
        }
        let expect = Manifest::from_shards(m.shards.clone());
        if expect.total_objects != m.total_objects
            || expect.total_views != m.total_views
            || expect.total_bytes != m.total_bytes
            || expect.total_shards != m.total_shards
        {
            problems.push(dir_problem("totals disagree with the shard entries".into()));
        }
    }
    Ok(problems)
}
