//! The mesh catalog: a directory scan or a list file, each mesh with a stable object id.

use crate::error::CoordinatorError;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};

/// The mesh file extensions the catalog takes, and the test of a path for them (shared with the
/// labeler, which reads exactly these formats).
pub use uop_proto::catalog::{is_mesh, MESH_EXTENSIONS};

pub mod s3;
pub use s3::{Etag, StoreCatalog};

/// One mesh of the catalog.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct CatalogEntry {
    /// Stable across runs and machines: a hash of the relative path.
    pub object_id: String,
    /// Path relative to the catalog root, `/`-separated.
    pub rel_path: String,
    /// The source data set: the first folder of the relative path, or the root's name.
    pub source: String,
    /// The file's size when the catalog was made (what the mesh size cap judges).
    pub bytes: u64,
}

/// The meshes of a run, from a directory scan or a list file, sorted by object id (then
/// path).
///
/// Held column by column: an object id as the number its 16 hex digits spell, the paths in one
/// string, each source once. A catalog of ten million meshes is then 32 bytes per mesh plus its
/// path, where one [`CatalogEntry`] of three strings each was about 180; entries are made when
/// asked for (a shard's worth at a time).
#[derive(Clone)]
pub struct Catalog {
    /// Where relative paths resolve.
    pub root: PathBuf,
    ids: Vec<u64>,
    bytes: Vec<u64>,
    /// Where each entry's path starts in `paths`, and its length: the paths stay where they
    /// were read, in any order, and only these small columns are put in catalog order.
    path_starts: Vec<u64>,
    path_lens: Vec<u32>,
    paths: String,
    /// Each entry's source, as an index into `source_names`.
    sources: Vec<u32>,
    source_names: Vec<String>,
    /// Set for a catalog listed from an object store ([`s3`]): where it lives, the signer of
    /// its URLs and each object's ETag; `None` for a directory or a list file.
    store: Option<std::sync::Arc<StoreCatalog>>,
}

// Equal when they hold the same entries under the same root, wherever their paths sit in the
// arena (a catalog read back from its cache has them in catalog order).
impl PartialEq for Catalog {
    fn eq(&self, other: &Catalog) -> bool {
        self.root == other.root
            && self.ids == other.ids
            && self.bytes == other.bytes
            && (0..self.len())
                .all(|i| self.rel_path(i) == other.rel_path(i) && self.source(i) == other.source(i))
            && self.store == other.store
    }
}

impl Eq for Catalog {}

// Ten million entries are not for a debug print: where it is and how big.
impl std::fmt::Debug for Catalog {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Catalog")
            .field("root", &self.root)
            .field("entries", &self.len())
            .field("sources", &self.source_names)
            .field("store", &self.store)
            .finish_non_exhaustive()
    }
}

/// Object id of a relative path: 16 hex digits of its SHA-256.
pub fn object_id(rel_path: &str) -> String {
    id_text(id_number(rel_path))
}

/// The object id of a relative path as a number: the first 8 bytes of its SHA-256.
pub(crate) fn id_number(rel_path: &str) -> u64 {
    let d = Sha256::digest(rel_path.as_bytes());
    let mut first = [0u8; 8];
    first.copy_from_slice(&d[..8]);
    u64::from_be_bytes(first)
}

/// An object id's text: 16 lower-case hex digits (sorting as the numbers do).
fn id_text(id: u64) -> String {
    format!("{id:016x}")
}

/// A catalog's columns as they are gathered, in the order met, before [`Columns::finish`]
/// sorts them: the entries are never all held as strings (ten million of them would be ~2 GB),
/// and the paths are never copied again.
#[derive(Default)]
pub(crate) struct Columns {
    ids: Vec<u64>,
    bytes: Vec<u64>,
    path_starts: Vec<u64>,
    path_lens: Vec<u32>,
    paths: String,
    sources: Vec<u32>,
    source_names: Vec<String>,
    source_index: std::collections::HashMap<String, u32>,
}

impl Columns {
    /// Adds a mesh (its id is its path's).
    pub(crate) fn push(&mut self, rel_path: &str, source: &str, bytes: u64) {
        self.ids.push(id_number(rel_path));
        self.bytes.push(bytes);
        self.path_starts.push(self.paths.len() as u64);
        self.path_lens.push(rel_path.len() as u32);
        self.paths.push_str(rel_path);
        // Looked up by `&str`: a name is allocated once per source, not once per mesh.
        let i = match self.source_index.get(source) {
            Some(&i) => i,
            None => {
                let i = self.source_names.len() as u32;
                self.source_names.push(source.to_string());
                self.source_index.insert(source.to_string(), i);
                i
            }
        };
        self.sources.push(i);
    }

    /// The ids pushed so far, sorted: what a list's aliases are looked up in (by id alone, as
    /// [`Catalog::find`] does: 64 bits of SHA-256 do not collide at this scale).
    pub(crate) fn ids_sorted(&self) -> Vec<u64> {
        let mut ids = self.ids.clone();
        ids.sort_unstable();
        ids
    }

    /// Sorted by object id then path, each path once, column by column through one
    /// permutation.
    pub(crate) fn finish(self, root: &Path) -> Catalog {
        self.finish_ordered(root).0
    }

    /// As [`Columns::finish`], with the permutation it applied: entry `i` of the catalog is
    /// the `order[i]`-th pushed, so a column kept beside these (an object store's ETags) is
    /// put in the same order.
    pub(crate) fn finish_ordered(self, root: &Path) -> (Catalog, Vec<u32>) {
        let mut c = Catalog {
            root: root.to_path_buf(),
            ids: self.ids,
            bytes: self.bytes,
            path_starts: self.path_starts,
            path_lens: self.path_lens,
            paths: self.paths,
            sources: self.sources,
            source_names: self.source_names,
            store: None,
        };
        // u32 positions: half the memory of usize, and a catalog is far below 4 G meshes.
        let mut order: Vec<u32> = (0..c.len() as u32).collect();
        order.sort_unstable_by(|&a, &b| {
            let (a, b) = (a as usize, b as usize);
            c.ids[a]
                .cmp(&c.ids[b])
                .then_with(|| c.rel_path(a).cmp(c.rel_path(b)))
        });
        // One entry per path: equal paths have equal ids, so they are neighbours now.
        order.dedup_by(|a, b| c.rel_path(*a as usize) == c.rel_path(*b as usize));
        c.ids = permuted(&c.ids, &order);
        c.bytes = permuted(&c.bytes, &order);
        c.path_starts = permuted(&c.path_starts, &order);
        c.path_lens = permuted(&c.path_lens, &order);
        c.sources = permuted(&c.sources, &order);
        (c, order)
    }
}

/// Column `v` put in `order` (positions into it, as [`Columns::finish_ordered`] gives).
pub(crate) fn permuted<T: Copy>(v: &[T], order: &[u32]) -> Vec<T> {
    order.iter().map(|&i| v[i as usize]).collect()
}

impl Catalog {
    /// A catalog of `entries` under `root`, sorted by object id then path, each path once.
    /// An entry's object id is its path's ([`object_id`]), whatever it says.
    pub fn new(root: &Path, entries: impl IntoIterator<Item = CatalogEntry>) -> Catalog {
        let mut columns = Columns::default();
        for e in entries {
            columns.push(&e.rel_path, &e.source, e.bytes);
        }
        columns.finish(root)
    }

    /// Meshes in the catalog.
    pub fn len(&self) -> usize {
        self.ids.len()
    }

    /// Whether it has none.
    pub fn is_empty(&self) -> bool {
        self.ids.is_empty()
    }

    /// The relative path of entry `i`.
    pub fn rel_path(&self, i: usize) -> &str {
        let start = self.path_starts[i] as usize;
        &self.paths[start..start + self.path_lens[i] as usize]
    }

    /// The source of entry `i`.
    pub fn source(&self, i: usize) -> &str {
        &self.source_names[self.sources[i] as usize]
    }

    /// Entry `i`, made whole.
    pub fn entry(&self, i: usize) -> CatalogEntry {
        CatalogEntry {
            object_id: id_text(self.ids[i]),
            rel_path: self.rel_path(i).to_string(),
            source: self.source(i).to_string(),
            bytes: self.bytes[i],
        }
    }

    /// Entries `range`, made whole (empty past the end).
    pub fn entries(&self, range: std::ops::Range<usize>) -> Vec<CatalogEntry> {
        let end = range.end.min(self.len());
        (range.start.min(end)..end).map(|i| self.entry(i)).collect()
    }

    /// Every entry, in catalog order, made whole one at a time.
    pub fn iter(&self) -> impl Iterator<Item = CatalogEntry> + '_ {
        (0..self.len()).map(|i| self.entry(i))
    }

    /// The index of the entry with `object_id`, if one has it.
    pub fn find(&self, object_id: &str) -> Option<usize> {
        // Only the spelling the catalog gives out: 16 lower-case hex digits (no upper case, no
        // sign), checked without making the id's text again (a run's record asks for every id).
        let canonical = object_id.len() == 16
            && object_id
                .bytes()
                .all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b));
        if !canonical {
            return None;
        }
        let id = u64::from_str_radix(object_id, 16).ok()?;
        self.ids.binary_search(&id).ok()
    }
}

pub(crate) fn io(path: &Path, source: std::io::Error) -> CoordinatorError {
    CoordinatorError::Io {
        path: path.display().to_string(),
        source,
    }
}

/// Refuses a catalog path that resolves (through symlinks or `..`) outside `root`, which must
/// already be resolved; returns what it resolves to. A path that does not exist is left to fail
/// when it is read.
pub(crate) fn keep_under(
    root: &Path,
    path: &Path,
    shown: &str,
) -> Result<Option<PathBuf>, CoordinatorError> {
    match path.canonicalize() {
        Ok(real) if !real.starts_with(root) => Err(CoordinatorError::Catalog {
            path: shown.to_string(),
            reason: format!(
                "resolves to {}, outside the catalog root {}",
                real.display(),
                root.display()
            ),
        }),
        Ok(real) => Ok(Some(real)),
        Err(_) => Ok(None),
    }
}

/// A relative path as the catalog writes it: `/`-separated, without `.` components or doubled
/// separators, so `a.obj`, `./a.obj` and `.//a.obj` are one entry with one object id (`..` is
/// refused before this).
pub(crate) fn rel_string(rel: &Path) -> String {
    rel.components()
        .filter(|c| matches!(c, std::path::Component::Normal(_)))
        .map(|c| c.as_os_str().to_string_lossy().into_owned())
        .collect::<Vec<_>>()
        .join("/")
}

/// The source data set of a relative path: its first folder, or the root's name.
pub(crate) fn source_of<'a>(rel: &'a str, root_name: &'a str) -> &'a str {
    rel.split_once('/').map_or(root_name, |(first, _)| first)
}

/// A mesh path a scan found, before the names of one file are merged.
struct Found {
    rel: String,
    bytes: u64,
    /// The file it resolves to, when it exists.
    real: Option<PathBuf>,
}

/// One entry per file: a symlink inside the root to a mesh that is also listed (or two list
/// lines naming one file) is the same mesh, and two entries would label it twice under two
/// object ids. The name kept is the file's own path under `real_root` where it is listed,
/// else the first by path; the others are logged.
fn merge_aliases(real_root: &Path, mut found: Vec<Found>) -> Vec<(String, u64)> {
    let own = |f: &Found| {
        f.real
            .as_deref()
            .and_then(|r| r.strip_prefix(real_root).ok())
            .is_some_and(|r| rel_string(r) == f.rel)
    };
    found.sort_by(|a, b| own(b).cmp(&own(a)).then_with(|| a.rel.cmp(&b.rel)));
    let mut kept: Vec<(String, u64)> = Vec::with_capacity(found.len());
    let mut by_real: std::collections::HashMap<PathBuf, usize> = Default::default();
    for f in found {
        if let Some(real) = f.real {
            if let Some(&i) = by_real.get(&real) {
                if kept[i].0 != f.rel {
                    tracing::info!(
                        alias = %f.rel,
                        mesh = %kept[i].0,
                        "catalog: {} names the same file as {}: listed once, as {}",
                        f.rel,
                        kept[i].0,
                        kept[i].0
                    );
                }
                continue;
            }
            by_real.insert(real, kept.len());
        }
        kept.push((f.rel, f.bytes));
    }
    kept
}

impl Catalog {
    /// Every mesh file below `root` (recursively, following no symlinked folders). A mesh
    /// that is a symlink must resolve to a file under `root`: one that leads out is refused.
    pub fn scan(root: &Path) -> Result<Catalog, CoordinatorError> {
        let meta = std::fs::metadata(root).map_err(|e| io(root, e))?;
        if !meta.is_dir() {
            return Err(CoordinatorError::Catalog {
                path: root.display().to_string(),
                reason: "not a directory".into(),
            });
        }
        let real_root = root.canonicalize().map_err(|e| io(root, e))?;
        let root_name = real_root
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "meshes".into());
        let mut rels = Vec::new();
        let mut stack = vec![root.to_path_buf()];
        while let Some(dir) = stack.pop() {
            for entry in std::fs::read_dir(&dir).map_err(|e| io(&dir, e))? {
                let entry = entry.map_err(|e| io(&dir, e))?;
                let ft = entry.file_type().map_err(|e| io(&entry.path(), e))?;
                let path = entry.path();
                if ft.is_dir() {
                    stack.push(path);
                } else if (ft.is_file() || ft.is_symlink()) && is_mesh(&path) {
                    // The size of what is read (a link's target), which the mesh size cap checks.
                    let bytes = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
                    let rel = path
                        .strip_prefix(root)
                        .map_err(|_| CoordinatorError::Catalog {
                            path: path.display().to_string(),
                            reason: "outside the catalog root".into(),
                        })?;
                    // A file met in a folder the scan entered (never through a symlinked one)
                    // is where it is found.
                    let real = if ft.is_symlink() {
                        keep_under(&real_root, &path, &path.display().to_string())?
                    } else {
                        Some(real_root.join(rel))
                    };
                    rels.push(Found {
                        rel: rel_string(rel),
                        bytes,
                        real,
                    });
                }
            }
        }
        let rels = merge_aliases(&real_root, rels);
        Ok(Self::from_rel_paths(root, &root_name, rels))
    }

    fn from_rel_paths(root: &Path, root_name: &str, rels: Vec<(String, u64)>) -> Catalog {
        let mut columns = Columns::default();
        for (rel, bytes) in rels {
            columns.push(&rel, source_of(&rel, root_name), bytes);
        }
        columns.finish(root)
    }

    /// Identifies the catalog's content (paths and ids), not where it lives.
    pub fn digest(&self) -> String {
        let mut h = Sha256::new();
        let mut text = [0u8; 16];
        for (i, &id) in self.ids.iter().enumerate() {
            // The id's 16 hex digits, as `object_id` spells them, without a string each.
            if hex::encode_to_slice(id.to_be_bytes(), &mut text).is_ok() {
                h.update(text);
            }
            h.update([0]);
            h.update(self.rel_path(i).as_bytes());
            h.update([0]);
        }
        hex::encode(h.finalize())
    }

    /// Writes the columns a cached copy keeps, in catalog order: ids, sizes, path lengths,
    /// sources, then the paths (as one string, so their starts are made again on reading).
    pub(crate) fn write_columns(&self, w: &mut impl std::io::Write) -> std::io::Result<()> {
        for &id in &self.ids {
            w.write_all(&id.to_le_bytes())?;
        }
        for &b in &self.bytes {
            w.write_all(&b.to_le_bytes())?;
        }
        for &l in &self.path_lens {
            w.write_all(&l.to_le_bytes())?;
        }
        for &s in &self.sources {
            w.write_all(&s.to_le_bytes())?;
        }
        for i in 0..self.len() {
            w.write_all(self.rel_path(i).as_bytes())?;
        }
        Ok(())
    }

    /// The paths' total length in bytes (what [`Catalog::write_columns`] writes of them).
    pub(crate) fn paths_len(&self) -> u64 {
        self.path_lens.iter().map(|&l| l as u64).sum()
    }

    /// The source names, by index.
    pub(crate) fn source_names(&self) -> &[String] {
        &self.source_names
    }

    /// A catalog from columns [`Catalog::write_columns`] wrote, checked to hang together (the
    /// caller checks the bytes' checksum; this refuses what would panic later).
    pub(crate) fn read_columns(
        root: &Path,
        n: usize,
        paths_len: usize,
        source_names: Vec<String>,
        r: &mut impl std::io::Read,
    ) -> Result<Catalog, String> {
        // One column of `n` little-endian values of `W` bytes each.
        fn column<T, const W: usize>(
            r: &mut impl std::io::Read,
            n: usize,
            from: fn([u8; W]) -> T,
        ) -> Result<Vec<T>, String> {
            let mut raw = vec![0u8; n * W];
            r.read_exact(&mut raw).map_err(|e| e.to_string())?;
            Ok(raw
                .chunks_exact(W)
                .map(|c| {
                    let mut a = [0u8; W];
                    a.copy_from_slice(c);
                    from(a)
                })
                .collect())
        }
        let ids = column(r, n, u64::from_le_bytes)?;
        let bytes = column(r, n, u64::from_le_bytes)?;
        let path_lens = column(r, n, u32::from_le_bytes)?;
        let sources = column(r, n, u32::from_le_bytes)?;
        let mut raw = vec![0u8; paths_len];
        r.read_exact(&mut raw).map_err(|e| e.to_string())?;
        let paths = String::from_utf8(raw).map_err(|_| "paths are not UTF-8".to_string())?;
        let mut path_starts = Vec::with_capacity(n);
        let mut at = 0u64;
        for &l in &path_lens {
            path_starts.push(at);
            at += l as u64;
        }
        if at != paths_len as u64 {
            return Err("path lengths do not add up to the paths".into());
        }
        if sources.iter().any(|&s| s as usize >= source_names.len()) {
            return Err("a source index past the source names".into());
        }
        if !ids.windows(2).all(|w| w[0] <= w[1]) {
            return Err("ids out of order".into());
        }
        let c = Catalog {
            root: root.to_path_buf(),
            ids,
            bytes,
            path_starts,
            path_lens,
            paths,
            sources,
            source_names,
            store: None,
        };
        // A cut inside a character would panic when the path is sliced.
        if (0..c.len()).any(|i| {
            let s = c.path_starts[i] as usize;
            !c.paths.is_char_boundary(s) || !c.paths.is_char_boundary(s + c.path_lens[i] as usize)
        }) {
            return Err("a path cut inside a character".into());
        }
        Ok(c)
    }

    /// Where `entry`'s file is on this machine (its relative path under the root).
    pub fn path_of(&self, entry: &CatalogEntry) -> PathBuf {
        let p = Path::new(&entry.rel_path);
        if p.is_absolute() {
            p.to_path_buf()
        } else {
            self.root.join(p)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scan_is_sorted_stable_and_sourced() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir_all(dir.path().join("ycb/a")).unwrap();
        std::fs::write(dir.path().join("ycb/a/mug.obj"), "v 0 0 0").unwrap();
        std::fs::write(dir.path().join("top.STL"), "x").unwrap();
        std::fs::write(dir.path().join("notes.txt"), "x").unwrap();
        let c = Catalog::scan(dir.path()).unwrap();
        assert_eq!(c.len(), 2);
        let mug = c.iter().find(|e| e.rel_path == "ycb/a/mug.obj").unwrap();
        assert_eq!(mug.source, "ycb");
        assert_eq!(mug.object_id, object_id("ycb/a/mug.obj"));
        let all: Vec<CatalogEntry> = c.iter().collect();
        assert!(all.windows(2).all(|w| w[0].object_id <= w[1].object_id));
        assert_eq!(
            c.find(&mug.object_id).map(|i| c.entry(i)),
            Some(mug.clone())
        );
        assert_eq!(c.find(&mug.object_id.to_uppercase()), None);
        // Same content elsewhere: same digest and ids.
        let other = tempfile::tempdir().unwrap();
        std::fs::create_dir_all(other.path().join("ycb/a")).unwrap();
        std::fs::write(other.path().join("ycb/a/mug.obj"), "v 0 0 0").unwrap();
        std::fs::write(other.path().join("top.STL"), "x").unwrap();
        assert_eq!(Catalog::scan(other.path()).unwrap().digest(), c.digest());
    }

    #[test]
    fn list_file_errors_name_the_line() {
        let dir = tempfile::tempdir().unwrap();
        let list = dir.path().join("list.txt");
        std::fs::write(&list, "# meshes\na/b.obj\n\nc.ply\n").unwrap();
        let c = Catalog::from_list(&list).unwrap();
        assert_eq!(c.len(), 2);
        std::fs::write(&list, "a/b.obj\nreadme.md\n").unwrap();
        let e = Catalog::from_list(&list).unwrap_err().to_string();
        assert!(e.contains("line 2"), "{e}");
        assert!(Catalog::scan(&dir.path().join("missing")).is_err());
        for bad in ["/etc/x.obj", "../x.obj", "a/../../x.obj"] {
            std::fs::write(&list, format!("{bad}\n")).unwrap();
            let e = Catalog::from_list(&list).unwrap_err().to_string();
            assert!(e.contains("leaves the list's folder"), "{e}");
        }
    }

    #[test]
    fn one_mesh_named_several_ways_is_one_entry_with_one_id() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir_all(dir.path().join("sub")).unwrap();
        std::fs::write(dir.path().join("a.obj"), "v 0 0 0").unwrap();
        std::fs::write(dir.path().join("sub/b.obj"), "v 1 1 1").unwrap();
        // A symlink in another folder, to a mesh whose own name is not listed: kept once, under
        // the name the list gives it.
        std::os::unix::fs::symlink(dir.path().join("sub/b.obj"), dir.path().join("link.obj"))
            .unwrap();
        let list = dir.path().join("list.txt");
        std::fs::write(&list, "a.obj\n./a.obj\n.//a.obj\nlink.obj\nsub/./b.obj\n").unwrap();
        let c = Catalog::from_list(&list).unwrap();
        let paths: Vec<String> = c.iter().map(|e| e.rel_path).collect();
        let mut sorted = paths.clone();
        sorted.sort();
        assert_eq!(sorted, ["a.obj", "sub/b.obj"], "{c:?}");
        let a = c.iter().find(|e| e.rel_path == "a.obj").unwrap();
        assert_eq!(a.object_id, object_id("a.obj"));
        // The scan agrees: the same ids, the link merged into its target.
        std::fs::remove_file(&list).unwrap();
        let scanned = Catalog::scan(dir.path()).unwrap();
        assert_eq!(
            scanned.iter().collect::<Vec<_>>(),
            c.iter().collect::<Vec<_>>()
        );
        // A link to a file that is itself no mesh by name is its only entry, and stays.
        std::fs::write(dir.path().join("data.bin"), "v 2 2 2").unwrap();
        std::os::unix::fs::symlink(dir.path().join("data.bin"), dir.path().join("d.obj")).unwrap();
        assert_eq!(Catalog::scan(dir.path()).unwrap().len(), 3);
    }

    #[test]
    fn symlinks_out_of_the_root_are_refused_and_inside_kept() {
        let outside = tempfile::tempdir().unwrap();
        std::fs::write(outside.path().join("secret.obj"), "v 0 0 0").unwrap();
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("real.obj"), "v 1 1 1").unwrap();
        std::os::unix::fs::symlink(dir.path().join("real.obj"), dir.path().join("alias.obj"))
            .unwrap();
        let c = Catalog::scan(dir.path()).unwrap();
        // A symlink to a mesh of the root is that mesh: one entry, under the file's own name.
        assert_eq!(c.len(), 1, "{c:?}");
        assert_eq!(c.entry(0).rel_path, "real.obj");
        assert_eq!(c.entry(0).bytes, 7);
        std::os::unix::fs::symlink(
            outside.path().join("secret.obj"),
            dir.path().join("leak.obj"),
        )
        .unwrap();
        let e = Catalog::scan(dir.path()).unwrap_err().to_string();
        assert!(
            e.contains("leak.obj") && e.contains("outside the catalog root"),
            "{e}"
        );
        let list = dir.path().join("list.txt");
        std::fs::write(&list, "alias.obj\nreal.obj\n").unwrap();
        let c = Catalog::from_list(&list).unwrap();
        assert_eq!(c.len(), 1, "{c:?}");
        assert_eq!(c.entry(0).rel_path, "real.obj");
        std::fs::write(&list, "real.obj\nleak.obj\n").unwrap();
        let e = Catalog::from_list(&list).unwrap_err().to_string();
        assert!(e.contains("line 2") && e.contains("outside"), "{e}");
    }
}
