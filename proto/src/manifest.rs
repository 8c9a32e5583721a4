//! The text of a `manifest.json`, written entry by entry: the dataset crate's `Manifest`
//! writes it from the shards it holds, and the coordinator from its committed shards as it
//! reads them back from its store, so a run of a million shards never holds its manifest whole.
//! Both go through [`write_manifest`], so the two give the same bytes for the same shards.

use crate::farm::v1::{LabelAudit, ShardSummary};
use serde::ser::{Error as _, SerializeSeq};
use serde::{Serialize, Serializer};
use std::borrow::Borrow;
use std::cell::RefCell;

/// The manifest's `format`, as this version writes it.
pub const MANIFEST_FORMAT: &str = "uop-sim-manifest/1";

/// What a manifest says of all its shards together: the fields around its list of entries.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct ManifestTotals {
    /// The generator version every shard shares; `None` when shards disagree or there are none.
    pub generator_version: Option<String>,
    /// The parameter hash every shard shares; `None` when shards disagree or there are none.
    pub params_sha256: Option<String>,
    /// Number of shards.
    pub total_shards: u64,
    /// Objects over all shards.
    pub total_objects: u64,
    /// Partial views over all shards.
    pub total_views: u64,
    /// Bytes over all shard files.
    pub total_bytes: u64,
    /// The audits of the shards that have one, summed; `None` when none has.
    pub total_audit: Option<LabelAudit>,
}

/// A value all the shards share, as it is known so far.
#[derive(Debug, Clone, Default)]
enum Common {
    /// No shard yet.
    #[default]
    Unseen,
    /// Every shard so far says this.
    Is(String),
    /// Two shards disagree.
    Varies,
}

impl Common {
    fn add(&mut self, v: &str) {
        match self {
            Common::Unseen => *self = Common::Is(v.to_string()),
            Common::Is(c) if c != v => *self = Common::Varies,
            _ => {}
        }
    }

    fn value(self) -> Option<String> {
        match self {
            Common::Is(v) => Some(v),
            _ => None,
        }
    }
}

/// [`ManifestTotals`] made one shard at a time.
#[derive(Debug, Clone, Default)]
pub struct ManifestTally {
    generator_version: Common,
    params_sha256: Common,
    totals: ManifestTotals,
}

impl ManifestTally {
    /// Counts `s` in.
    pub fn add(&mut self, s: &ShardSummary) {
        self.generator_version.add(&s.generator_version);
        self.params_sha256.add(&s.params_sha256);
        let t = &mut self.totals;
        t.total_shards += 1;
        t.total_objects += s.objects;
        t.total_views += s.views;
        t.total_bytes += s.bytes;
        if let Some(a) = &s.audit {
            t.total_audit.get_or_insert_with(Default::default).add(a);
        }
    }

    /// The totals of the shards counted.
    pub fn finish(self) -> ManifestTotals {
        ManifestTotals {
            generator_version: self.generator_version.value(),
            params_sha256: self.params_sha256.value(),
            ..self.totals
        }
    }
}

impl ManifestTotals {
    /// The totals of `shards`.
    pub fn of<'a>(shards: impl IntoIterator<Item = &'a ShardSummary>) -> Self {
        let mut t = ManifestTally::default();
        shards.into_iter().for_each(|s| t.add(s));
        t.finish()
    }
}

/// Why a manifest could not be written: its writer failed, or an entry could not be had.
#[derive(Debug, thiserror::Error)]
pub enum ManifestWriteError {
    /// Writing the text failed.
    #[error("writing the manifest: {0}")]
    Io(#[from] std::io::Error),
    /// An entry could not be had (the caller's error, as it said it).
    #[error("a manifest entry: {0}")]
    Entry(String),
}

/// Writes the manifest of `totals` with `entries`, in the order given (the manifest lists its
/// shards by file name: the caller gives them so), as pretty JSON with a final newline.
///
/// `entries` must be the shards `totals` counts; they are serialised as they come, so memory
/// holds one at a time.
pub fn write_manifest<W, S, E>(
    w: W,
    totals: &ManifestTotals,
    entries: impl Iterator<Item = Result<S, E>>,
) -> Result<(), ManifestWriteError>
where
    W: std::io::Write,
    S: Borrow<ShardSummary>,
    E: std::fmt::Display,
{
    let mut w = w;
    let failed = RefCell::new(None);
    let text = Text {
        format: MANIFEST_FORMAT,
        generator_version: &totals.generator_version,
        params_sha256: &totals.params_sha256,
        shards: Entries {
            entries: RefCell::new(Some(entries)),
            failed: &failed,
        },
        total_shards: totals.total_shards,
        total_objects: totals.total_objects,
        total_views: totals.total_views,
        total_bytes: totals.total_bytes,
        total_audit: &totals.total_audit,
    };
    let written = serde_json::to_writer_pretty(&mut w, &text);
    if let Some(e) = failed.into_inner() {
        return Err(ManifestWriteError::Entry(e));
    }
    written.map_err(|e| match e.io_error_kind() {
        Some(kind) => std::io::Error::new(kind, e.to_string()).into(),
        None => ManifestWriteError::Entry(e.to_string()),
    })?;
    w.write_all(b"\n")?;
    w.flush()?;
    Ok(())
}

/// The manifest's fields, in the order (and with the names) `manifest.json` has always had.
#[derive(Serialize)]
#[serde(bound(serialize = "Entries<'a, I>: Serialize"))]
struct Text<'a, I> {
    format: &'a str,
    generator_version: &'a Option<String>,
    params_sha256: &'a Option<String>,
    shards: Entries<'a, I>,
    total_shards: u64,
    total_objects: u64,
    total_views: u64,
    total_bytes: u64,
    #[serde(skip_serializing_if = "Option::is_none")]
    total_audit: &'a Option<LabelAudit>,
}

/// The entries, serialised once as they are drawn; an entry's error is kept for the caller.
struct Entries<'a, I> {
    entries: RefCell<Option<I>>,
    failed: &'a RefCell<Option<String>>,
}

impl<I, S, E> Serialize for Entries<'_, I>
where
    I: Iterator<Item = Result<S, E>>,
    S: Borrow<ShardSummary>,
    E: std::fmt::Display,
{
    fn serialize<Z: Serializer>(&self, serializer: Z) -> Result<Z::Ok, Z::Error> {
        let Some(entries) = self.entries.borrow_mut().take() else {
            return Err(Z::Error::custom("the manifest's entries were drawn twice"));
        };
        let mut seq = serializer.serialize_seq(None)?;
        for e in entries {
            match e {
                Ok(s) => seq.serialize_element(s.borrow())?,
                Err(e) => {
                    let why = e.to_string();
                    *self.failed.borrow_mut() = Some(why.clone());
                    return Err(Z::Error::custom(why));
                }
            }
        }
        seq.end()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shard(i: u64, generator: &str, audit: Option<LabelAudit>) -> ShardSummary {
        ShardSummary {
            file: format!("shard-{i:05}.mcap"),
            sha256: format!("{i:064x}"),
            bytes: 1000 + i,
            objects: 3,
            views: 12,
            object_ids: vec![format!("a/{i}"), format!("b/{i}")],
            shard_index: i,
            params_sha256: "p".repeat(64),
            generator_version: generator.into(),
            audit,
        }
    }

    fn text(totals: &ManifestTotals, shards: &[ShardSummary]) -> String {
        let mut out = Vec::new();
        write_manifest(
            &mut out,
            totals,
            shards.iter().cloned().map(Ok::<_, String>),
        )
        .unwrap();
        String::from_utf8(out).unwrap()
    }

    #[test]
    fn totals_sum_the_counts_and_keep_only_shared_values() {
        let audit = LabelAudit {
            planes: 4,
            slid: 1,
            ..Default::default()
        };
        let shards = [
            shard(0, "uop 1", Some(audit)),
            shard(1, "uop 1", None),
            shard(2, "uop 2", Some(audit)),
        ];
        let t = ManifestTotals::of(&shards);
        assert_eq!(t.total_shards, 3);
        assert_eq!(t.total_objects, 9);
        assert_eq!(t.total_views, 36);
        assert_eq!(t.total_bytes, 3003);
        assert_eq!(t.generator_version, None, "two versions");
        assert_eq!(t.params_sha256, Some("p".repeat(64)));
        assert_eq!(t.total_audit.map(|a| (a.planes, a.slid)), Some((8, 2)));
        assert_eq!(ManifestTotals::of(&[]), ManifestTotals::default());
    }

    #[test]
    fn the_text_is_pretty_json_with_the_entries_in_the_order_given() {
        let shards = [shard(7, "uop 1", None), shard(3, "uop 1", None)];
        let t = ManifestTotals::of(&shards);
        let s = text(&t, &shards);
        assert!(s.ends_with("}\n"));
        let v: serde_json::Value = serde_json::from_str(&s).unwrap();
        assert_eq!(v["format"], MANIFEST_FORMAT);
        assert_eq!(v["shards"][0]["file"], "shard-00007.mcap");
        assert_eq!(v["shards"][1]["object_ids"][1], "b/3");
        assert_eq!(v["total_objects"], 6);
        assert!(v.get("total_audit").is_none(), "no audit, no field");
        let empty = text(&ManifestTotals::default(), &[]);
        assert!(empty.contains("\"shards\": [],"), "{empty}");
    }

    #[test]
    fn an_entry_that_cannot_be_had_is_the_error_and_not_a_short_manifest() {
        let entries: Vec<Result<ShardSummary, _>> =
            vec![Ok(shard(0, "v", None)), Err("record 1 unreadable")];
        let e = write_manifest(
            std::io::sink(),
            &ManifestTotals::default(),
            entries.into_iter(),
        )
        .unwrap_err();
        assert!(
            matches!(&e, ManifestWriteError::Entry(m) if m == "record 1 unreadable"),
            "{e}"
        );
    }
}
