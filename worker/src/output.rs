//! Where shards go: a local directory, or an object store (S3-compatible included).

use object_store::aws::AmazonS3Builder;
use object_store::path::Path as StorePath;
use object_store::{ObjectStore, ObjectStoreExt, PutMode, PutPayload};
use sha2::{Digest, Sha256};
use std::io;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use thiserror::Error;
use uop_dataset::ShardSummary;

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
    /// The shard's name already holds a file that does not verify as this shard (a stray file,
    /// one cut short by a crash, an earlier attempt's shard with other objects or parameters):
    /// nothing is ever replaced, so no attempt can publish the shard until someone clears the
    /// name.
    ///
    /// What happens then, so that one such file costs one shard once and not every worker a
    /// fault: the worker does not count it as a fault of its own (any other worker would meet
    /// the same file) but reports it with `Fail` and `name_taken` set; the coordinator checks
    /// that its output does hold something under the name and quarantines the shard at once,
    /// this message among the shard's errors and in `failures.json` (each of its objects as
    /// `quarantined`), so the run still ends with its manifest. A coordinator that resumes the
    /// job puts a shard quarantined this way back in the queue: move or delete the file, then
    /// resume, and the shard is labelled. A file there that does verify as the shard is never
    /// this error: it is adopted ([`Published::adopted`]).
    #[error(
        "{location} already holds a file that is not this shard ({reason}); a shard is never \
         replaced: move or delete {location}, then resume the job"
    )]
    Taken {
        /// The name concerned.
        location: String,
        /// Why what is there is not this shard.
        reason: String,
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
            OutputError::Config { .. } | OutputError::Taken { .. } => false,
        }
    }
}

/// A shard in its final place.
#[derive(Debug, Clone, PartialEq)]
pub struct Published {
    /// Where it is (a path or an object-store URL).
    pub location: String,
    /// The object store's ETag of it (`None` in a directory).
    pub etag: Option<String>,
    /// The shard as it is stored under its name, what the completion must report: the
    /// publisher's own summary, or that of the file found there and adopted (its checksum and
    /// size, which the coordinator checks against the stored object, its writer's version).
    pub summary: ShardSummary,
    /// Whether the name already held the shard (an earlier attempt's file, the same bytes or
    /// a file that verified as this shard) and that file stands for this attempt's.
    pub adopted: bool,
}

/// What a shard being published is, and so what a file already under its name must be to
/// stand for it.
#[derive(Debug, Clone, Copy)]
pub struct Claim<'a> {
    /// The writer's summary of the local file: its checksum, shard index, parameter hash and
    /// the object ids it holds (the lease's objects less the ones that failed).
    pub summary: &'a ShardSummary,
    /// The job's seed, which the summary does not carry and the shard's metadata does.
    pub seed: u64,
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

/// Puts a file `name` into `dir` whole, replacing it: `fill` writes it under a temporary name
/// of this process's, which is fsynced and renamed in (removed if anything fails), then the
/// directory is fsynced: without that a power cut can leave the previous file, or none, after
/// a run said it ended.
async fn replace_in_dir(
    dir: &Path,
    name: &str,
    fill: impl FnOnce(&Path) -> io::Result<()> + Send + 'static,
) -> io::Result<()> {
    let (dir, name) = (dir.to_path_buf(), name.to_string());
    blocking(move || {
        std::fs::create_dir_all(&dir)?;
        let tmp = dir.join(format!(".{name}.{}.tmp", unique()));
        let placed = fill(&tmp)
            .and_then(|()| std::fs::File::open(&tmp)?.sync_all())
            .and_then(|()| std::fs::rename(&tmp, dir.join(&name)));
        if placed.is_err() {
            let _ = std::fs::remove_file(&tmp);
        }
        placed?;
        sync_dir(&dir)
    })
    .await
}

/// The part size of a multipart upload: S3's smallest is 5 MiB; larger parts mean fewer
/// requests for a run's manifest.
pub const UPLOAD_PART_BYTES: usize = 16 << 20;

/// Parts of one upload in flight at once, each [`UPLOAD_PART_BYTES`] of memory.
const UPLOADS_IN_FLIGHT: usize = 4;

/// Where a run's shards are published.
#[derive(Clone)]
pub enum Output {
    /// A local (or mounted) directory: shards are put into place without replacing anything
    /// (a hard link, a no-replace rename or an exclusive create; see [`Output::publish`]).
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

    /// Publishes a finished local shard file under `name`, never replacing what is there: a
    /// late or duplicate writer cannot overwrite a committed shard. `attempt` (unique per lease,
    /// e.g. the worker id and attempt number) names the temporary files of this attempt, so two
    /// writers of one shard never share one.
    ///
    /// When `name` is already taken, what is there is adopted if it stands for this shard: the
    /// very same bytes, or a whole shard (every checksum and record verified) with this shard's
    /// index, parameter hash, seed and objects (those of `claim`: the lease's objects less the
    /// failed ones, in any order). [`Published::summary`] is then that file's summary, which the
    /// completion must report. Anything else there is [`OutputError::Taken`], naming the file
    /// and the way out.
    ///
    /// A directory output puts the file in place by the first of these its filesystem
    /// supports, each of which fails rather than replace a name: a hard link of the local file
    /// itself (the same filesystem); otherwise a copy fsynced under a temporary name of this
    /// attempt's in the output, then a hard link of it, a no-replace rename of it
    /// (`renameat2(RENAME_NOREPLACE)`, Linux: vfat, SMB and most FUSE mounts refuse links but
    /// support this), or an exclusive create of the name (`O_EXCL`) written and fsynced from
    /// it. The directory is fsynced afterwards, and a failure of that is an error. An object
    /// store gets one conditional put (`If-None-Match: *`).
    pub async fn publish(
        &self,
        local: &Path,
        name: &str,
        attempt: &str,
        claim: Claim<'_>,
    ) -> Result<Published, OutputError> {
        let location = self.location(name);
        let io = |source| OutputError::Io {
            location: location.clone(),
            source,
        };
        let tag = file_safe(attempt);
        let (etag, summary, adopted) = match self {
            Output::Dir(dir) => {
                let dest = dir.join(name);
                let placed = {
                    let (dir, local, dest) = (dir.clone(), local.to_path_buf(), dest.clone());
                    let tmp = dir.join(format!(".{name}.{tag}.tmp"));
                    blocking(move || place_in_dir(&dir, &local, &dest, &tmp, &PLACEMENTS))
                        .await
                        .map_err(io)?
                };
                let (summary, adopted) = match placed {
                    Placed::New(how) => {
                        tracing::debug!("{location} published by {how:?}");
                        (claim.summary.clone(), false)
                    }
                    Placed::Taken => (self.adopt(&dest, name, claim, &location).await?, true),
                };
                // The new name must survive a power cut before the coordinator is told of it;
                // an adopted one too (its writer may have died before it synced).
                let d = dir.clone();
                blocking(move || sync_dir(&d)).await.map_err(io)?;
                (None, summary, adopted)
            }
            Output::Store { store, prefix, .. } => {
                let bytes = tokio::fs::read(local).await.map_err(io)?;
                let key = Self::key(prefix, name);
                let store_err = |source| OutputError::Store {
                    location: location.clone(),
                    source,
                };
                let put = store
                    .put_opts(&key, PutPayload::from(bytes), PutMode::Create.into())
                    .await;
                match put {
                    Ok(r) => (r.e_tag, claim.summary.clone(), false),
                    Err(object_store::Error::AlreadyExists { .. }) => {
                        // One GET: the bytes checked and the ETag reported are of one object.
                        let got = store.get(&key).await.map_err(store_err)?;
                        let etag = got.meta.e_tag.clone();
                        let there = got.bytes().await.map_err(store_err)?;
                        let summary = if sha256_hex(&there) == claim.summary.sha256 {
                            claim.summary.clone()
                        } else {
                            // Verified as a file beside the local shard (the scratch directory).
                            let found = local.with_file_name(format!(".{name}.{tag}.found"));
                            tokio::fs::write(&found, &there).await.map_err(io)?;
                            let verdict = self.adopt(&found, name, claim, &location).await;
                            let _ = tokio::fs::remove_file(&found).await;
                            verdict?
                        };
                        (etag, summary, true)
                    }
                    Err(source) => return Err(store_err(source)),
                }
            }
        };
        if adopted {
            tracing::info!(
                "{location} already held this shard (SHA-256 {}); adopted it",
                summary.sha256
            );
        }
        let _ = tokio::fs::remove_file(local).await;
        Ok(Published {
            location,
            etag,
            summary,
            adopted,
        })
    }

    /// The summary of the file at `path`, found under the shard's name (`location`), when it
    /// stands for the shard of `claim`; [`OutputError::Taken`] with the reason when it does not;
    /// an I/O error when it cannot be read.
    async fn adopt(
        &self,
        path: &Path,
        name: &str,
        claim: Claim<'_>,
        location: &str,
    ) -> Result<ShardSummary, OutputError> {
        let (path, name, want, seed) = (
            path.to_path_buf(),
            name.to_string(),
            claim.summary.clone(),
            claim.seed,
        );
        let verdict = blocking(move || stands_for(&path, &name, &want, seed))
            .await
            .map_err(|source| OutputError::Io {
                location: location.to_string(),
                source,
            })?;
        verdict.map_err(|reason| OutputError::Taken {
            location: location.to_string(),
            reason,
        })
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
                replace_in_dir(dir, name, move |tmp| std::fs::write(tmp, &bytes))
                    .await
                    .map_err(|source| OutputError::Io {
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

    /// Writes `name` as a copy of the local file `local`, replacing it, streamed (a run's
    /// manifest can be a gigabyte): a directory gets a copy fsynced under a temporary name and
    /// renamed, an object store one put, or a multipart upload of [`UPLOAD_PART_BYTES`] parts
    /// when the file is larger than one part.
    pub async fn write_file(&self, name: &str, local: &Path) -> Result<String, OutputError> {
        let location = self.location(name);
        let io = |source| OutputError::Io {
            location: location.clone(),
            source,
        };
        match self {
            Output::Dir(dir) => {
                let local = local.to_path_buf();
                replace_in_dir(dir, name, move |tmp| std::fs::copy(&local, tmp).map(|_| ()))
                    .await
                    .map_err(io)?;
            }
            Output::Store { store, prefix, .. } => {
                let key = Self::key(prefix, name);
                let store_err = |source| OutputError::Store {
                    location: location.clone(),
                    source,
                };
                use tokio::io::AsyncReadExt as _;
                let mut file = tokio::fs::File::open(local).await.map_err(io)?;
                let size = file.metadata().await.map_err(io)?.len();
                if size <= UPLOAD_PART_BYTES as u64 {
                    let mut bytes = Vec::with_capacity(size as usize);
                    file.read_to_end(&mut bytes).await.map_err(io)?;
                    store
                        .put(&key, PutPayload::from(bytes))
                        .await
                        .map_err(store_err)?;
                } else {
                    let upload = store.put_multipart(&key).await.map_err(store_err)?;
                    let mut w = object_store::WriteMultipart::new_with_chunk_size(
                        upload,
                        UPLOAD_PART_BYTES,
                    );
                    let mut buf = vec![0u8; 1 << 20];
                    let sent: Result<(), OutputError> = async {
                        loop {
                            let n = file.read(&mut buf).await.map_err(io)?;
                            if n == 0 {
                                return Ok(());
                            }
                            // Parts in flight are memory: a few, not the file.
                            w.wait_for_capacity(UPLOADS_IN_FLIGHT)
                                .await
                                .map_err(store_err)?;
                            w.write(&buf[..n]);
                        }
                    }
                    .await;
                    match sent {
                        Ok(()) => {
                            w.finish().await.map_err(store_err)?;
                        }
                        Err(e) => {
                            let _ = w.abort().await;
                            return Err(e);
                        }
                    }
                }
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

/// Runs blocking file work off the async threads.
async fn blocking<T: Send + 'static>(
    f: impl FnOnce() -> io::Result<T> + Send + 'static,
) -> io::Result<T> {
    tokio::task::spawn_blocking(f)
        .await
        .map_err(io::Error::other)?
}

/// A way to put a finished file at a name without replacing what is there. Each fails with
/// `AlreadyExists` when the name is taken, whatever is there.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Placement {
    /// `link(2)`: atomic; vfat, SMB and many FUSE mounts refuse it.
    HardLink,
    /// `renameat2(RENAME_NOREPLACE)` (Linux): atomic, and supported where links are not (vfat,
    /// SMB, FUSE daemons that implement rename2); NFS and other systems refuse it.
    RenameNoReplace,
    /// `open(O_CREAT | O_EXCL)` of the name, then the bytes written into it and fsynced. Works
    /// wherever files can be created, but unlike the others the name exists before its bytes
    /// are whole. A write that fails is seen and the file (this attempt's own: it was created
    /// exclusively) is removed. A crash mid-copy is not: it leaves a file cut short at the name,
    /// which verifies as no shard (its MCAP footer and summary are missing), so the next
    /// attempt's publish refuses it as [`OutputError::Taken`], naming it; the coordinator then
    /// quarantines the shard once, unless another lease on it is still live (a writer still
    /// copying is one), and the operator's way out is the one the message gives. Another
    /// writer meeting the name while the copy is under way refuses it the same way, and the
    /// copying writer, still holding its lease, completes the shard.
    ExclusiveCopy,
}

/// Every [`Placement`], in the order a directory output tries them: the atomic ones first.
const PLACEMENTS: [Placement; 3] = [
    Placement::HardLink,
    Placement::RenameNoReplace,
    Placement::ExclusiveCopy,
];

impl Placement {
    /// Whether `e` says this filesystem does not offer this way (so the next one is tried),
    /// rather than that the placement failed.
    fn unsupported(self, e: &io::Error) -> bool {
        let errno = e.raw_os_error();
        match self {
            // vfat: EPERM; FUSE without link: ENOSYS; SMB: EOPNOTSUPP.
            Placement::HardLink => matches!(
                errno,
                Some(libc::EPERM | libc::EOPNOTSUPP | libc::ENOSYS | libc::EMLINK | libc::EXDEV)
            ),
            // Kernels and filesystems without the flag: EINVAL; no such call: ENOSYS.
            Placement::RenameNoReplace => {
                e.kind() == io::ErrorKind::Unsupported
                    || matches!(errno, Some(libc::EINVAL | libc::ENOSYS | libc::EOPNOTSUPP))
            }
            Placement::ExclusiveCopy => false,
        }
    }

    /// Puts `src` at `dest` this way.
    fn apply(self, src: &Path, dest: &Path) -> io::Result<()> {
        match self {
            Placement::HardLink => std::fs::hard_link(src, dest),
            Placement::RenameNoReplace => rename_noreplace(src, dest),
            Placement::ExclusiveCopy => copy_exclusive(src, dest),
        }
    }
}

/// How a placement ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Placed {
    /// The file is at the name, put there this way.
    New(Placement),
    /// The name was taken; nothing was changed there.
    Taken,
}

/// Tries `order` until one way puts the file in place, one finds the name taken, or one fails
/// in a way that is not "unsupported here". `apply` does one way (a parameter so the choice is
/// tested without a filesystem that refuses any of them).
fn place(
    order: &[Placement],
    mut apply: impl FnMut(Placement) -> io::Result<()>,
) -> io::Result<Placed> {
    let mut unsupported = None;
    for &how in order {
        match apply(how) {
            Ok(()) => return Ok(Placed::New(how)),
            Err(e) if e.kind() == io::ErrorKind::AlreadyExists => return Ok(Placed::Taken),
            Err(e) if how.unsupported(&e) => {
                tracing::debug!("{how:?} unsupported here ({e}); trying the next way");
                unsupported = Some(e);
            }
            Err(e) => return Err(e),
        }
    }
    Err(unsupported.unwrap_or_else(|| io::Error::other("no way to place the file was tried")))
}

/// Puts `local` at `dest` in the directory `dir`, never replacing anything: a hard link of
/// `local` itself when the filesystem allows (no copy); otherwise a copy of it fsynced as
/// `tmp` (this attempt's own name in `dir`) and then the first of `order` this filesystem
/// offers. A crash before the copy is in place leaves only `tmp`, which no reader takes for a
/// shard (`.…tmp`); `tmp` is removed afterwards whatever happened.
fn place_in_dir(
    dir: &Path,
    local: &Path,
    dest: &Path,
    tmp: &Path,
    order: &[Placement],
) -> io::Result<Placed> {
    std::fs::create_dir_all(dir)?;
    match std::fs::hard_link(local, dest) {
        Ok(()) => return Ok(Placed::New(Placement::HardLink)),
        Err(e) if e.kind() == io::ErrorKind::AlreadyExists => return Ok(Placed::Taken),
        // Another filesystem than the scratch directory's, or one without links.
        Err(_) => {}
    }
    let placed = std::fs::copy(local, tmp)
        .and_then(|_| std::fs::File::open(tmp)?.sync_all())
        .and_then(|()| place(order, |how| how.apply(tmp, dest)));
    // Still there unless a rename took it; a failure to remove it leaves a temporary name only.
    let _ = std::fs::remove_file(tmp);
    placed
}

/// `rename(from, to)` that fails with `AlreadyExists` rather than replace `to`.
#[cfg(target_os = "linux")]
fn rename_noreplace(from: &Path, to: &Path) -> io::Result<()> {
    use std::ffi::CString;
    use std::os::unix::ffi::OsStrExt;
    let c = |p: &Path| {
        CString::new(p.as_os_str().as_bytes())
            .map_err(|_| io::Error::new(io::ErrorKind::InvalidInput, "a path with a NUL byte"))
    };
    let (from, to) = (c(from)?, c(to)?);
    // The raw system call rather than glibc's wrapper, which older C libraries lack (ENOSYS
    // from an older kernel is handled as "unsupported").
    // SAFETY: both paths are NUL-terminated strings that outlive the call, which reads nothing
    // else and writes no memory.
    let r = unsafe {
        libc::syscall(
            libc::SYS_renameat2,
            libc::AT_FDCWD,
            from.as_ptr(),
            libc::AT_FDCWD,
            to.as_ptr(),
            libc::RENAME_NOREPLACE,
        )
    };
    if r == 0 {
        Ok(())
    } else {
        Err(io::Error::last_os_error())
    }
}

/// No no-replace rename off Linux: the next way is taken.
#[cfg(not(target_os = "linux"))]
fn rename_noreplace(_: &Path, _: &Path) -> io::Result<()> {
    Err(io::Error::from(io::ErrorKind::Unsupported))
}

/// Creates `dest` exclusively and writes `src` into it, fsynced ([`Placement::ExclusiveCopy`]
/// says what a crash leaves).
fn copy_exclusive(src: &Path, dest: &Path) -> io::Result<()> {
    let mut out = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(dest)?;
    let written = std::fs::File::open(src)
        .and_then(|mut f| io::copy(&mut f, &mut out))
        .and_then(|_| out.sync_all());
    if let Err(e) = written {
        drop(out);
        let _ = std::fs::remove_file(dest);
        return Err(e);
    }
    Ok(())
}

/// Fsyncs the directory `dir`, making the names just made in it durable. A filesystem that
/// cannot sync a directory at all answers EINVAL or ENOTSUP (some FUSE and network mounts):
/// it has nothing more to offer, so that is let be; any other failure is an error, since the
/// name may not survive a power cut. (Off Unix a directory cannot be opened to sync it.)
fn sync_dir(dir: &Path) -> io::Result<()> {
    if cfg!(unix) {
        dir_synced(std::fs::File::open(dir).and_then(|d| d.sync_all()))
    } else {
        Ok(())
    }
}

/// What a directory fsync's outcome `r` means ([`sync_dir`]).
fn dir_synced(r: io::Result<()>) -> io::Result<()> {
    match r {
        Err(e) if matches!(e.raw_os_error(), Some(libc::EINVAL | libc::EOPNOTSUPP)) => {
            tracing::debug!("this filesystem does not sync directories ({e})");
            Ok(())
        }
        other => other,
    }
}

/// Whether the file at `path`, found under the shard's name `name`, stands for the shard
/// `want` summarises (labelled with `seed`): `Ok(Ok(summary))` with the found file's summary
/// when it does, `Ok(Err(reason))` when it does not, `Err` when it cannot be read.
///
/// It stands for it when it has the very same bytes, or when it is a whole shard (every CRC,
/// record and label verified, as `uop dataset verify` checks) of the same format, shard
/// index, parameter hash and seed, holding exactly the same objects (in any order): an
/// earlier attempt's shard, written by another version or with its objects in another order.
fn stands_for(
    path: &Path,
    name: &str,
    want: &ShardSummary,
    seed: u64,
) -> io::Result<Result<ShardSummary, String>> {
    let checksum = |path: &Path| {
        uop_dataset::sha256_file(path).map_err(|e| match e {
            uop_dataset::DatasetError::Io { source, .. } => source,
            other => io::Error::other(other.to_string()),
        })
    };
    let (sha256, bytes) = checksum(path)?;
    if sha256 == want.sha256 && bytes == want.bytes {
        return Ok(Ok(want.clone()));
    }
    let problems = uop_dataset::verify_shard(path);
    if let Some(first) = problems.first() {
        let object = first
            .object_id
            .as_deref()
            .map(|id| format!("object {id}: "))
            .unwrap_or_default();
        let more = match problems.len() {
            1 => String::new(),
            n => format!(", and {} more problems", n - 1),
        };
        return Ok(Err(format!(
            "it is not a whole shard: {object}{}{more}",
            first.what
        )));
    }
    let reader = match uop_dataset::ShardReader::open(path) {
        Ok(r) => r,
        Err(e) => return Ok(Err(format!("it cannot be read as a shard: {e}"))),
    };
    let Some(meta) = reader.metadata() else {
        return Ok(Err("it has no uop.shard metadata record".into()));
    };
    let differs = |what: &str, there: &dyn std::fmt::Display, here: &dyn std::fmt::Display| {
        Ok(Err(format!("its {what} is {there}, this shard's {here}")))
    };
    if meta.format != uop_dataset::SHARD_FORMAT {
        return differs("format", &meta.format, &uop_dataset::SHARD_FORMAT);
    }
    if meta.shard_index != want.shard_index {
        return differs("shard index", &meta.shard_index, &want.shard_index);
    }
    if meta.params_sha256 != want.params_sha256 {
        return differs("parameter hash", &meta.params_sha256, &want.params_sha256);
    }
    if meta.seed != seed {
        return differs("seed", &meta.seed, &seed);
    }
    let sorted = |ids: &[String]| {
        let mut v = ids.to_vec();
        v.sort();
        v
    };
    let (there, here) = (sorted(&meta.object_ids), sorted(&want.object_ids));
    if there != here {
        let only = |a: &[String], b: &[String]| a.iter().find(|id| !b.contains(id)).cloned();
        let example = match (only(&there, &here), only(&here, &there)) {
            (Some(id), _) => format!("; it holds {id}, which this attempt did not write"),
            (None, Some(id)) => format!("; it lacks {id}, which this attempt wrote"),
            (None, None) => String::new(),
        };
        return Ok(Err(format!(
            "it holds {} objects, this attempt wrote {} (the lease's objects less the failed \
             ones){example}",
            there.len(),
            here.len()
        )));
    }
    // Checked again: the summary must describe the bytes that were verified.
    if checksum(path)?.0 != sha256 {
        return Ok(Err("it changed while it was being checked".into()));
    }
    Ok(Ok(ShardSummary {
        file: name.to_string(),
        sha256,
        bytes,
        objects: meta.objects,
        views: meta.views,
        object_ids: meta.object_ids.clone(),
        shard_index: meta.shard_index,
        params_sha256: meta.params_sha256.clone(),
        generator_version: meta.generator_version.clone(),
        audit: meta.audit,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use uop_dataset::{ObjectRecord, ShardProvenance, ShardReader, ShardWriter};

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

    /// A summary of `bytes` as shard 0, for tests whose files are not shards.
    fn summary_of(bytes: &[u8]) -> ShardSummary {
        ShardSummary {
            file: "shard-00000.mcap".into(),
            sha256: sha256_hex(bytes),
            bytes: bytes.len() as u64,
            ..Default::default()
        }
    }

    fn claim(summary: &ShardSummary) -> Claim<'_> {
        Claim { summary, seed: 0 }
    }

    #[tokio::test]
    async fn dir_publish_links_and_never_replaces() {
        let d = tempfile::tempdir().unwrap();
        let shard = |bytes: &[u8]| {
            let local = d.path().join("work.tmp");
            std::fs::write(&local, bytes).unwrap();
            (local, summary_of(bytes))
        };
        let out = Output::parse(d.path().join("out").to_str().unwrap()).unwrap();
        let (local, sum) = shard(b"shard");
        let p = out
            .publish(&local, "shard-00000.mcap", "w-1-a1", claim(&sum))
            .await
            .unwrap();
        assert!(p.location.ends_with("shard-00000.mcap") && p.etag.is_none());
        assert!(!p.adopted && p.summary == sum);
        assert_eq!(out.read("shard-00000.mcap").await.unwrap(), b"shard");
        assert!(!local.exists());
        let stored = out.stat("shard-00000.mcap").await.unwrap();
        assert_eq!(
            (stored.bytes, stored.sha256.as_deref()),
            (5, Some(&*sum.sha256))
        );

        use std::os::unix::fs::MetadataExt;
        let ino = || {
            std::fs::metadata(d.path().join("out/shard-00000.mcap"))
                .unwrap()
                .ino()
        };
        let first = ino();
        // The same bytes again (a second attempt): accepted, and the first file stays.
        let (local, sum) = shard(b"shard");
        let p = out
            .publish(&local, "shard-00000.mcap", "w-2-a2", claim(&sum))
            .await
            .unwrap();
        assert!(p.adopted && p.summary == sum);
        assert_eq!(ino(), first);
        // Other bytes, and what is there is no shard: refused, naming it and the way out, and
        // the file there is untouched.
        let (local, sum) = shard(b"other");
        let e = out
            .publish(&local, "shard-00000.mcap", "w-3-a3", claim(&sum))
            .await
            .unwrap_err();
        assert!(matches!(e, OutputError::Taken { .. }), "{e}");
        let text = e.to_string();
        let there = d.path().join("out/shard-00000.mcap");
        assert!(
            text.contains(&format!("move or delete {}", there.display()))
                && text.contains("not a whole shard"),
            "{text}"
        );
        assert_eq!(ino(), first);
        assert_eq!(out.read("shard-00000.mcap").await.unwrap(), b"shard");
        // No temporary file is left behind.
        let names: Vec<_> = std::fs::read_dir(d.path().join("out"))
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, ["shard-00000.mcap"]);
    }

    /// Each way of placing a file, on the test's own filesystem (no special mount): it puts
    /// the bytes at the name, and on a taken name it changes nothing and says so.
    #[test]
    fn every_placement_places_a_file_and_none_replaces_one() {
        let d = tempfile::tempdir().unwrap();
        for how in PLACEMENTS {
            let (src, dest) = (d.path().join("src"), d.path().join(format!("{how:?}")));
            std::fs::write(&src, b"new bytes").unwrap();
            let placed = place(&[how], |h| h.apply(&src, &dest)).unwrap_or_else(|e| {
                panic!("{how:?} on the test's filesystem: {e}");
            });
            assert_eq!(placed, Placed::New(how));
            assert_eq!(std::fs::read(&dest).unwrap(), b"new bytes", "{how:?}");
            // A rename takes the source; the others leave it.
            assert_eq!(src.exists(), how != Placement::RenameNoReplace, "{how:?}");

            // A new file (a link shares the first one's bytes).
            let _ = std::fs::remove_file(&src);
            std::fs::write(&src, b"late bytes").unwrap();
            let placed = place(&[how], |h| h.apply(&src, &dest)).unwrap();
            assert_eq!(placed, Placed::Taken, "{how:?}");
            assert_eq!(std::fs::read(&dest).unwrap(), b"new bytes", "{how:?}");
            assert_eq!(std::fs::read(&src).unwrap(), b"late bytes", "{how:?}");
        }
    }

    /// The choice among the ways, with answers a filesystem without links gives (vfat: EPERM;
    /// without rename2: EINVAL), which the test's own filesystem would not.
    #[test]
    fn an_unsupported_placement_hands_over_to_the_next_and_a_real_failure_stops() {
        let errno = io::Error::from_raw_os_error;
        let run = |answers: &[(Placement, i32)]| {
            let mut tried = Vec::new();
            let r = place(&PLACEMENTS, |how| {
                tried.push(how);
                match answers.iter().find(|(h, _)| *h == how) {
                    Some((_, 0)) | None => Ok(()),
                    Some((_, e)) => Err(errno(*e)),
                }
            });
            (r.map_err(|e| e.raw_os_error()), tried)
        };
        use Placement::*;
        // vfat: no links, but a no-replace rename.
        assert_eq!(
            run(&[(HardLink, libc::EPERM)]),
            (
                Ok(Placed::New(RenameNoReplace)),
                vec![HardLink, RenameNoReplace]
            )
        );
        // A FUSE mount with neither: the exclusive copy.
        assert_eq!(
            run(&[(HardLink, libc::ENOSYS), (RenameNoReplace, libc::EINVAL)]),
            (Ok(Placed::New(ExclusiveCopy)), PLACEMENTS.to_vec())
        );
        // A taken name is the end, whichever way found it.
        assert_eq!(
            run(&[(HardLink, libc::EPERM), (RenameNoReplace, libc::EEXIST)]),
            (Ok(Placed::Taken), vec![HardLink, RenameNoReplace])
        );
        // A failure that is not "unsupported" is reported, not worked around.
        assert_eq!(
            run(&[(HardLink, libc::EIO)]),
            (Err(Some(libc::EIO)), vec![HardLink])
        );
        assert_eq!(
            run(&[(HardLink, libc::EPERM), (RenameNoReplace, libc::ENOSPC)]),
            (Err(Some(libc::ENOSPC)), vec![HardLink, RenameNoReplace])
        );
    }

    #[test]
    fn a_failed_directory_sync_is_an_error_unless_the_filesystem_has_none() {
        let d = tempfile::tempdir().unwrap();
        sync_dir(d.path()).unwrap();
        // Before, a directory that could not be opened or synced was passed over in silence.
        assert!(sync_dir(&d.path().join("gone")).is_err());
        let errno = io::Error::from_raw_os_error;
        assert_eq!(
            dir_synced(Err(errno(libc::EIO)))
                .unwrap_err()
                .raw_os_error(),
            Some(libc::EIO)
        );
        dir_synced(Err(errno(libc::EINVAL))).unwrap();
    }

    /// A two-object shard (cubes `a` and `b`) labelled for real, as shard 3 of a job.
    fn labelled_shard(dir: &Path) -> (PathBuf, ShardSummary) {
        use crate::shard::{label_shard, shard_provenance, Input, MeshSource};
        const CUBE: &str = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0 0 1\nv 1 0 1\nv 1 1 1\n\
            v 0 1 1\nf 1 3 2\nf 1 4 3\nf 5 6 7\nf 5 7 8\nf 1 2 6\nf 1 6 5\nf 2 3 7\nf 2 7 6\n\
            f 3 4 8\nf 3 8 7\nf 4 1 5\nf 4 5 8\n";
        let mut params = uop_labeler::Params {
            orientation_sampling: uop_labeler::params::OrientationSampling::Sphere,
            drops: 8,
            surface_points: 300,
            ..Default::default()
        };
        params.views.views = 1;
        params.views.points = 64;
        let json = serde_json::to_string(&params).unwrap();
        let meta = shard_provenance(3, &json, &params.hash_hex(), params.seed);
        std::fs::create_dir_all(dir).unwrap();
        let writer = ShardWriter::create(dir, "shard-00003.mcap", meta).unwrap();
        let inputs = ["a", "b"].map(|id| Input {
            object_id: id.into(),
            rel_path: format!("set/{id}.obj"),
            source: "set".into(),
            mesh: MeshSource::Bytes(CUBE.as_bytes().to_vec()),
            alone: false,
        });
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let done = label_shard(
            inputs,
            &params,
            writer,
            &pool,
            &std::sync::atomic::AtomicBool::new(false),
            None,
            |_| {},
            |_, _| {},
        )
        .unwrap()
        .unwrap();
        (done.path, done.summary)
    }

    /// `src` written again as `dir/name`, with its provenance and objects changed by `edit`:
    /// what an earlier attempt (another version, another order, another job) left there.
    fn rewritten(
        src: &Path,
        dir: &Path,
        name: &str,
        edit: impl FnOnce(&mut ShardProvenance, &mut Vec<ObjectRecord>),
    ) -> Vec<u8> {
        let r = ShardReader::open(src).unwrap();
        let m = r.metadata().unwrap().clone();
        let mut records = r.read_objects().into_result().unwrap();
        let mut meta = ShardProvenance {
            shard_index: m.shard_index,
            generator_version: m.generator_version,
            params_json: m.params_json,
            params_sha256: m.params_sha256,
            seed: m.seed,
        };
        edit(&mut meta, &mut records);
        std::fs::create_dir_all(dir).unwrap();
        let mut w = ShardWriter::create(dir, name, meta).unwrap();
        for rec in &records {
            w.write(rec).unwrap();
        }
        w.finish().unwrap();
        std::fs::read(dir.join(name)).unwrap()
    }

    /// What an earlier attempt can have left under the shard's name, and whether it stands
    /// for the shard: a directory output and an object store decide alike.
    #[tokio::test]
    async fn a_file_at_the_name_is_adopted_only_when_it_verifies_as_this_shard() {
        let d = tempfile::tempdir().unwrap();
        let (made, own) = labelled_shard(&d.path().join("made"));
        let seed = uop_labeler::Params::default().seed;
        let name = "shard-00003.mcap";
        let orphans = d.path().join("orphans");
        let older = rewritten(&made, &orphans, "older", |m, recs| {
            m.generator_version = "uop-labeler 0.0.1".into();
            recs.reverse();
        });
        assert_ne!(sha256_hex(&older), own.sha256, "other bytes");
        let bytes = std::fs::read(&made).unwrap();
        let refused: Vec<(&str, Vec<u8>)> = vec![
            (
                "shard index",
                rewritten(&made, &orphans, "index", |m, _| m.shard_index = 4),
            ),
            (
                "parameter hash",
                rewritten(&made, &orphans, "params", |m, _| {
                    m.params_sha256 = "0".repeat(64)
                }),
            ),
            (
                "seed",
                rewritten(&made, &orphans, "seed", |m, _| m.seed += 1),
            ),
            (
                "it holds 1 objects, this attempt wrote 2",
                rewritten(&made, &orphans, "fewer", |_, recs| recs.truncate(1)),
            ),
            ("not a whole shard", bytes[..bytes.len() / 2].to_vec()),
        ];
        let store: Arc<dyn ObjectStore> = Arc::new(object_store::memory::InMemory::new());
        let outputs = [
            Output::Dir(d.path().join("out")),
            Output::Store {
                store: store.clone(),
                prefix: "run".into(),
                url: "s3://bucket/run".into(),
            },
        ];
        for out in &outputs {
            let put_there = |bytes: Vec<u8>| async move {
                match out {
                    Output::Dir(dir) => {
                        std::fs::create_dir_all(dir).unwrap();
                        std::fs::write(dir.join(name), bytes).unwrap()
                    }
                    Output::Store { store, prefix, .. } => {
                        store
                            .put(&Output::key(prefix, name), bytes.into())
                            .await
                            .unwrap();
                    }
                }
            };
            let publish = |tag: &'static str| {
                let local = d.path().join(format!("local-{tag}"));
                std::fs::copy(&made, &local).unwrap();
                let own = own.clone();
                async move {
                    let r = out
                        .publish(
                            &local,
                            name,
                            tag,
                            Claim {
                                summary: &own,
                                seed,
                            },
                        )
                        .await;
                    (r, local)
                }
            };
            for (why, file) in &refused {
                put_there(file.clone()).await;
                let (r, local) = publish("w-a2").await;
                let e = r.unwrap_err();
                let text = e.to_string();
                assert!(
                    matches!(e, OutputError::Taken { .. })
                        && text.contains(why)
                        && text.contains(&format!("move or delete {}", out.location(name))),
                    "{out:?}: {text}"
                );
                assert!(local.exists(), "the caller removes its own file");
                assert_eq!(&out.read(name).await.unwrap(), file, "{out:?}: untouched");
                match out {
                    Output::Dir(dir) => std::fs::remove_file(dir.join(name)).unwrap(),
                    Output::Store { store, prefix, .. } => {
                        store.delete(&Output::key(prefix, name)).await.unwrap()
                    }
                }
            }
            // An earlier version's shard of the same objects, in another order: adopted, and
            // the completion is to report it, not this attempt's bytes.
            put_there(older.clone()).await;
            let (r, local) = publish("w-a3").await;
            let p = r.unwrap();
            assert!(p.adopted, "{out:?}");
            assert_eq!(p.summary.sha256, sha256_hex(&older), "{out:?}");
            assert_eq!(p.summary.bytes, older.len() as u64);
            assert_eq!(p.summary.generator_version, "uop-labeler 0.0.1");
            assert_eq!(p.summary.file, name);
            assert_eq!(
                (p.summary.shard_index, &p.summary.params_sha256),
                (3, &own.params_sha256)
            );
            let (mut there, mut here) = (p.summary.object_ids.clone(), own.object_ids.clone());
            there.sort();
            here.sort();
            assert_eq!(there, here);
            assert_eq!(out.read(name).await.unwrap(), older, "{out:?}: untouched");
            assert!(!local.exists());
            // What the coordinator will check the completion against agrees with it.
            let stored = out.stat(name).await.unwrap();
            assert_eq!(stored.bytes, p.summary.bytes);
            match out {
                Output::Dir(_) => assert_eq!(stored.sha256, Some(p.summary.sha256.clone())),
                Output::Store { .. } => assert!(stored.etag.is_some() && stored.etag == p.etag),
            }
        }
        // Nothing of the checks is left in the scratch directory.
        let left: Vec<_> = std::fs::read_dir(d.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n.ends_with(".found"))
            .collect();
        assert!(left.is_empty(), "{left:?}");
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

    #[tokio::test]
    async fn a_file_is_copied_into_a_directory_whole_and_replaces_the_name() {
        let d = tempfile::tempdir().unwrap();
        let out = Output::parse(d.path().join("out").to_str().unwrap()).unwrap();
        let local = d.path().join("m.json");
        std::fs::write(&local, b"[1]").unwrap();
        let at = out.write_file("manifest.json", &local).await.unwrap();
        assert_eq!(std::fs::read(&at).unwrap(), b"[1]");
        std::fs::write(&local, b"[1, 2]").unwrap();
        out.write_file("manifest.json", &local).await.unwrap();
        assert_eq!(out.read("manifest.json").await.unwrap(), b"[1, 2]");
        assert!(
            std::fs::exists(&local).unwrap(),
            "the local copy is the caller's"
        );
        // A missing local file leaves the name as it was and no temporary file behind.
        let e = out
            .write_file("manifest.json", &d.path().join("gone"))
            .await
            .unwrap_err();
        assert!(e.to_string().contains("manifest.json"), "{e}");
        assert_eq!(out.read("manifest.json").await.unwrap(), b"[1, 2]");
        let names: Vec<_> = std::fs::read_dir(d.path().join("out"))
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, ["manifest.json"]);
    }
}
