//! Where shards go: a local directory, or an object store (S3-compatible included).

use object_store::aws::AmazonS3Builder;
use object_store::path::Path as StorePath;
use object_store::{ObjectStore, ObjectStoreExt, PutMode, PutPayload};
use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use thiserror::Error;

/// Why an output could not be set up or a shard not published.
#[derive(Debug, Error)]
pub enum OutputError {
    /// The output URL cannot be used (unknown scheme, no bucket, bad S3 settings).
    #[error("output {url}: {reason}")]
    Config {
        /// The URL as given.
        url: String,
        /// What is wrong with it.
        reason: String,
    },
    /// Writing to the output directory failed.
    #[error("output {location}: {source}")]
    Io {
        /// The file or directory concerned.
        location: String,
        /// What the operating system said.
        #[source]
        source: std::io::Error,
    },
    /// The shard's name already holds other bytes: a committed shard is never replaced.
    #[error("{location} already holds a different shard (SHA-256 {sha256}); not replacing it")]
    Exists {
        /// The object concerned.
        location: String,
        /// The checksum of what is there.
        sha256: String,
    },
    /// The object store refused or failed a request.
    #[error("output {location}: {source}")]
    Store {
        /// The object concerned.
        location: String,
        /// The object store's error.
        #[source]
        source: object_store::Error,
    },
}

impl OutputError {
    /// Whether the error says that nothing is stored under the name (no such file or key), as
    /// opposed to a store that could not answer.
    pub fn is_not_found(&self) -> bool {
        match self {
            OutputError::Io { source, .. } => source.kind() == std::io::ErrorKind::NotFound,
            OutputError::Store { source, .. } => {
                matches!(source, object_store::Error::NotFound { .. })
            }
            OutputError::Config { .. } | OutputError::Exists { .. } => false,
        }
    }
}

/// A shard in its final place.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Published {
    /// Where it is (a path or an object-store URL).
    pub location: String,
    /// The object store's ETag of it (`None` in a directory).
    pub etag: Option<String>,
}

/// What an output holds under a name, as far as can be told without reading it whole.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Stored {
    /// Its size.
    pub bytes: u64,
    /// SHA-256 (hex) of its bytes, where reading them is cheap (a directory).
    pub sha256: Option<String>,
    /// The object store's ETag.
    pub etag: Option<String>,
}

/// SHA-256 (hex) of bytes in memory.
fn sha256_hex(bytes: &[u8]) -> String {
    hex::encode(Sha256::digest(bytes))
}

/// `s` with anything but ASCII letters, digits, `-` and `_` replaced, for a file name.
fn file_safe(s: &str) -> String {
    s.chars()
        .take(96)
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// A name part no other writer uses at the same time: process id and clock.
fn unique() -> String {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos())
        .unwrap_or(0);
    format!("{}-{nanos}", std::process::id())
}

/// Where a run's shards are published.
#[derive(Clone)]
pub enum Output {
    /// A local (or mounted) directory: shards are hard-linked (or copied and linked) into place.
    Dir(PathBuf),
    /// An object store: one conditional put per shard, so a shard is whole or absent.
    Store {
        /// The store (S3 or S3-compatible).
        store: Arc<dyn ObjectStore>,
        /// Key prefix of the shards, without leading or trailing `/`.
        prefix: String,
        /// The URL as given, for messages.
        url: String,
    },
}

impl std::fmt::Debug for Output {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}", self.describe())
    }
}

impl Output {
    /// `DIR`, `file://DIR` or `s3://BUCKET/PREFIX`. S3 settings come from the usual `AWS_*`
    /// environment variables (`AWS_ENDPOINT_URL` for S3-compatible servers,
    /// `AWS_ALLOW_HTTP=true` for a plain-HTTP one).
    pub fn parse(spec: &str) -> Result<Output, OutputError> {
        let vars = std::env::vars_os()
            .filter_map(|(k, v)| Some((k.into_string().ok()?, v.into_string().ok()?)));
        Self::parse_with(spec, vars)
    }

    /// [`parse`](Self::parse) with the `AWS_*` settings given as `(name, value)` pairs instead
    /// of read from this process's environment (which a test in a parallel binary must not
    /// change); names that are not `AWS_*` settings are ignored.
    pub fn parse_with(
        spec: &str,
        vars: impl IntoIterator<Item = (String, String)>,
    ) -> Result<Output, OutputError> {
        let cfg = |reason: &str| OutputError::Config {
            url: spec.to_string(),
            reason: reason.to_string(),
        };
        if let Some(rest) = spec.strip_prefix("s3://") {
            let (bucket, prefix) = rest.split_once('/').unwrap_or((rest, ""));
            if bucket.is_empty() {
                return Err(cfg("no bucket name"));
            }
            // As `AmazonS3Builder::from_env` does, over the given variables.
            let mut builder = AmazonS3Builder::new();
            for (key, value) in vars {
                if key.starts_with("AWS_") {
                    if let Ok(k) = key.to_ascii_lowercase().parse() {
                        builder = builder.with_config(k, value);
                    }
                }
            }
            let store = builder
                .with_bucket_name(bucket)
                .build()
                .map_err(|e| cfg(&e.to_string()))?;
            return Ok(Output::Store {
                store: Arc::new(store),
                prefix: prefix.trim_matches('/').to_string(),
                url: spec.to_string(),
            });
        }
        if spec.contains("://") && !spec.starts_with("file://") {
            return Err(cfg(
                "unsupported scheme (use a directory, file:// or s3://)",
            ));
        }
        let dir = spec.strip_prefix("file://").unwrap_or(spec);
        if dir.is_empty() {
            return Err(cfg("empty path"));
        }
        Ok(Output::Dir(PathBuf::from(dir)))
    }

    /// The output as a user named it: the directory or the URL.
    pub fn describe(&self) -> String {
        match self {
            Output::Dir(d) => d.display().to_string(),
            Output::Store { url, .. } => url.clone(),
        }
    }

    fn key(prefix: &str, name: &str) -> StorePath {
        if prefix.is_empty() {
            StorePath::from(name)
        } else {
            StorePath::from(format!("{prefix}/{name}"))
        }
    }

    /// Location string of `name` in this output.
    pub fn location(&self, name: &str) -> String {
        match self {
            Output::Dir(d) => d.join(name).display().to_string(),
            Output::Store { url, .. } => format!("{}/{name}", url.trim_end_matches('/')),
        }
    }

    /// Publishes a finished local file under `name`, never replacing what is there: a late or
    /// duplicate writer cannot overwrite a committed shard. `attempt` (unique per lease, e.g.
    /// the worker id and attempt number) names the temporary file of a copy, so two writers of
    /// one shard never share one. `sha256` is the local file's checksum: when `name` already
    /// holds the very same bytes (an earlier attempt published them and then lost its lease),
    /// that object stands for this one; different bytes are [`OutputError::Exists`].
    ///
    /// A directory output hard-links the file into place (atomic and no-replace; across
    /// filesystems it is first copied and fsynced under the temporary name); an object store
    /// gets one conditional put (`If-None-Match: *`).
    pub async fn publish(
        &self,
        local: &Path,
        name: &str,
        attempt: &str,
        sha256: &str,
    ) -> Result<Published, OutputError> {
        let location = self.location(name);
        let io = |source| OutputError::Io {
            location: location.clone(),
            source,
        };
        match self {
            Output::Dir(dir) => {
                tokio::fs::create_dir_all(dir).await.map_err(io)?;
                let dest = dir.join(name);
                match tokio::fs::hard_link(local, &dest).await {
                    Ok(()) => {}
                    Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                        self.same_as_published(name, sha256).await?;
                    }
                    // Another filesystem (or one without links from there): copy it over first.
                    Err(_) => {
                        let tmp = dir.join(format!(".{name}.{}.tmp", file_safe(attempt)));
                        let linked = async {
                            tokio::fs::copy(local, &tmp).await?;
                            tokio::fs::File::open(&tmp).await?.sync_all().await?;
                            tokio::fs::hard_link(&tmp, &dest).await
                        }
                        .await;
                        let _ = tokio::fs::remove_file(&tmp).await;
                        match linked {
                            Ok(()) => {}
                            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                                self.same_as_published(name, sha256).await?;
                            }
                            Err(e) => return Err(io(e)),
                        }
                    }
                }
                let _ = tokio::fs::remove_file(local).await;
                if let Ok(d) = tokio::fs::File::open(dir).await {
                    let _ = d.sync_all().await;
                }
                Ok(Published {
                    location,
                    etag: None,
                })
            }
            Output::Store { store, prefix, .. } => {
                let bytes = tokio::fs::read(local).await.map_err(io)?;
                let key = Self::key(prefix, name);
                let put = store
                    .put_opts(&key, PutPayload::from(bytes), PutMode::Create.into())
                    .await;
                let etag = match put {
                    Ok(r) => r.e_tag,
                    Err(object_store::Error::AlreadyExists { .. }) => {
                        self.same_as_published(name, sha256).await?;
                        self.stat(name).await?.etag
                    }
                    Err(source) => {
                        return Err(OutputError::Store {
                            location: location.clone(),
                            source,
                        })
                    }
                };
                let _ = tokio::fs::remove_file(local).await;
                Ok(Published { location, etag })
            }
        }
    }

    /// Ok when `name` already holds bytes with this checksum; [`OutputError::Exists`] otherwise.
    async fn same_as_published(&self, name: &str, sha256: &str) -> Result<(), OutputError> {
        let there = sha256_hex(&self.read(name).await?);
        if there == sha256 {
            tracing::info!("{} already holds these bytes", self.location(name));
            Ok(())
        } else {
            Err(OutputError::Exists {
                location: self.location(name),
                sha256: there,
            })
        }
    }

    /// What is stored under `name`: its size, and its SHA-256 (a directory) or its ETag (an
    /// object store, from a HEAD request: the coordinator does not download shards to check
    /// them).
    pub async fn stat(&self, name: &str) -> Result<Stored, OutputError> {
        let location = self.location(name);
        match self {
            Output::Dir(dir) => {
                let path = dir.join(name);
                let (sha256, bytes) =
                    tokio::task::spawn_blocking(move || uop_dataset::sha256_file(&path))
                        .await
                        .map_err(|e| OutputError::Io {
                            location: location.clone(),
                            source: std::io::Error::other(e),
                        })?
                        .map_err(|e| OutputError::Io {
                            location: location.clone(),
                            source: match e {
                                uop_dataset::DatasetError::Io { source, .. } => source,
                                other => std::io::Error::other(other.to_string()),
                            },
                        })?;
                Ok(Stored {
                    bytes,
                    sha256: Some(sha256),
                    etag: None,
                })
            }
            Output::Store { store, prefix, .. } => {
                let meta = store
                    .head(&Self::key(prefix, name))
                    .await
                    .map_err(|source| OutputError::Store { location, source })?;
                Ok(Stored {
                    bytes: meta.size,
                    sha256: None,
                    etag: meta.e_tag,
                })
            }
        }
    }

    /// Writes `name` whole, replacing it: for files that are rewritten on purpose (the
    /// manifest), never for shards.
    pub async fn write(&self, name: &str, bytes: Vec<u8>) -> Result<String, OutputError> {
        let location = self.location(name);
        match self {
            Output::Dir(dir) => {
                let (dir, name) = (dir.clone(), name.to_string());
                let written = tokio::task::spawn_blocking(move || {
                    std::fs::create_dir_all(&dir)?;
                    let tmp = dir.join(format!(".{name}.{}.tmp", unique()));
                    std::fs::write(&tmp, &bytes)?;
                    std::fs::File::open(&tmp)?.sync_all()?;
                    std::fs::rename(&tmp, dir.join(&name)).inspect_err(|_| {
                        let _ = std::fs::remove_file(&tmp);
                    })
                })
                .await
                .map_err(std::io::Error::other)
                .and_then(|r| r);
                written.map_err(|source| OutputError::Io {
                    location: location.clone(),
                    source,
                })?;
            }
            Output::Store { store, prefix, .. } => {
                store
                    .put(&Self::key(prefix, name), PutPayload::from(bytes))
                    .await
                    .map_err(|source| OutputError::Store {
                        location: location.clone(),
                        source,
                    })?;
            }
        }
        Ok(location)
    }

    /// Reads back a published object (for verification and downloads).
    pub async fn read(&self, name: &str) -> Result<Vec<u8>, OutputError> {
        let location = self.location(name);
        match self {
            Output::Dir(dir) => tokio::fs::read(dir.join(name))
                .await
                .map_err(|source| OutputError::Io { location, source }),
            Output::Store { store, prefix, .. } => {
                let got = store
                    .get(&Self::key(prefix, name))
                    .await
                    .map_err(|source| OutputError::Store {
                        location: location.clone(),
                        source,
                    })?;
                let bytes = got
                    .bytes()
                    .await
                    .map_err(|source| OutputError::Store { location, source })?;
                Ok(bytes.to_vec())
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parse_specs() {
        assert!(matches!(Output::parse("/tmp/x").unwrap(), Output::Dir(_)));
        assert!(matches!(
            Output::parse("file:///tmp/x").unwrap(),
            Output::Dir(_)
        ));
        assert!(Output::parse("ftp://h/x").is_err());
        assert!(Output::parse("s3:///x").is_err());
        assert!(Output::parse("").is_err());
    }

    #[tokio::test]
    async fn dir_publish_links_and_never_replaces() {
        let d = tempfile::tempdir().unwrap();
        let shard = |bytes: &[u8]| {
            let local = d.path().join("work.tmp");
            std::fs::write(&local, bytes).unwrap();
            (local, sha256_hex(bytes))
        };
        let out = Output::parse(d.path().join("out").to_str().unwrap()).unwrap();
        let (local, sum) = shard(b"shard");
        let p = out
            .publish(&local, "shard-00000.mcap", "w-1-a1", &sum)
            .await
            .unwrap();
        assert!(p.location.ends_with("shard-00000.mcap") && p.etag.is_none());
        assert_eq!(out.read("shard-00000.mcap").await.unwrap(), b"shard");
        assert!(!local.exists());
        let stored = out.stat("shard-00000.mcap").await.unwrap();
        assert_eq!((stored.bytes, stored.sha256.as_deref()), (5, Some(&*sum)));

        use std::os::unix::fs::MetadataExt;
        let ino = || {
            std::fs::metadata(d.path().join("out/shard-00000.mcap"))
                .unwrap()
                .ino()
        };
        let first = ino();
        // The same bytes again (a second attempt): accepted, and the first file stays.
        let (local, sum) = shard(b"shard");
        out.publish(&local, "shard-00000.mcap", "w-2-a2", &sum)
            .await
            .unwrap();
        assert_eq!(ino(), first);
        // Other bytes: refused, and the committed file is untouched.
        let (local, sum) = shard(b"other");
        let e = out
            .publish(&local, "shard-00000.mcap", "w-3-a3", &sum)
            .await
            .unwrap_err();
        assert!(matches!(e, OutputError::Exists { .. }), "{e}");
        assert_eq!(ino(), first);
        assert_eq!(out.read("shard-00000.mcap").await.unwrap(), b"shard");
        // No temporary file is left behind.
        let names: Vec<_> = std::fs::read_dir(d.path().join("out"))
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, ["shard-00000.mcap"]);
    }

    #[tokio::test]
    async fn stat_of_a_missing_object_is_an_error() {
        let d = tempfile::tempdir().unwrap();
        let out = Output::parse(d.path().to_str().unwrap()).unwrap();
        let e = out.stat("shard-00009.mcap").await.unwrap_err();
        assert!(e.is_not_found(), "{e}");
        // A name that is there but cannot be read as a file is not "missing".
        std::fs::create_dir_all(d.path().join("shard-00008.mcap")).unwrap();
        let e = out.stat("shard-00008.mcap").await.unwrap_err();
        assert!(!e.is_not_found(), "{e}");
        let loc = out.write("manifest.json", b"{}".to_vec()).await.unwrap();
        assert_eq!(std::fs::read(loc).unwrap(), b"{}");
        out.write("manifest.json", b"[]".to_vec()).await.unwrap();
        assert_eq!(out.read("manifest.json").await.unwrap(), b"[]");
    }
}
