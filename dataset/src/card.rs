//! `README.md` beside the manifest: the dataset card, in the Hugging Face form (a YAML header a
//! hub reads, then prose a person reads), written from what the run knows, so a directory or a
//! bucket handed on says what it holds without this project's code.

use crate::ManifestTotals;
use std::collections::BTreeMap;
use std::fmt::Write as _;

/// The dataset card's file name.
pub const CARD_FILE: &str = "README.md";

/// What the card says beyond the manifest: where the objects came from, how they were labelled,
/// and what did not make it.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CardInfo {
    /// Labelled objects per source (a catalog's first folder, or its root's name).
    pub sources: BTreeMap<String, u64>,
    /// The labelling parameters, as JSON.
    pub params_json: String,
    /// The labelling seed.
    pub seed: u64,
    /// Failed objects by kind's name (`mesh`, `missing`, …), quarantined shards' objects as
    /// `quarantined`.
    pub failures_by_kind: BTreeMap<String, u64>,
    /// The licence (an SPDX id, e.g. `CC-BY-4.0`) when the catalog's owner gave one.
    pub license: Option<String>,
}

/// The Hugging Face size category of `n` rows.
fn size_category(n: u64) -> &'static str {
    match n {
        0..1_000 => "n<1K",
        1_000..10_000 => "1K<n<10K",
        10_000..100_000 => "10K<n<100K",
        100_000..1_000_000 => "100K<n<1M",
        1_000_000..10_000_000 => "1M<n<10M",
        10_000_000..100_000_000 => "10M<n<100M",
        _ => "100M<n<1B",
    }
}

/// A YAML scalar that no character of `s` can break: double-quoted, JSON escaping being a
/// subset of YAML's.
fn yaml_str(s: &str) -> String {
    serde_json::to_string(s).unwrap_or_else(|_| "\"\"".into())
}

/// The card of a run whose committed shards' manifest says `manifest` of them together.
pub fn render_card(manifest: &ManifestTotals, info: &CardInfo) -> String {
    let mut y = String::from("---\n");
    if let Some(l) = &info.license {
        let _ = writeln!(y, "license: {}", yaml_str(l));
    }
    let _ = writeln!(
        y,
        "size_categories:\n- {}",
        size_category(manifest.total_objects)
    );
    if !info.sources.is_empty() {
        y.push_str("source_datasets:\n");
        for s in info.sources.keys() {
            let _ = writeln!(y, "- {}", yaml_str(s));
        }
    }
    y.push_str("task_categories:\n- robotics\n");
    y.push_str("tags:\n- stable-placement\n- point-cloud\n- uop-sim\n- mcap\n");
    y.push_str("pretty_name: UOP-Sim stable placement planes\n---\n\n");

    let mut b = y;
    b.push_str("# UOP-Sim stable placement planes\n\n");
    let _ = writeln!(
        b,
        "{} objects in {} MCAP shards ({} bytes), {} partial views. Each object's stable planes \
         were found by dropping it on a table in simulation and checking each on a tilted one; \
         its support points are labelled on the whole surface and on rendered single views. \
         Shards embed their protobuf schemas, so any MCAP reader decodes them; `manifest.json` \
         lists every shard with its SHA-256.\n",
        manifest.total_objects, manifest.total_shards, manifest.total_bytes, manifest.total_views
    );
    b.push_str("## Sources\n\n| source | objects |\n|---|---:|\n");
    for (s, n) in &info.sources {
        let _ = writeln!(b, "| {s} | {n} |");
    }
    b.push_str("\n## Labelling\n\n");
    let _ = writeln!(
        b,
        "- generator: {}",
        manifest
            .generator_version
            .as_deref()
            .unwrap_or("varies by shard (see manifest.json)")
    );
    let _ = writeln!(
        b,
        "- parameters SHA-256: {}",
        manifest
            .params_sha256
            .as_deref()
            .unwrap_or("varies by shard (see manifest.json)")
    );
    let _ = writeln!(b, "- seed: {}", info.seed);
    let _ = writeln!(
        b,
        "- parameters:\n\n```json\n{}\n```\n",
        pretty(&info.params_json)
    );
    b.push_str("## Label audit\n\n");
    match &manifest.total_audit {
        Some(a) => {
            let _ = writeln!(
                b,
                "{} planes; {} disagree with the analytic check: {} rocked past the allowance, \
                 {} slid, {} never settled, {} held but tip, and {} without a contact candidate.\n",
                a.planes,
                a.disagreements,
                a.rocked_past_allowance,
                a.slid,
                a.never_settled,
                a.held_but_tips,
                a.no_candidate
            );
        }
        None => b.push_str("No shard carries an audit.\n\n"),
    }
    b.push_str("## Failures\n\n");
    if info.failures_by_kind.is_empty() {
        b.push_str("None: every object of the catalog is labelled.\n");
    } else {
        b.push_str("Objects not in the dataset, by kind (each with its reason in `failures.json`):\n\n| kind | objects |\n|---|---:|\n");
        for (k, n) in &info.failures_by_kind {
            let _ = writeln!(b, "| {k} | {n} |");
        }
    }
    b.push_str("\n## Licence\n\n");
    match &info.license {
        Some(l) => {
            let _ = writeln!(b, "{l}, as its catalog's owner gave it.");
        }
        None => b.push_str(
            "Not given: the terms of the meshes' own sources apply (the table above names them).\n",
        ),
    }
    b
}

fn pretty(json: &str) -> String {
    serde_json::from_str::<serde_json::Value>(json)
        .and_then(|v| serde_json::to_string_pretty(&v))
        .unwrap_or_else(|_| json.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{LabelAudit, Manifest, ShardSummary};

    fn manifest(objects: u64) -> Manifest {
        Manifest::from_shards(vec![ShardSummary {
            file: "shard-00000.mcap".into(),
            objects,
            views: 2 * objects,
            bytes: 1000,
            params_sha256: "abc".into(),
            generator_version: "uop-labeler 0.1.0".into(),
            audit: Some(LabelAudit {
                planes: 9,
                disagreements: 1,
                slid: 1,
                ..Default::default()
            }),
            ..Default::default()
        }])
    }

    #[test]
    fn the_header_is_yaml_a_hub_reads_and_the_body_says_what_the_run_knew() {
        let info = CardInfo {
            sources: [
                ("synth".to_string(), 1500),
                ("we\"ird: name".to_string(), 3),
            ]
            .into(),
            params_json: r#"{"drops":512}"#.into(),
            seed: 7,
            failures_by_kind: [("mesh".to_string(), 2), ("quarantined".to_string(), 4)].into(),
            license: Some("CC-BY-4.0".into()),
        };
        let card = render_card(&manifest(1503).totals(), &info);
        let header = card
            .strip_prefix("---\n")
            .and_then(|r| r.split_once("\n---\n"))
            .map(|(h, _)| h)
            .expect("a front matter block");
        let y: serde_json::Value = serde_norway::from_str(header).expect("YAML");
        assert_eq!(y["license"], "CC-BY-4.0");
        assert_eq!(y["size_categories"][0], "1K<n<10K");
        assert_eq!(y["source_datasets"][1], "we\"ird: name");
        assert_eq!(y["task_categories"][0], "robotics");
        for needle in [
            "| synth | 1500 |",
            "parameters SHA-256: abc",
            "uop-labeler 0.1.0",
            "- seed: 7",
            "\"drops\": 512",
            "9 planes; 1 disagree",
            "| quarantined | 4 |",
            "| mesh | 2 |",
        ] {
            assert!(card.contains(needle), "{needle:?} in:\n{card}");
        }
    }

    #[test]
    fn without_a_licence_or_failures_the_card_says_so() {
        let card = render_card(&manifest(5).totals(), &CardInfo::default());
        assert!(!card.contains("license:"), "{card}");
        assert!(card.contains("size_categories:\n- n<1K"));
        assert!(card.contains("every object of the catalog is labelled"));
        assert!(card.contains("Not given"));
    }
}
