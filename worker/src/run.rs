//! The worker's life: connect (with backoff), register, lease, label, commit, repeat.

use crate::error::WorkerError;
use crate::lease::LeaseClock;
use crate::output::Output;
use crate::shard::{label_shard, shard_meta, Input, Mesh};
use crate::transport::{client, with_retry, Client, Link};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::sync::watch;
use tonic::transport::ClientTlsConfig;
use tonic::Code;
use uop_proto::farm::v1 as pb;

/// How a worker reaches its coordinator and works.
#[derive(Debug, Clone)]
pub struct WorkerConfig {
    /// The coordinator URL (`http://` or `https://`).
    pub coordinator: String,
    /// The shared token, if the coordinator requires one.
    pub token: Option<String>,
    /// Name shown in the coordinator's status.
    pub name: String,
    /// Labelling threads.
    pub threads: usize,
    /// Where shards are assembled before they are published.
    pub scratch: PathBuf,
    /// Give up when the coordinator has been unreachable this long.
    pub retry_for: Duration,
    /// Read meshes from here instead of fetching them from the coordinator.
    pub mesh_root: Option<PathBuf>,
    /// TLS settings for an `https://` coordinator (trusted CA, client certificate, name).
    pub tls: Option<ClientTlsConfig>,
}

/// What ended a worker's run.
#[derive(Debug, PartialEq, Eq)]
pub enum Exit {
    /// The coordinator says every shard is done.
    Finished,
    /// A shutdown was requested; the current lease was released.
    Stopped,
}

impl WorkerConfig {
    fn link(&self) -> Link {
        Link {
            url: self.coordinator.clone(),
            token: self.token.clone(),
            tls: self.tls.clone(),
            retry_for: self.retry_for,
        }
    }
}

/// Registers with the coordinator and works on leased shards until the run is finished or
/// `shutdown` turns true (the current lease is then released).
pub async fn run(
    cfg: WorkerConfig,
    mut shutdown: watch::Receiver<bool>,
) -> Result<Exit, WorkerError> {
    let link = cfg.link();
    let mut c = client(&link)?;
    let reg = with_retry(&link, "register", || {
        let mut c = c.clone();
        let req = pb::RegisterRequest {
            name: cfg.name.clone(),
            threads: cfg.threads as u32,
            version: env!("CARGO_PKG_VERSION").to_string(),
        };
        async move { c.register(req).await.map(|r| r.into_inner()) }
    })
    .await?;
    let job = reg
        .job
        .ok_or_else(|| WorkerError::Refused("register returned no job".into()))?;
    let worker_id = reg.worker_id;
    let params: uop_labeler::Params =
        serde_json::from_str(&job.params_json).map_err(WorkerError::ParamsJson)?;
    params.validate()?;
    let output = Output::parse(&job.output)?;
    std::fs::create_dir_all(&cfg.scratch).map_err(|source| WorkerError::Scratch {
        path: cfg.scratch.display().to_string(),
        source,
    })?;
    let threads = cfg.threads.max(1);
    let pool = Arc::new(
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .map_err(|source| WorkerError::Pool { threads, source })?,
    );
    tracing::info!(worker = %worker_id, output = %output.describe(), "registered");

    loop {
        if *shutdown.borrow() {
            return Ok(Exit::Stopped);
        }
        let mut sent = Instant::now();
        let lease = with_retry(&link, "lease", || {
            sent = Instant::now();
            let mut c = c.clone();
            let req = pb::LeaseRequest {
                worker_id: worker_id.clone(),
            };
            async move { c.lease(req).await.map(|r| r.into_inner()) }
        })
        .await?;
        match pb::lease_response::Outcome::try_from(lease.outcome) {
            Ok(pb::lease_response::Outcome::Finished) => return Ok(Exit::Finished),
            Ok(pb::lease_response::Outcome::Leased) => {}
            _ => {
                let wait = Duration::from_millis(lease.retry_after_ms.clamp(100, 10_000));
                tokio::select! {
                    _ = tokio::time::sleep(wait) => {}
                    _ = shutdown.changed() => {}
                }
                continue;
            }
        }
        let (shard, attempt) = (lease.shard, lease.attempt);
        tracing::info!(
            shard,
            attempt,
            objects = lease.objects.len(),
            duplicate = lease.duplicate,
            "working on shard"
        );

        // Heartbeats: renew at a third of the lease; a refusal means the shard was lost, and so
        // does a deadline passed without a renewal (a partition, a frozen process).
        let cancel = Arc::new(AtomicBool::new(false));
        let clock = Arc::new(LeaseClock::new(sent, Duration::from_millis(job.lease_ms)));
        let renew_every = Duration::from_millis((job.lease_ms / 3).max(50));
        let hb = {
            let mut c = c.clone();
            let cancel = cancel.clone();
            let clock = clock.clone();
            let worker_id = worker_id.clone();
            tokio::spawn(async move {
                loop {
                    tokio::time::sleep(renew_every.min(clock.remaining())).await;
                    if clock.lapsed() {
                        tracing::warn!(shard, "lease deadline passed without a renewal");
                        cancel.store(true, Ordering::Relaxed);
                        return;
                    }
                    let req = pb::RenewRequest {
                        worker_id: worker_id.clone(),
                        shard,
                        attempt,
                    };
                    let sent = Instant::now();
                    // A renewal that hangs (a partition) must not hold up the next one.
                    let answer = tokio::time::timeout(renew_every, c.renew(req))
                        .await
                        .unwrap_or_else(|_| {
                            Err(tonic::Status::deadline_exceeded("no answer to the renewal"))
                        });
                    match answer {
                        Ok(_) => clock.renewed(sent),
                        Err(s)
                            if s.code() == Code::FailedPrecondition
                                || s.code() == Code::NotFound =>
                        {
                            tracing::warn!(shard, "lease lost: {}", s.message());
                            cancel.store(true, Ordering::Relaxed);
                            return;
                        }
                        Err(s) => {
                            tracing::warn!(shard, "renew failed, will retry: {}", s.message())
                        }
                    }
                }
            })
        };
        let stop_watch = {
            let cancel = cancel.clone();
            let mut sd = shutdown.clone();
            tokio::spawn(async move {
                while sd.changed().await.is_ok() {
                    if *sd.borrow() {
                        cancel.store(true, Ordering::Relaxed);
                        return;
                    }
                }
            })
        };

        let result = work_on(
            &cfg, &link, &mut c, &worker_id, &job, &params, &pool, &output, &lease, &cancel, &clock,
        )
        .await;
        hb.abort();
        stop_watch.abort();
        let stopping = *shutdown.borrow();
        match result {
            Ok(Some(req)) => {
                let r = with_retry(&link, "complete", || {
                    let mut c = c.clone();
                    let req = req.clone();
                    async move { c.complete(req).await }
                })
                .await;
                match r {
                    Ok(_) => tracing::info!(shard, "committed"),
                    // A duplicate or a lease lost while paused: the shard is someone else's.
                    Err(WorkerError::Refused(e)) => {
                        tracing::info!(shard, "completion refused: {e}")
                    }
                    Err(e) => return Err(e),
                }
            }
            Ok(None) if stopping => {
                let _ = c
                    .release(pb::ReleaseRequest {
                        worker_id: worker_id.clone(),
                        shard,
                        attempt,
                    })
                    .await;
                tracing::info!(shard, "released on shutdown");
                return Ok(Exit::Stopped);
            }
            Ok(None) if clock.lapsed() => {
                tracing::warn!(shard, "dropped, not published: the lease lapsed");
                // Given back rather than left to expire: a coordinator that was down meanwhile
                // has renewed it, and an expiry would count an attempt against the shard.
                let r = with_retry(&link, "release", || {
                    let mut c = c.clone();
                    let req = pb::ReleaseRequest {
                        worker_id: worker_id.clone(),
                        shard,
                        attempt,
                    };
                    async move { c.release(req).await }
                })
                .await;
                match r {
                    Ok(_) => tracing::info!(shard, "lapsed lease released"),
                    Err(WorkerError::Refused(e)) => tracing::info!(shard, "release refused: {e}"),
                    Err(e) => return Err(e),
                }
            }
            Ok(None) => tracing::warn!(shard, "dropped: lease lost"),
            Err(e) => {
                tracing::error!(shard, "shard failed: {e}");
                let _ = c
                    .fail(pb::FailRequest {
                        worker_id: worker_id.clone(),
                        shard,
                        attempt,
                        error: e.to_string(),
                    })
                    .await;
            }
        }
        if stopping {
            return Ok(Exit::Stopped);
        }
    }
}

#[allow(clippy::too_many_arguments)]
async fn work_on(
    cfg: &WorkerConfig,
    link: &Link,
    c: &mut Client,
    worker_id: &str,
    job: &pb::Job,
    params: &uop_labeler::Params,
    pool: &Arc<rayon::ThreadPool>,
    output: &Output,
    lease: &pb::LeaseResponse,
    cancel: &Arc<AtomicBool>,
    clock: &LeaseClock,
) -> Result<Option<pb::CompleteRequest>, WorkerError> {
    let mut inputs = Vec::with_capacity(lease.objects.len());
    for o in &lease.objects {
        if cancel.load(Ordering::Relaxed) {
            return Ok(None);
        }
        let mesh = match &cfg.mesh_root {
            // Read here rather than as `Mesh::File`, so failures name the catalog path, not
            // where this machine keeps the file.
            Some(root) => match tokio::fs::read(root.join(&o.rel_path)).await {
                Ok(bytes) => Mesh::Bytes(bytes),
                Err(e) => Mesh::Unavailable(format!("{}: {e}", o.rel_path)),
            },
            None => fetch(link, c, worker_id, &o.object_id).await?.into(),
        };
        inputs.push(Input {
            object_id: o.object_id.clone(),
            rel_path: o.rel_path.clone(),
            source: o.source.clone(),
            mesh,
        });
    }
    let shard = lease.shard;
    let name = uop_dataset::shard_file_name(shard as u64);
    let meta = shard_meta(shard as u64, &job.params_json, &job.params_sha256, job.seed);
    let (scratch, file_name) = (cfg.scratch.clone(), name.clone());
    let params = params.clone();
    let pool = pool.clone();
    let cancel2 = cancel.clone();
    let written = tokio::task::spawn_blocking(move || {
        let writer = uop_dataset::ShardWriter::create(&scratch, &file_name, meta)?;
        label_shard(&inputs, &params, writer, &pool, &cancel2, |_| {})
    })
    .await?
    .map_err(|source| WorkerError::Shard { shard, source })?;
    let Some(written) = written else {
        return Ok(None);
    };
    let info = written.info;
    // Past the deadline the shard may be someone else's: publishing now could only race them.
    if cancel.load(Ordering::Relaxed) || clock.lapsed() {
        let _ = std::fs::remove_file(&info.path);
        return Ok(None);
    }
    let attempt_tag = format!("{worker_id}-s{shard}-a{}", lease.attempt);
    let published = output
        .publish(&info.path, &name, &attempt_tag, &info.sha256)
        .await?;
    Ok(Some(pb::CompleteRequest {
        worker_id: worker_id.to_string(),
        shard,
        attempt: lease.attempt,
        location: published.location,
        etag: published.etag.unwrap_or_default(),
        generator_version: info.generator_version,
        sha256: info.sha256,
        bytes: info.bytes,
        objects: info.objects as u32,
        views: info.views as u32,
        failures: written.failures,
        audit: info.audit.map(Into::into),
    }))
}

/// A mesh asked of the coordinator: its bytes, or why the coordinator has none.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Fetched {
    /// The mesh file's bytes.
    Mesh(Vec<u8>),
    /// The coordinator has no such object or cannot read its file; the object fails, the
    /// shard does not.
    Missing(String),
}

impl From<Fetched> for Mesh {
    fn from(f: Fetched) -> Mesh {
        match f {
            Fetched::Mesh(bytes) => Mesh::Bytes(bytes),
            Fetched::Missing(reason) => Mesh::Unavailable(reason),
        }
    }
}

/// A mesh's bytes from the coordinator; a missing mesh is the object's failure, not the shard's.
async fn fetch(
    link: &Link,
    c: &mut Client,
    worker_id: &str,
    object_id: &str,
) -> Result<Fetched, WorkerError> {
    with_retry(link, "fetch mesh", || {
        let mut c = c.clone();
        let req = pb::FetchMeshRequest {
            worker_id: worker_id.to_string(),
            object_id: object_id.to_string(),
        };
        async move {
            let mut stream = match c.fetch_mesh(req).await {
                Ok(s) => s.into_inner(),
                Err(s) if s.code() == Code::NotFound => {
                    return Ok(Fetched::Missing(s.message().to_string()))
                }
                Err(s) => return Err(s),
            };
            let mut out = Vec::new();
            while let Some(chunk) = stream.message().await? {
                if out.is_empty() && chunk.total_bytes > 0 {
                    out.reserve(chunk.total_bytes.min(1 << 30) as usize);
                }
                out.extend_from_slice(&chunk.data);
            }
            Ok(Fetched::Mesh(out))
        }
    })
    .await
}
