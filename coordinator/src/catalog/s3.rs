//! A catalog listed from an object store (`s3://BUCKET/PREFIX`), so that workers read the
//! meshes from there themselves and the coordinator never carries their bytes.
//!
//! The prefix is listed page by page (object_store's list stream, one `ListObjectsV2` page of
//! up to 1,000 keys at a time), each object pushed straight into the catalog's columns as it
//! comes: its relative path into the path arena, its size, and its ETag as 20 bytes of a
//! fixed-size column. No per-object string outlives its page, so a prefix of ten million meshes
//! costs what a list file of the same paths does, plus 20 bytes a mesh.
//!
//! The relative path of `s3://BUCKET/PREFIX/a/b.obj` is `a/b.obj`, so the same meshes under a
//! prefix and in a directory get the same object ids; the source of a mesh at the top of the
//! prefix is the prefix's last folder (a directory's is its name), so a prefix ending in the
//! directory's name gives byte-identical shards.
//!
//! The coordinator holds the credentials (the usual `AWS_*` settings). A lease carries, per
//! object, a GET URL it presigns ([`StoreCatalog::sign_get`]) to expire a little after the
//! lease's deadline, with the size and ETag listed here for the worker to check.

use super::{is_mesh, permuted, source_of, Catalog, Columns};
use crate::catalog_cache::{self, ListOpen, Made};
use crate::error::CoordinatorError;
use object_store::aws::{AmazonS3, AmazonS3Builder};
use object_store::path::Path as StorePath;
use object_store::signer::Signer;
use object_store::ObjectStore;
use std::path::Path;
use std::sync::Arc;
use std::time::Duration;
use tokio_stream::StreamExt;

/// An object's ETag as the store listed it, in 20 bytes: the MD5 an S3 ETag spells in hex,
/// and the part count of a multipart upload's (`"<md5 of the parts' MD5s>-N"`), 0 for a plain
/// one (the MD5 of the object's bytes).
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct Etag {
    md5: [u8; 16],
    parts: u32,
}

/// `parts` of an object the store gave no ETag of the S3 form for (an S3-compatible server's
/// own): its size alone is checked.
const NO_ETAG: u32 = u32::MAX;

/// An [`Etag`]'s bytes in a catalog cache.
pub(crate) const ETAG_BYTES: usize = 20;

impl std::fmt::Debug for Etag {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.quoted())
    }
}

impl Etag {
    /// An S3 ETag (`"9e107d9d372bb6826bd81d3542a419d6"` or `"…-3"`, quotes optional); `None`
    /// for any other form.
    pub fn parse(text: &str) -> Option<Etag> {
        let t = text.trim_matches('"');
        let (hex_part, parts) = match t.split_once('-') {
            Some((h, n)) => (h, n.parse::<u32>().ok().filter(|&n| n > 0 && n < NO_ETAG)?),
            None => (t, 0),
        };
        let mut md5 = [0u8; 16];
        hex::decode_to_slice(hex_part, &mut md5).ok()?;
        Some(Etag { md5, parts })
    }

    /// Its bytes in a catalog cache: the MD5, then the part count (little-endian).
    pub(crate) fn to_bytes(self) -> [u8; ETAG_BYTES] {
        let mut b = [0u8; ETAG_BYTES];
        b[..16].copy_from_slice(&self.md5);
        b[16..].copy_from_slice(&self.parts.to_le_bytes());
        b
    }

    /// The ETag of [`Etag::to_bytes`]'s bytes (`b` is [`ETAG_BYTES`] long).
    pub(crate) fn from_bytes(b: &[u8]) -> Etag {
        let mut md5 = [0u8; 16];
        md5.copy_from_slice(&b[..16]);
        let mut parts = [0u8; 4];
        parts.copy_from_slice(&b[16..ETAG_BYTES]);
        Etag {
            md5,
            parts: u32::from_le_bytes(parts),
        }
    }

    /// Whether it is the MD5 of the object's bytes (not a multipart upload's).
    pub fn is_md5(&self) -> bool {
        self.parts == 0
    }

    /// The ETag as the store sends it, quoted: what a worker checks, or sends as If-Match.
    pub fn quoted(&self) -> String {
        let hex = hex::encode(self.md5);
        if self.parts == 0 {
            format!("\"{hex}\"")
        } else {
            format!("\"{hex}-{}\"", self.parts)
        }
    }
}

/// Where an object-store catalog lives, the signer of its URLs, and its objects' ETags.
pub struct StoreCatalog {
    url: String,
    prefix: String,
    store: Arc<AmazonS3>,
    /// In catalog order; `parts == NO_ETAG` where the store gave none of the S3 form.
    etags: Vec<Etag>,
}

impl std::fmt::Debug for StoreCatalog {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("StoreCatalog")
            .field("url", &self.url)
            .field("objects", &self.etags.len())
            .finish_non_exhaustive()
    }
}

// The signer holds no state a catalog's content depends on.
impl PartialEq for StoreCatalog {
    fn eq(&self, other: &Self) -> bool {
        self.url == other.url && self.etags == other.etags
    }
}
impl Eq for StoreCatalog {}

impl StoreCatalog {
    /// The catalog's URL, `s3://BUCKET/PREFIX`.
    pub fn url(&self) -> &str {
        &self.url
    }

    /// The ETag of catalog entry `i`, when the store gave one of the S3 form.
    pub fn etag(&self, i: usize) -> Option<Etag> {
        self.etags.get(i).copied().filter(|e| e.parts != NO_ETAG)
    }

    /// The object's key: the prefix, then the relative path.
    fn key(&self, rel_path: &str) -> StorePath {
        let key = if self.prefix.is_empty() {
            rel_path.to_string()
        } else {
            format!("{}/{rel_path}", self.prefix)
        };
        // As the listing parsed it, so the URL names the very key listed.
        StorePath::parse(&key).unwrap_or_else(|_| StorePath::from(key))
    }

    /// A presigned GET URL of the mesh at `rel_path`, valid for `expires_in`. Signing is local
    /// (no request to the store); only the coordinator's credentials are needed.
    pub async fn sign_get(
        &self,
        rel_path: &str,
        expires_in: Duration,
    ) -> Result<String, CoordinatorError> {
        self.store
            .signed_url(
                object_store::signer::Method::GET,
                &self.key(rel_path),
                expires_in,
            )
            .await
            .map(String::from)
            .map_err(|e| CoordinatorError::Catalog {
                path: format!("{}/{rel_path}", self.url),
                reason: format!("cannot sign a URL: {e}"),
            })
    }
}

/// The bucket and prefix of `s3://BUCKET/PREFIX` (the prefix without leading or trailing
/// `/`), or `None` for anything else.
pub fn parse_url(url: &str) -> Option<(&str, &str)> {
    let rest = url.strip_prefix("s3://")?;
    let (bucket, prefix) = rest.split_once('/').unwrap_or((rest, ""));
    (!bucket.is_empty()).then(|| (bucket, prefix.trim_matches('/')))
}

/// The store of `s3://BUCKET/…` from `AWS_*` settings given as `(name, value)` pairs (as
/// `AmazonS3Builder::from_env` reads them: `AWS_ENDPOINT_URL` for an S3-compatible server,
/// `AWS_ALLOW_HTTP=true` for a plain-HTTP one); other names are ignored.
pub fn store_for(
    url: &str,
    vars: impl IntoIterator<Item = (String, String)>,
) -> Result<AmazonS3, CoordinatorError> {
    let bad = |reason: String| CoordinatorError::Catalog {
        path: url.to_string(),
        reason,
    };
    let (bucket, _) = parse_url(url).ok_or_else(|| bad("not an s3://BUCKET/PREFIX URL".into()))?;
    let mut builder = AmazonS3Builder::new();
    let mut credentials = false;
    for (key, value) in vars {
        if key.starts_with("AWS_") {
            credentials |= CREDENTIAL_VARS.contains(&key.as_str());
            if let Ok(k) = key.to_ascii_lowercase().parse() {
                builder = builder.with_config(k, value);
            }
        }
    }
    if !credentials {
        // Not an error: on EC2 or ECS the instance's role answers. Elsewhere the listing will
        // fail, and this says why first.
        tracing::warn!(
            "{url}: no AWS_ACCESS_KEY_ID (nor a web identity or container credentials setting) \
             in the environment: trying the instance's metadata service for credentials"
        );
    }
    // An unreachable or wrong endpoint is said within half a minute, not after object_store's
    // default of three minutes of retries.
    let retry = object_store::RetryConfig {
        max_retries: 3,
        retry_timeout: Duration::from_secs(30),
        ..Default::default()
    };
    builder
        .with_bucket_name(bucket)
        .with_retry(retry)
        .build()
        .map_err(|e| bad(e.to_string()))
}

/// The store of `url` with the `AWS_*` settings of this process's environment.
fn env_store(url: &str) -> Result<AmazonS3, CoordinatorError> {
    let vars = std::env::vars_os()
        .filter_map(|(k, v)| Some((k.into_string().ok()?, v.into_string().ok()?)));
    store_for(url, vars)
}

/// The settings any of which gives object_store credentials without the metadata service.
const CREDENTIAL_VARS: [&str; 4] = [
    "AWS_ACCESS_KEY_ID",
    "AWS_WEB_IDENTITY_TOKEN_FILE",
    "AWS_CONTAINER_CREDENTIALS_RELATIVE_URI",
    "AWS_CONTAINER_CREDENTIALS_FULL_URI",
];

/// Whether `url` names an object-store catalog rather than a directory.
pub fn is_store_url(url: &str) -> bool {
    url.starts_with("s3://")
}

impl Catalog {
    /// The object store this catalog was listed from, if it was ([`Catalog::list_store`]).
    pub fn store(&self) -> Option<&Arc<StoreCatalog>> {
        self.store.as_ref()
    }

    /// Lists `s3://BUCKET/PREFIX` with the `AWS_*` settings of this process's environment.
    pub async fn list_s3(url: &str) -> Result<Catalog, CoordinatorError> {
        Self::list_store(url, Arc::new(env_store(url)?)).await
    }

    /// The catalog of `s3://BUCKET/PREFIX` for a job whose state is beside `cache`: when
    /// `resuming`, the listing the job started with, read back from `cache` (see
    /// `catalog_cache`: keys added or removed since are not seen); else, or without a usable
    /// cache, listed from the store with the `AWS_*` settings of this process's environment,
    /// and the cache written for the next restart.
    pub async fn open_s3(
        url: &str,
        cache: &Path,
        resuming: bool,
    ) -> Result<(Catalog, ListOpen), CoordinatorError> {
        Self::open_store(url, Arc::new(env_store(url)?), cache, resuming).await
    }

    /// [`Catalog::open_s3`] with the store given.
    pub async fn open_store(
        url: &str,
        store: Arc<AmazonS3>,
        cache: &Path,
        resuming: bool,
    ) -> Result<(Catalog, ListOpen), CoordinatorError> {
        if resuming && cache.exists() {
            match catalog_cache::load(cache, Path::new(url), Made::Store(url)) {
                // A store's cache (its URL matched) has an ETag an entry.
                Ok((mut c, etags)) => {
                    let (_, prefix) = parse_url(url).unwrap_or_default();
                    c.store = Some(Arc::new(StoreCatalog {
                        url: url.to_string(),
                        prefix: prefix.to_string(),
                        store,
                        etags,
                    }));
                    return Ok((c, ListOpen::Cached));
                }
                Err(why) => tracing::warn!(
                    cache = %cache.display(),
                    "catalog cache not used ({why}): listing {url} again"
                ),
            }
        }
        let c = Self::list_store(url, store).await?;
        let etags = c.store.as_ref().map(|s| s.etags.as_slice());
        catalog_cache::keep(cache, &c, Made::Store(url), etags);
        Ok((c, ListOpen::Read))
    }

    /// Every mesh under the prefix of `url` in `store` (its bucket), listed page by page;
    /// keys that are not mesh file names are skipped (counted in the log).
    pub async fn list_store(url: &str, store: Arc<AmazonS3>) -> Result<Catalog, CoordinatorError> {
        let bad = |reason: String| CoordinatorError::Catalog {
            path: url.to_string(),
            reason,
        };
        let (bucket, prefix) =
            parse_url(url).ok_or_else(|| bad("not an s3://BUCKET/PREFIX URL".into()))?;
        // A directory's source for its top-level meshes is its own name: the prefix's last
        // folder plays that part, so the same meshes give the same sources.
        let root_name = prefix
            .rsplit('/')
            .next()
            .filter(|n| !n.is_empty())
            .unwrap_or(bucket);
        let started = std::time::Instant::now();
        let mut columns = Columns::default();
        let mut etags: Vec<Etag> = Vec::new();
        let (mut skipped, mut without_etag) = (0u64, 0u64);
        let listed_prefix = (!prefix.is_empty()).then(|| StorePath::from(prefix));
        // One ListObjectsV2 page in flight at a time; each key goes into the columns and is
        // dropped with its page.
        let mut pages = store.list(listed_prefix.as_ref());
        while let Some(meta) = pages.next().await {
            let meta = meta.map_err(|e| bad(listing_failed(&e)))?;
            let key = meta.location.as_ref();
            let rel = match prefix {
                "" => Some(key),
                p => key.strip_prefix(p).and_then(|r| r.strip_prefix('/')),
            };
            let Some(rel) = rel.filter(|r| is_mesh(Path::new(r))) else {
                skipped += 1;
                continue;
            };
            columns.push(rel, source_of(rel, root_name), meta.size);
            let etag = meta.e_tag.as_deref().and_then(Etag::parse);
            without_etag += u64::from(etag.is_none());
            etags.push(etag.unwrap_or(Etag {
                md5: [0; 16],
                parts: NO_ETAG,
            }));
            if etags.len().is_multiple_of(PROGRESS_OBJECTS) {
                tracing::info!(objects = etags.len(), "catalog: listing {url}");
            }
        }
        // Keys are unique, so finish merges nothing; its sort is the one order a directory's
        // catalog has too, and the ETags follow it.
        let (mut c, order) = columns.finish_ordered(Path::new(url));
        let etags = permuted(&etags, &order);
        if without_etag > 0 {
            tracing::warn!(
                objects = without_etag,
                "{url}: the store gave no S3 ETag for these meshes: only their sizes are checked"
            );
        }
        tracing::info!(
            objects = c.len(),
            skipped,
            secs = started.elapsed().as_secs_f64(),
            "catalog: listed {url}"
        );
        c.store = Some(Arc::new(StoreCatalog {
            url: url.to_string(),
            prefix: prefix.to_string(),
            store,
            etags,
        }));
        Ok(c)
    }
}

/// Meshes listed between two progress lines in the log.
const PROGRESS_OBJECTS: usize = 1_000_000;

/// A failed listing, said so that an operator knows where to look: the store's answer with
/// its causes (no credentials, a wrong endpoint or region, a bucket that is not there).
fn listing_failed(e: &object_store::Error) -> String {
    let mut text = format!("listing failed: {}", uop_proto::rpc::error_chain(e));
    text.push_str(
        " (the store is reached with the AWS_* settings of the coordinator's environment: \
         AWS_ENDPOINT_URL, AWS_REGION, AWS_ACCESS_KEY_ID, AWS_SECRET_ACCESS_KEY)",
    );
    text
}

#[cfg(test)]
mod moto_tests;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn etags_of_the_s3_forms_are_kept_and_others_are_not() {
        let plain = Etag::parse("\"9e107d9d372bb6826bd81d3542a419d6\"").unwrap();
        assert!(plain.is_md5());
        assert_eq!(plain.quoted(), "\"9e107d9d372bb6826bd81d3542a419d6\"");
        let multi = Etag::parse("d41d8cd98f00b204e9800998ecf8427e-12").unwrap();
        assert!(!multi.is_md5());
        assert_eq!(multi.quoted(), "\"d41d8cd98f00b204e9800998ecf8427e-12\"");
        for odd in [
            "",
            "\"abc\"",
            "W/\"x\"",
            "9e107d9d372bb6826bd81d3542a419d6-0",
            "zz",
        ] {
            assert_eq!(Etag::parse(odd), None, "{odd}");
        }
        assert_eq!(std::mem::size_of::<Etag>(), 20);
        // As a catalog cache keeps them.
        for e in [plain, multi] {
            assert_eq!(Etag::from_bytes(&e.to_bytes()), e);
        }
    }

    #[test]
    fn urls_give_bucket_and_prefix() {
        assert_eq!(parse_url("s3://b/a/meshes/"), Some(("b", "a/meshes")));
        assert_eq!(parse_url("s3://b"), Some(("b", "")));
        assert_eq!(parse_url("s3:///x"), None);
        assert_eq!(parse_url("/data/meshes"), None);
    }
}
