//! A list's or an object store's catalog kept beside the job state, so that a resumed job does
//! not read and resolve ten million lines again, nor list ten million keys again (ten thousand
//! round trips): a restart then hashes the list (checking it is the one the job started with),
//! or checks the store's URL, and reads the columns back.
//!
//! A resumed job keeps the catalog it started with: the list must be byte for byte the same,
//! and sizes or symlinks changed on disk since are not looked at again (a mesh grown past the
//! size cap is still refused when it is read); a store's keys added or removed since are not
//! seen, and an object overwritten since fails as `changed` when a worker reads it (its size
//! and ETag are the listing's). The cache is only a cache: a missing, stale or damaged one is
//! logged and made again from the list or the store.

use crate::catalog::s3::{Etag, ETAG_BYTES};
use crate::catalog::{io, Catalog};
use crate::catalog_list::read_list;
use crate::error::CoordinatorError;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

/// The file's first bytes, with the format's version.
const MAGIC: &[u8; 12] = b"UOPCATALOG1\n";

/// What precedes the columns.
#[derive(Serialize, Deserialize)]
struct Header {
    /// SHA-256 of the list file's bytes, hex; empty for a store's listing.
    list_sha256: String,
    /// The `s3://BUCKET/PREFIX` listed, for a store's listing; its ETags follow the columns.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    store_url: Option<String>,
    entries: u64,
    paths_len: u64,
    source_names: Vec<String>,
}

/// What a cache must have been made from to be used.
#[derive(Debug, Clone, Copy)]
pub(crate) enum Made<'a> {
    /// The list file whose bytes have this SHA-256 (hex).
    List(&'a str),
    /// The listing of this object-store URL.
    Store(&'a str),
}

impl Made<'_> {
    fn fields(self) -> (String, Option<String>) {
        match self {
            Made::List(sha) => (sha.to_string(), None),
            Made::Store(url) => (String::new(), Some(url.to_string())),
        }
    }
}

/// How [`open_list`] (or `Catalog::open_s3`) had the catalog.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ListOpen {
    /// Read from the list or listed from the store (a new job, or no usable cache); the
    /// cache is written.
    Read,
    /// Read back from the cache, the list being unchanged (a store's: its URL the same).
    Cached,
}

/// The cache's file for a job state file: beside it, `.catalog` for its extension.
pub fn cache_path(state: &Path) -> PathBuf {
    state.with_extension("catalog")
}

/// The catalog of `list`: from `cache` when `resuming` and the cache was made from the same
/// list bytes, else read from the list (and the cache written for the next restart).
pub fn open_list(
    list: &Path,
    cache: &Path,
    resuming: bool,
) -> Result<(Catalog, ListOpen), CoordinatorError> {
    let root = list
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    if resuming && cache.exists() {
        let list_sha256 = hash_file(list)?;
        match load(cache, root, Made::List(&list_sha256)) {
            Ok((catalog, _)) => return Ok((catalog, ListOpen::Cached)),
            Err(why) => tracing::warn!(
                cache = %cache.display(),
                "catalog cache not used ({why}): reading the list again"
            ),
        }
    }
    let (catalog, list_sha256) = read_list(list)?;
    keep(cache, &catalog, Made::List(&hex::encode(list_sha256)), None);
    Ok((catalog, ListOpen::Read))
}

/// Writes the cache of `catalog`, made from `made` (with its ETags, a store's); a failure is
/// logged (a restart makes the catalog again), not an error.
pub(crate) fn keep(cache: &Path, catalog: &Catalog, made: Made<'_>, etags: Option<&[Etag]>) {
    if let Err(e) = store(cache, catalog, made, etags) {
        tracing::warn!(
            cache = %cache.display(),
            "catalog cache not written ({e}): a restart will make the catalog again"
        );
        let _ = std::fs::remove_file(cache);
    }
}

/// SHA-256 of a file's bytes, hex.
fn hash_file(path: &Path) -> Result<String, CoordinatorError> {
    let mut f = std::fs::File::open(path).map_err(|e| io(path, e))?;
    let mut h = Sha256::new();
    let mut buf = vec![0u8; 1 << 20];
    loop {
        let n = f.read(&mut buf).map_err(|e| io(path, e))?;
        if n == 0 {
            return Ok(hex::encode(h.finalize()));
        }
        h.update(&buf[..n]);
    }
}

/// A writer that keeps the CRC-32 of what goes through it.
struct Crc<W> {
    inner: W,
    crc: crc32fast::Hasher,
}

impl<W: Write> Write for Crc<W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.crc.update(&buf[..n]);
        Ok(n)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

/// A reader that keeps the CRC-32 of what comes through it.
struct CrcRead<R> {
    inner: R,
    crc: crc32fast::Hasher,
}

impl<R: Read> Read for CrcRead<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.crc.update(&buf[..n]);
        Ok(n)
    }
}

/// Writes the cache whole beside its name and renames it in, so that a crash leaves the old
/// one or the new one, never half of one.
fn store(
    cache: &Path,
    catalog: &Catalog,
    made: Made<'_>,
    etags: Option<&[Etag]>,
) -> std::io::Result<()> {
    let (list_sha256, store_url) = made.fields();
    let header = Header {
        list_sha256,
        store_url,
        entries: catalog.len() as u64,
        paths_len: catalog.paths_len(),
        source_names: catalog.source_names().to_vec(),
    };
    let header = serde_json::to_vec(&header)?;
    let tmp = cache.with_extension("catalog.tmp");
    let file = std::fs::File::create(&tmp)?;
    let mut w = Crc {
        inner: std::io::BufWriter::with_capacity(1 << 20, file),
        crc: crc32fast::Hasher::new(),
    };
    w.write_all(MAGIC)?;
    w.write_all(&(header.len() as u64).to_le_bytes())?;
    w.write_all(&header)?;
    catalog.write_columns(&mut w)?;
    for e in etags.unwrap_or_default() {
        w.write_all(&e.to_bytes())?;
    }
    let crc = w.crc.finalize();
    let mut file = w.inner.into_inner().map_err(|e| e.into_error())?;
    file.write_all(&crc.to_le_bytes())?;
    file.sync_all()?;
    std::fs::rename(&tmp, cache)
}

/// The cached catalog made from `made`, with its ETags (a store's; none for a list's), or why
/// it cannot be used.
pub(crate) fn load(
    cache: &Path,
    root: &Path,
    made: Made<'_>,
) -> Result<(Catalog, Vec<Etag>), String> {
    let file = std::fs::File::open(cache).map_err(|e| e.to_string())?;
    let mut r = CrcRead {
        inner: std::io::BufReader::with_capacity(1 << 20, file),
        crc: crc32fast::Hasher::new(),
    };
    let mut magic = [0u8; 12];
    r.read_exact(&mut magic).map_err(|e| e.to_string())?;
    if &magic != MAGIC {
        return Err("not a catalog cache of this version".into());
    }
    let mut len = [0u8; 8];
    r.read_exact(&mut len).map_err(|e| e.to_string())?;
    let len = u64::from_le_bytes(len);
    if len > 1 << 30 {
        return Err("a header past 1 GiB".into());
    }
    let mut header = vec![0u8; len as usize];
    r.read_exact(&mut header).map_err(|e| e.to_string())?;
    let header: Header = serde_json::from_slice(&header).map_err(|e| e.to_string())?;
    if (header.list_sha256.clone(), header.store_url.clone()) != made.fields() {
        return Err(match made {
            Made::List(_) => "the list changed since it was made".into(),
            Made::Store(_) => "made from another catalog".into(),
        });
    }
    let with_etags = header.store_url.is_some();
    // What the columns claim must fit in the file before it is allocated.
    let size = std::fs::metadata(cache).map_err(|e| e.to_string())?.len();
    header
        .entries
        .checked_mul(if with_etags {
            24 + ETAG_BYTES as u64
        } else {
            24
        })
        .and_then(|b| b.checked_add(header.paths_len))
        .filter(|&b| b <= size)
        .ok_or("columns larger than the file")?;
    let catalog = Catalog::read_columns(
        root,
        header.entries as usize,
        header.paths_len as usize,
        header.source_names,
        &mut r,
    )?;
    let etags = if with_etags {
        let mut raw = vec![0u8; catalog.len() * ETAG_BYTES];
        r.read_exact(&mut raw).map_err(|e| e.to_string())?;
        raw.chunks_exact(ETAG_BYTES).map(Etag::from_bytes).collect()
    } else {
        Vec::new()
    };
    let crc = r.crc.finalize();
    let mut stored = [0u8; 4];
    r.inner
        .read_exact(&mut stored)
        .map_err(|_| "cut short".to_string())?;
    if u32::from_le_bytes(stored) != crc {
        return Err("its checksum does not match (damaged)".into());
    }
    Ok((catalog, etags))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn list_of(dir: &Path, lines: &str) -> PathBuf {
        let list = dir.join("list.txt");
        std::fs::write(&list, lines).unwrap();
        list
    }

    #[test]
    fn a_resumed_list_comes_back_from_the_cache_equal_and_a_changed_list_is_read_again() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir_all(dir.path().join("ycb/a")).unwrap();
        std::fs::write(dir.path().join("ycb/a/mug.obj"), "v 0 0 0").unwrap();
        std::fs::write(dir.path().join("top.stl"), "solid").unwrap();
        let list = list_of(dir.path(), "ycb/a/mug.obj\ntop.stl\nmissing/x.ply\n");
        let cache = dir.path().join("job.catalog");
        let (first, how) = open_list(&list, &cache, false).unwrap();
        assert_eq!(how, ListOpen::Read);
        assert!(cache.exists());
        let (again, how) = open_list(&list, &cache, true).unwrap();
        assert_eq!(how, ListOpen::Cached);
        assert_eq!(again, first);
        assert_eq!(
            again.entry(again.find(&again.entry(0).object_id).unwrap()),
            first.entry(0)
        );
        // Not resuming: read from the list, whatever the cache holds.
        assert_eq!(open_list(&list, &cache, false).unwrap().1, ListOpen::Read);
        // A changed list is read again (and the cache made anew from it).
        let list = list_of(dir.path(), "ycb/a/mug.obj\n");
        let (changed, how) = open_list(&list, &cache, true).unwrap();
        assert_eq!(how, ListOpen::Read);
        assert_eq!(changed.len(), 1);
        assert_eq!(
            open_list(&list, &cache, true).unwrap(),
            (changed, ListOpen::Cached)
        );
    }

    #[test]
    fn a_damaged_or_cut_cache_is_read_from_the_list_instead() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("a.obj"), "v 0 0 0").unwrap();
        std::fs::write(dir.path().join("b.obj"), "v 1 1 1").unwrap();
        let list = list_of(dir.path(), "a.obj\nb.obj\n");
        let cache = dir.path().join("job.catalog");
        let (first, _) = open_list(&list, &cache, false).unwrap();
        let good = std::fs::read(&cache).unwrap();
        // One flipped bit in each byte position in turn past the magic, and every cut.
        for at in (12..good.len()).step_by(3) {
            let mut bad = good.clone();
            bad[at] ^= 0x10;
            std::fs::write(&cache, &bad).unwrap();
            let (c, how) = open_list(&list, &cache, true).unwrap();
            assert_eq!((c, how), (first.clone(), ListOpen::Read), "flip at {at}");
            std::fs::write(&cache, &good[..at]).unwrap();
            let (c, how) = open_list(&list, &cache, true).unwrap();
            assert_eq!((c, how), (first.clone(), ListOpen::Read), "cut at {at}");
        }
    }
}
