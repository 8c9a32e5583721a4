//! Deterministic train/validation splits by object id.
//!
//! Each object's side depends only on its id and the seed (a hash mapped to [0, 1)), never on
//! which other objects exist or in what order they are listed: adding shards later does not move
//! any object already assigned.

use crate::writer::write_atomic;
use crate::{DatasetError, Result};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

/// How to split a dataset's objects into train, validation and held-out test sets.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SplitConfig {
    /// Fraction of (non-held-out) objects in the training set; the paper uses 8:2.
    pub train_ratio: f64,
    /// Seed of the split: the same seed and objects give the same split.
    pub seed: u64,
    /// Every object of these sources goes to `test`, none to train or validation, to measure
    /// generalisation to an unseen collection.
    pub holdout_sources: Vec<String>,
}

impl Default for SplitConfig {
    fn default() -> Self {
        SplitConfig {
            train_ratio: 0.8,
            seed: 0,
            holdout_sources: Vec::new(),
        }
    }
}

/// A train / validation / test split of object ids, as `split.json` holds it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Split {
    /// The configuration it was made with.
    pub config: SplitConfig,
    /// Sorted object ids.
    pub train: Vec<String>,
    /// Sorted object ids.
    pub validation: Vec<String>,
    /// Objects of the held-out sources.
    pub test: Vec<String>,
}

/// Where `object_id` falls in [0, 1) for `seed`: the first 8 bytes of
/// SHA-256(seed as 8 little-endian bytes ‖ id) as a big-endian integer over 2^64.
pub fn split_fraction(object_id: &str, seed: u64) -> f64 {
    let mut h = Sha256::new();
    h.update(seed.to_le_bytes());
    h.update(object_id.as_bytes());
    let d = h.finalize();
    let mut b = [0u8; 8];
    b.copy_from_slice(&d[..8]);
    // The top 53 bits give every representable double in [0, 1) without rounding up to 1.
    (u64::from_be_bytes(b) >> 11) as f64 / (1u64 << 53) as f64
}

/// Splits `(object_id, source)` pairs. Duplicate ids are listed once.
pub fn split<'a>(
    objects: impl IntoIterator<Item = (&'a str, &'a str)>,
    config: &SplitConfig,
) -> Result<Split> {
    if !(0.0..=1.0).contains(&config.train_ratio) {
        return Err(DatasetError::Split(format!(
            "train ratio {} is not within [0, 1]",
            config.train_ratio
        )));
    }
    let mut train = BTreeSet::new();
    let mut validation = BTreeSet::new();
    let mut test = BTreeSet::new();
    for (id, source) in objects {
        if config.holdout_sources.iter().any(|s| s == source) {
            test.insert(id.to_string());
        } else if split_fraction(id, config.seed) < config.train_ratio {
            train.insert(id.to_string());
        } else {
            validation.insert(id.to_string());
        }
    }
    Ok(Split {
        config: config.clone(),
        train: train.into_iter().collect(),
        validation: validation.into_iter().collect(),
        test: test.into_iter().collect(),
    })
}

/// Name of the file [`Split::write`] writes.
pub const SPLIT_FILE: &str = "split.json";

impl Split {
    /// The split as pretty JSON, the bytes of `split.json`.
    pub fn to_json(&self) -> String {
        // Strings and numbers always serialise.
        let mut s = serde_json::to_string_pretty(self).unwrap_or_default();
        s.push('\n');
        s
    }

    /// Writes `split.json` and `train.txt`, `validation.txt`, `test.txt` (one id per line) into
    /// `dir`, each atomically; returns the paths.
    pub fn write(&self, dir: &Path) -> Result<Vec<PathBuf>> {
        let mut out = Vec::new();
        let json = dir.join(SPLIT_FILE);
        write_atomic(&json, self.to_json().as_bytes())?;
        out.push(json);
        for (name, ids) in [
            ("train.txt", &self.train),
            ("validation.txt", &self.validation),
            ("test.txt", &self.test),
        ] {
            let mut text = ids.join("\n");
            if !text.is_empty() {
                text.push('\n');
            }
            let p = dir.join(name);
            write_atomic(&p, text.as_bytes())?;
            out.push(p);
        }
        Ok(out)
    }

    /// Reads a `split.json` (or `dir/split.json`).
    pub fn load(path: &Path) -> Result<Self> {
        let file = if path.is_dir() {
            path.join(SPLIT_FILE)
        } else {
            path.to_path_buf()
        };
        let bytes = std::fs::read(&file).map_err(|e| DatasetError::io(&file, e))?;
        serde_json::from_slice(&bytes).map_err(|source| DatasetError::Json { path: file, source })
    }
}
