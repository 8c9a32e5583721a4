//! A catalog from a list file, read as a stream so that ten million lines open in bounded
//! memory: the catalog's own columns, one entry per folder met, and the few lines that are
//! symlinks.

use crate::catalog::{id_number, io, is_mesh, keep_under, rel_string, source_of, Catalog, Columns};
use crate::error::CoordinatorError;
use sha2::{Digest, Sha256};
use std::collections::HashMap;
use std::io::BufRead;
use std::path::{Path, PathBuf};

/// Where a listed folder resolves, found once per folder (a list names far fewer folders than
/// files, and resolving every line's path walks each of its components).
enum Folder {
    /// It does not exist: nor do the files listed in it, which fail when read.
    Missing,
    /// Under the root; `own` when it is where its name says (no symlink on the way).
    Inside { real: PathBuf, own: bool },
}

/// A line naming a mesh by another path than its own (a symlink, or a folder reached through
/// one): it may be a second name of a listed mesh.
struct Alias {
    rel: String,
    /// What it resolves to, relative to the root.
    real_rel: String,
    bytes: u64,
}

/// Meshes listed between two progress lines in the log.
const PROGRESS_LINES: usize = 1_000_000;

/// A list file's catalog and the SHA-256 of the file's bytes (what a cached copy of the
/// catalog is checked by).
pub fn read_list(list: &Path) -> Result<(Catalog, [u8; 32]), CoordinatorError> {
    let file = std::fs::File::open(list).map_err(|e| io(list, e))?;
    let mut reader = std::io::BufReader::with_capacity(1 << 20, file);
    let base = list
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."))
        .to_path_buf();
    let real_base = base.canonicalize().map_err(|e| io(&base, e))?;
    let root_name = real_base
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "meshes".into());
    let bad = |n: usize, reason: String| CoordinatorError::Catalog {
        path: list.display().to_string(),
        reason: format!("line {n}: {reason}"),
    };
    let mut hash = Sha256::new();
    let mut columns = Columns::default();
    let mut folders: HashMap<String, Folder> = HashMap::new();
    let mut aliases: Vec<Alias> = Vec::new();
    let mut raw = Vec::new();
    let mut n = 0;
    let mut batch: Vec<Listed> = Vec::with_capacity(STAT_BATCH);
    loop {
        raw.clear();
        let end = reader
            .read_until(b'\n', &mut raw)
            .map_err(|e| io(list, e))?
            == 0;
        if !end {
            n += 1;
            hash.update(&raw);
            let line = std::str::from_utf8(&raw)
                .map_err(|_| bad(n, "not UTF-8 text".into()))?
                .trim();
            if !(line.is_empty() || line.starts_with('#')) {
                batch.push(listed(
                    line,
                    n,
                    &bad,
                    &base,
                    &real_base,
                    &mut folders,
                    list,
                )?);
            }
            if n % PROGRESS_LINES == 0 {
                tracing::info!(lines = n, list = %list.display(), "catalog: reading the list");
            }
        }
        if batch.len() == STAT_BATCH || (end && !batch.is_empty()) {
            let metas = stat_all(&batch);
            for (l, meta) in batch.drain(..).zip(metas) {
                place(
                    l,
                    meta,
                    &real_base,
                    &root_name,
                    list,
                    &mut columns,
                    &mut aliases,
                )?;
            }
        }
        if end {
            break;
        }
    }
    merge_list_aliases(&mut columns, aliases, &root_name);
    Ok((columns.finish(&base), hash.finalize().into()))
}

/// Lines whose files are looked at together: the stats of a batch are spread over the
/// machine's cores (ten million stats, one after the other, were most of a list's time).
const STAT_BATCH: usize = 1 << 16;

/// A listed mesh, checked, with where it is to be looked at.
struct Listed {
    n: usize,
    rel: String,
    /// The file as it resolves through its folder, and whether the folder is its own (no
    /// symlink on the way); `None` when the folder is missing.
    at: Option<(PathBuf, bool)>,
}

/// Line `n` checked and its folder resolved (once per folder).
fn listed(
    line: &str,
    n: usize,
    bad: &impl Fn(usize, String) -> CoordinatorError,
    base: &Path,
    real_base: &Path,
    folders: &mut HashMap<String, Folder>,
    list: &Path,
) -> Result<Listed, CoordinatorError> {
    let path = Path::new(line);
    if !is_mesh(path) {
        return Err(bad(n, format!("{line:?} is not a mesh file name")));
    }
    if path.is_absolute()
        || path
            .components()
            .any(|c| matches!(c, std::path::Component::ParentDir))
    {
        return Err(bad(
            n,
            format!("{line:?} leaves the list's folder (paths are relative to it)"),
        ));
    }
    let rel = rel_string(path);
    let (folder_rel, name) = rel.rsplit_once('/').unwrap_or(("", rel.as_str()));
    if !folders.contains_key(folder_rel) {
        let shown = format!("{} line {n}", list.display());
        let folder = match keep_under(real_base, &base.join(folder_rel), &shown)? {
            None => Folder::Missing,
            Some(real) => {
                let own = real == real_base.join(folder_rel);
                Folder::Inside { real, own }
            }
        };
        folders.insert(folder_rel.to_string(), folder);
    }
    let at = match &folders[folder_rel] {
        Folder::Missing => None,
        Folder::Inside { real, own } => Some((real.join(name), *own)),
    };
    Ok(Listed { n, rel, at })
}

/// `symlink_metadata` of every file of `batch`, in order, on all cores.
fn stat_all(batch: &[Listed]) -> Vec<Option<std::io::Result<std::fs::Metadata>>> {
    let stat = |l: &Listed| l.at.as_ref().map(|(at, _)| std::fs::symlink_metadata(at));
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    if threads == 1 || batch.len() < 1024 {
        return batch.iter().map(stat).collect();
    }
    let chunk = batch.len().div_ceil(threads);
    std::thread::scope(|s| {
        let parts: Vec<_> = batch
            .chunks(chunk)
            .map(|c| (c, s.spawn(move || c.iter().map(stat).collect::<Vec<_>>())))
            .collect();
        parts
            .into_iter()
            // A stat does not panic; were a thread to, its chunk is looked at again here.
            .flat_map(|(c, p)| p.join().unwrap_or_else(|_| c.iter().map(stat).collect()))
            .collect()
    })
}

/// Puts the listed mesh `l`, whose file is as `meta` says, in the catalog, or among the
/// aliases when it names a file by another path.
fn place(
    l: Listed,
    meta: Option<std::io::Result<std::fs::Metadata>>,
    real_base: &Path,
    root_name: &str,
    list: &Path,
    columns: &mut Columns,
    aliases: &mut Vec<Alias>,
) -> Result<(), CoordinatorError> {
    let Listed { n, rel, at } = l;
    let (Some((at, own_folder)), Some(meta)) = (at, meta) else {
        // A missing folder: nor do its files exist, which fail when read.
        columns.push(&rel, source_of(&rel, root_name), 0);
        return Ok(());
    };
    match meta {
        // Left to fail when it is read, as a missing file is.
        Err(_) => columns.push(&rel, source_of(&rel, root_name), 0),
        Ok(meta) if meta.file_type().is_symlink() => {
            let shown = format!("{} line {n}", list.display());
            match keep_under(real_base, &at, &shown)? {
                // A dangling link: read as missing.
                None => columns.push(&rel, source_of(&rel, root_name), 0),
                Some(real) => {
                    let bytes = std::fs::metadata(&real).map(|m| m.len()).unwrap_or(0);
                    aliases.push(Alias {
                        real_rel: relative(&real, real_base),
                        rel,
                        bytes,
                    });
                }
            }
        }
        Ok(meta) if own_folder => columns.push(&rel, source_of(&rel, root_name), meta.len()),
        Ok(meta) => aliases.push(Alias {
            real_rel: relative(&at, real_base),
            rel,
            bytes: meta.len(),
        }),
    }
    Ok(())
}

/// `real`'s path under `real_base` (which it is known to be under), as the catalog writes it.
fn relative(real: &Path, real_base: &Path) -> String {
    rel_string(real.strip_prefix(real_base).unwrap_or(real))
}

/// One entry per file, as a scan makes it: a line naming a listed mesh by another path is
/// dropped, and of several such lines naming one unlisted file the first by path is kept.
fn merge_list_aliases(columns: &mut Columns, mut aliases: Vec<Alias>, root_name: &str) {
    if aliases.is_empty() {
        return;
    }
    let listed = columns.ids_sorted();
    aliases.sort_by(|a, b| a.rel.cmp(&b.rel));
    let mut kept: HashMap<String, String> = HashMap::new();
    for a in aliases {
        let target_listed = listed.binary_search(&id_number(&a.real_rel)).is_ok();
        let mesh = if target_listed {
            Some(a.real_rel.clone())
        } else {
            kept.get(&a.real_rel).cloned()
        };
        if let Some(mesh) = mesh {
            if mesh != a.rel {
                tracing::info!(
                    alias = %a.rel,
                    mesh = %mesh,
                    "catalog: {} names the same file as {}: listed once, as {}",
                    a.rel,
                    mesh,
                    mesh
                );
            }
            continue;
        }
        columns.push(&a.rel, source_of(&a.rel, root_name), a.bytes);
        kept.insert(a.real_rel, a.rel);
    }
}

impl Catalog {
    /// A list file: one mesh path per line, relative to the list file's folder and resolving
    /// (through symlinks too) to a path under it; blank lines and `#` comments are ignored.
    pub fn from_list(list: &Path) -> Result<Catalog, CoordinatorError> {
        read_list(list).map(|(catalog, _)| catalog)
    }
}
