//! Where shards go: a local directory, or an object store (S3-compatible included).

use object_store::aws::AmazonS3Builder;
use object_store::path::Path as StorePath;
use object_store::{ObjectStore, ObjectStoreExt, PutPayload};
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

/// Where a run's shards are published.
#[derive(Clone)]
pub enum Output {
    /// A local (or mounted) directory: shards are renamed (or copied and renamed) into place.
    Dir(PathBuf),
    /// An object store: one put per shard, so a shard is whole or absent.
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
        let cfg = |reason: &str| OutputError::Config {
            url: spec.to_string(),
            reason: reason.to_string(),
        };
        if let Some(rest) = spec.strip_prefix("s3://") {
            let (bucket, prefix) = rest.split_once('/').unwrap_or((rest, ""));
            if bucket.is_empty() {
                return Err(cfg("no bucket name"));
            }
            let store = AmazonS3Builder::from_env()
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

    /// Publishes a finished local file under `name`. A directory output renames it into place
    /// (same filesystem: atomic, never half-visible; across filesystems it is copied to a
    /// temporary name first); an object store uploads it in one put, which is atomic there.
    pub async fn publish(&self, local: &Path, name: &str) -> Result<String, OutputError> {
        let location = self.location(name);
        let io = |source| OutputError::Io {
            location: location.clone(),
            source,
        };
        match self {
            Output::Dir(dir) => {
                tokio::fs::create_dir_all(dir).await.map_err(io)?;
                let dest = dir.join(name);
                if tokio::fs::rename(local, &dest).await.is_err() {
                    let tmp = dir.join(format!(".{name}.tmp-{}", std::process::id()));
                    tokio::fs::copy(local, &tmp).await.map_err(io)?;
                    let f = tokio::fs::File::open(&tmp).await.map_err(io)?;
                    f.sync_all().await.map_err(io)?;
                    tokio::fs::rename(&tmp, &dest).await.map_err(io)?;
                    let _ = tokio::fs::remove_file(local).await;
                }
                if let Ok(d) = tokio::fs::File::open(dir).await {
                    let _ = d.sync_all().await;
                }
            }
            Output::Store { store, prefix, .. } => {
                let bytes = tokio::fs::read(local).await.map_err(io)?;
                store
                    .put(&Self::key(prefix, name), PutPayload::from(bytes))
                    .await
                    .map_err(|source| OutputError::Store {
                        location: location.clone(),
                        source,
                    })?;
                let _ = tokio::fs::remove_file(local).await;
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
    async fn dir_publish_is_a_rename() {
        let d = tempfile::tempdir().unwrap();
        let local = d.path().join("work.tmp");
        std::fs::write(&local, b"shard").unwrap();
        let out = Output::parse(d.path().join("out").to_str().unwrap()).unwrap();
        let loc = out.publish(&local, "shard-00000.mcap").await.unwrap();
        assert!(loc.ends_with("shard-00000.mcap"));
        assert_eq!(out.read("shard-00000.mcap").await.unwrap(), b"shard");
        assert!(!local.exists());
    }
}
