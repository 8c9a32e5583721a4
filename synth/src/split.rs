//! The category split of the UOP paper's Table III (Upright-Net's scheme): per category a
//! number of training and evaluation objects, written as OBJ files under one folder per
//! category with a `split.json` manifest.

use super::category::{sample_category, Category, Group};
use super::export::{write_atomically, write_obj};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde_json::{json, Value};
use std::collections::BTreeSet;
use std::fs;
use std::io::{self, Write};
use std::path::{Path, PathBuf};
use thiserror::Error;
use uop_geometry::mesh::Mesh;

/// Training objects per category in the paper's split.
pub const TRAIN_PER_CATEGORY: usize = 40;
/// Evaluation objects per category in the paper's split.
pub const EVAL_PER_CATEGORY: usize = 10;
/// File name of the manifest [`write_split`] writes into its folder.
pub const SPLIT_MANIFEST: &str = "split.json";

/// Which side of the split an object is on.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "snake_case")]
pub enum Split {
    /// Used for training.
    Train,
    /// Held out for evaluation.
    Eval,
}

/// How many objects of one category to write.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CategoryCount {
    /// The category.
    pub category: Category,
    /// Training objects: indices `0..train`.
    pub train: usize,
    /// Evaluation objects: indices `train..train + eval`.
    pub eval: usize,
}

/// The paper's counts, 40 training and 10 evaluation objects, for every category.
pub fn table_iii_counts() -> Vec<CategoryCount> {
    Category::ALL
        .iter()
        .map(|&category| CategoryCount {
            category,
            train: TRAIN_PER_CATEGORY,
            eval: EVAL_PER_CATEGORY,
        })
        .collect()
}

/// One object written by [`write_split`].
#[derive(Debug, Clone, PartialEq)]
pub struct SplitObject {
    /// Path relative to the split's folder, `/`-separated: `bed/bed_007.obj`.
    pub file: String,
    /// Where it was written.
    pub path: PathBuf,
    /// Its category.
    pub category: Category,
    /// Seen or unseen.
    pub group: Group,
    /// Train or eval.
    pub split: Split,
    /// Its index within the category.
    pub index: usize,
    /// The params it was built from.
    pub params: Value,
}

/// What [`write_split`] wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct CategorySplit {
    /// The seed every object was drawn from.
    pub seed: u64,
    /// The objects, category by category in the order asked, each by index.
    pub objects: Vec<SplitObject>,
    /// The manifest's path.
    pub manifest: PathBuf,
}

/// Why a split could not be written.
#[derive(Debug, Error)]
pub enum SplitError {
    /// A file or folder could not be written.
    #[error("writing {path}: {source}")]
    Io {
        /// What was being written.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: io::Error,
    },
    /// A category was listed more than once (its files would overwrite each other).
    #[error("category {0} is listed more than once")]
    Duplicate(Category),
}

/// Tag filling the last 16 bytes of every category key, so that these streams are separate
/// from the default dataset's (`object_rng`, keyed by `seed_from_u64`).
const CATEGORY_KEY_TAG: &[u8; 16] = b"uop-synth/catgry";

/// FNV-1a of `bytes`: a fixed, platform-independent id.
fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ b as u64).wrapping_mul(0x0100_0000_01b3)
    })
}

/// The random stream that builds object `index` of `category` for `seed`.
///
/// Seeding scheme: the ChaCha8 key is `seed` (8 bytes), then the FNV-1a hash of the
/// category's *name* (8 bytes), then a fixed tag; the object's index is the stream number.
/// Keying by the name rather than by the category's position means adding, removing or
/// reordering categories never changes another category's objects, and the index as the
/// stream means an object does not depend on how many objects of its own or any other
/// category are written (object 7 is the same in a 10-object and a 50-object split).
pub fn category_rng(seed: u64, category: Category, index: u64) -> ChaCha8Rng {
    let mut key = [0u8; 32];
    key[..8].copy_from_slice(&seed.to_le_bytes());
    key[8..16].copy_from_slice(&fnv1a(category.name().as_bytes()).to_le_bytes());
    key[16..].copy_from_slice(CATEGORY_KEY_TAG);
    let mut rng = ChaCha8Rng::from_seed(key);
    rng.set_stream(index);
    rng
}

/// Object `index` of `category` for `seed`: depends on nothing but the three.
pub fn category_object(seed: u64, category: Category, index: u64) -> (Mesh, Value) {
    sample_category(category, &mut category_rng(seed, category, index))
}

/// [`write_split`] with the same counts for every category of the scheme (the paper's split
/// is `train_per_category = 40`, `eval_per_category = 10`).
pub fn write_category_split(
    dir: &Path,
    train_per_category: usize,
    eval_per_category: usize,
    seed: u64,
) -> Result<CategorySplit, SplitError> {
    let counts: Vec<CategoryCount> = Category::ALL
        .iter()
        .map(|&category| CategoryCount {
            category,
            train: train_per_category,
            eval: eval_per_category,
        })
        .collect();
    write_split(dir, &counts, seed)
}

/// Writes, for each entry of `counts`, objects `0..train + eval` of its category as
/// `dir/<category>/<category>_<index:03>.obj` (indices below `train` are training objects,
/// the rest evaluation objects), and `dir/split.json` listing every object's file, category,
/// group, split, index and params. The same arguments always give byte-identical files.
pub fn write_split(
    dir: &Path,
    counts: &[CategoryCount],
    seed: u64,
) -> Result<CategorySplit, SplitError> {
    let mut seen = BTreeSet::new();
    if let Some(c) = counts.iter().find(|c| !seen.insert(c.category)) {
        return Err(SplitError::Duplicate(c.category));
    }
    let io_err = |path: &Path| {
        let path = path.to_path_buf();
        move |source| SplitError::Io { path, source }
    };
    fs::create_dir_all(dir).map_err(io_err(dir))?;
    let mut objects = Vec::new();
    let mut listed = Vec::new();
    let mut categories = Vec::new();
    for c in counts {
        let name = c.category.name();
        let folder = dir.join(name);
        fs::create_dir_all(&folder).map_err(io_err(&folder))?;
        categories.push(json!({
            "category": c.category,
            "group": c.category.group(),
            "train": c.train,
            "eval": c.eval,
        }));
        for index in 0..c.train + c.eval {
            let (mesh, params) = category_object(seed, c.category, index as u64);
            let split = if index < c.train {
                Split::Train
            } else {
                Split::Eval
            };
            let file_name = format!("{name}_{index:03}.obj");
            let file = format!("{name}/{file_name}");
            let path = folder.join(&file_name);
            write_atomically(&path, |w| write_obj(&mesh, w)).map_err(io_err(&path))?;
            listed.push(json!({
                "file": file,
                "category": c.category,
                "group": c.category.group(),
                "split": split,
                "index": index,
                "params": params,
                "vertices": mesh.vertices.len(),
                "triangles": mesh.triangles.len(),
                "parts": mesh.parts.len(),
            }));
            objects.push(SplitObject {
                file,
                path,
                category: c.category,
                group: c.category.group(),
                split,
                index,
                params,
            });
        }
    }
    let manifest = json!({
        "generator": "uop-synth categories",
        "format_version": 1,
        "scheme": "upright_net",
        "seed": seed,
        "units": "m",
        "categories": categories,
        "objects": listed,
    });
    let path = dir.join(SPLIT_MANIFEST);
    write_atomically(&path, |w| {
        serde_json::to_writer_pretty(&mut *w, &manifest)?;
        writeln!(w)
    })
    .map_err(io_err(&path))?;
    Ok(CategorySplit {
        seed,
        objects,
        manifest: path,
    })
}
