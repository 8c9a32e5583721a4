//! The worker's life: connect (with backoff), register, lease, label, commit, repeat.

use crate::output::Output;
use crate::shard::{label_objects, write_shard, Input};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;
use thiserror::Error;
use tokio::sync::watch;
use tonic::codegen::InterceptedService;
use tonic::transport::{Channel, ClientTlsConfig, Endpoint};
use tonic::{Code, Request, Status};
use uop_proto::farm::v1 as pb;
use uop_proto::farm::v1::farm_client::FarmClient;

#[derive(Debug, Error)]
pub enum WorkerError {
    #[error("coordinator {url} unreachable for {secs} s: {last}{hint}")]
    Unreachable {
        url: String,
        secs: u64,
        last: String,
        hint: &'static str,
    },
    #[error("invalid coordinator URL {0}")]
    Url(String),
    #[error("TLS with coordinator {url}: {reason}")]
    Tls { url: String, reason: String },
    #[error("coordinator refused: {0}")]
    Refused(String),
    #[error("job parameters: {0}")]
    Params(String),
    #[error(transparent)]
    Output(#[from] crate::output::OutputError),
    #[error("scratch directory {path}: {source}")]
    Scratch {
        path: String,
        #[source]
        source: std::io::Error,
    },
}

#[derive(Debug, Clone)]
pub struct WorkerConfig {
    pub coordinator: String,
    pub token: Option<String>,
    pub name: String,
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

#[derive(Clone)]
struct Auth(Option<tonic::metadata::MetadataValue<tonic::metadata::Ascii>>);

impl tonic::service::Interceptor for Auth {
    fn call(&mut self, mut req: Request<()>) -> Result<Request<()>, Status> {
        if let Some(v) = &self.0 {
            req.metadata_mut().insert("authorization", v.clone());
        }
        Ok(req)
    }
}

type Client = FarmClient<InterceptedService<Channel, Auth>>;

fn retryable(s: &Status) -> bool {
    matches!(
        s.code(),
        Code::Unavailable | Code::DeadlineExceeded | Code::Unknown | Code::Cancelled
    )
}

/// Calls `f` until it succeeds, backing off exponentially while the coordinator is unreachable.
async fn with_retry<T, F, Fut>(cfg: &WorkerConfig, what: &str, mut f: F) -> Result<T, WorkerError>
where
    F: FnMut() -> Fut,
    Fut: std::future::Future<Output = Result<T, Status>>,
{
    let start = std::time::Instant::now();
    let mut delay = Duration::from_millis(200);
    loop {
        match f().await {
            Ok(v) => return Ok(v),
            // A certificate the other side rejects stays rejected: retrying would only hide it.
            Err(s) if retryable(&s) => {
                if let Some(reason) = tls_cause(&s) {
                    return Err(WorkerError::Tls {
                        url: cfg.coordinator.clone(),
                        reason,
                    });
                }
                if start.elapsed() > cfg.retry_for {
                    return Err(WorkerError::Unreachable {
                        url: cfg.coordinator.clone(),
                        secs: cfg.retry_for.as_secs(),
                        last: status_chain(&s),
                        hint: hint(cfg, &s),
                    });
                }
                tracing::warn!(
                    "{what}: coordinator unreachable ({}), retrying in {delay:?}",
                    status_chain(&s)
                );
                tokio::time::sleep(delay).await;
                delay = (delay * 2).min(Duration::from_secs(10));
            }
            Err(s) => {
                return Err(WorkerError::Refused(format!(
                    "{what}: {}{}",
                    status_chain(&s),
                    hint(cfg, &s)
                )))
            }
        }
    }
}

/// What a TLS mismatch looks like from here, where the error alone does not say it.
fn hint(cfg: &WorkerConfig, s: &Status) -> &'static str {
    let t = status_chain(s);
    let closed =
        t.contains("connection closed") || t.contains("reset") || t.contains("broken pipe");
    if cfg.tls.is_none() && (closed || t.contains("h2 protocol")) {
        " (a plain-text client talking to a TLS port reads like this: if the coordinator \
         serves TLS, use an https:// URL and --tls-ca)"
    } else if cfg.tls.is_some() && closed {
        // TLS 1.3 checks a client certificate after the client's handshake is done, so a
        // refusal often arrives as a closed connection rather than as an alert.
        " (over TLS: a coordinator that requires client certificates closes the connection \
         of a worker without a trusted one; check --tls-cert and --tls-key)"
    } else {
        ""
    }
}

/// The rustls error behind a failed call, if TLS is what failed.
pub fn tls_cause(s: &Status) -> Option<String> {
    let mut cur: Option<&(dyn std::error::Error + 'static)> = std::error::Error::source(s);
    while let Some(e) = cur {
        if let Some(r) = e.downcast_ref::<rustls::Error>() {
            return Some(r.to_string());
        }
        // io::Error::source skips the error it wraps, and tokio-rustls wraps rustls' there.
        if let Some(io) = e.downcast_ref::<std::io::Error>() {
            if let Some(r) = io.get_ref().and_then(|i| i.downcast_ref::<rustls::Error>()) {
                return Some(r.to_string());
            }
        }
        cur = e.source();
    }
    // h2 keeps an alert that arrives after the handshake only as text.
    let text = status_chain(s);
    if !text.contains("received fatal alert") {
        return None;
    }
    let why = if text.contains("CertificateRequired") {
        " (the coordinator requires a client certificate: give --tls-cert and --tls-key)"
    } else if [
        "UnknownCA",
        "BadCertificate",
        "CertificateUnknown",
        "DecryptError",
    ]
    .iter()
    .any(|a| text.contains(a))
    {
        " (the coordinator does not trust this client certificate)"
    } else {
        ""
    };
    Some(format!("{text}{why}"))
}

/// A status's message and the causes under it ("transport error" alone says little).
pub fn status_chain(s: &Status) -> String {
    let mut out = s.message().to_string();
    let mut cur: Option<&(dyn std::error::Error + 'static)> = std::error::Error::source(s);
    while let Some(e) = cur {
        let m = e.to_string();
        if !out.contains(&m) {
            out.push_str(": ");
            out.push_str(&m);
        }
        cur = e.source();
    }
    out
}

/// The channel to the coordinator; TLS when the URL is `https://`.
pub fn endpoint(url: &str, tls: Option<&ClientTlsConfig>) -> Result<Endpoint, WorkerError> {
    let mut endpoint = Endpoint::from_shared(url.to_string())
        .map_err(|_| WorkerError::Url(url.to_string()))?
        .connect_timeout(Duration::from_secs(5))
        .tcp_nodelay(true)
        .tcp_keepalive(Some(Duration::from_secs(30)));
    let https = endpoint.uri().scheme_str() == Some("https");
    match (https, tls) {
        (true, Some(tls)) => {
            endpoint = endpoint
                .tls_config(tls.clone())
                .map_err(|e| WorkerError::Tls {
                    url: url.to_string(),
                    reason: e.to_string(),
                })?;
        }
        (true, None) => {
            return Err(WorkerError::Tls {
                url: url.to_string(),
                reason: "an https:// URL needs TLS settings".into(),
            })
        }
        (false, Some(_)) => {
            return Err(WorkerError::Tls {
                url: url.to_string(),
                reason: "TLS options were given for a plain-text http:// URL; use https://".into(),
            })
        }
        (false, None) => {}
    }
    Ok(endpoint)
}

fn client(cfg: &WorkerConfig) -> Result<Client, WorkerError> {
    let endpoint = endpoint(&cfg.coordinator, cfg.tls.as_ref())?;
    let auth = match &cfg.token {
        Some(t) => Some(
            format!("Bearer {t}")
                .parse()
                .map_err(|_| WorkerError::Refused("token is not valid ASCII".into()))?,
        ),
        None => None,
    };
    // Lazy: the first call connects, and failed connections are retried by `with_retry`.
    Ok(
        FarmClient::with_interceptor(endpoint.connect_lazy(), Auth(auth))
            .max_decoding_message_size(256 << 20)
            .max_encoding_message_size(256 << 20),
    )
}

/// What ended a worker's run.
#[derive(Debug, PartialEq, Eq)]
pub enum Exit {
    /// The coordinator says every shard is done.
    Finished,
    /// A shutdown was requested; the current lease was released.
    Stopped,
}

pub async fn run(
    cfg: WorkerConfig,
    mut shutdown: watch::Receiver<bool>,
) -> Result<Exit, WorkerError> {
    let mut c = client(&cfg)?;
    let reg = with_retry(&cfg, "register", || {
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
        serde_json::from_str(&job.params_json).map_err(|e| WorkerError::Params(e.to_string()))?;
    params
        .validate()
        .map_err(|e| WorkerError::Params(e.to_string()))?;
    let output = Output::parse(&job.output)?;
    std::fs::create_dir_all(&cfg.scratch).map_err(|source| WorkerError::Scratch {
        path: cfg.scratch.display().to_string(),
        source,
    })?;
    let pool = Arc::new(
        rayon::ThreadPoolBuilder::new()
            .num_threads(cfg.threads.max(1))
            .build()
            .map_err(|e| WorkerError::Params(e.to_string()))?,
    );
    tracing::info!(worker = %worker_id, output = %output.describe(), "registered");

    loop {
        if *shutdown.borrow() {
            return Ok(Exit::Stopped);
        }
        let lease = with_retry(&cfg, "lease", || {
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

        // Heartbeats: renew at a third of the lease; a refusal means the shard was lost.
        let cancel = Arc::new(AtomicBool::new(false));
        let renew_every = Duration::from_millis((job.lease_ms / 3).max(50));
        let hb = {
            let mut c = c.clone();
            let cancel = cancel.clone();
            let worker_id = worker_id.clone();
            tokio::spawn(async move {
                loop {
                    tokio::time::sleep(renew_every).await;
                    let req = pb::RenewRequest {
                        worker_id: worker_id.clone(),
                        shard,
                        attempt,
                    };
                    match c.renew(req).await {
                        Ok(_) => {}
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
            &cfg, &mut c, &worker_id, &job, &params, &pool, &output, &lease, &cancel,
        )
        .await;
        hb.abort();
        stop_watch.abort();
        let stopping = *shutdown.borrow();
        match result {
            Ok(Some(req)) => {
                let r = with_retry(&cfg, "complete", || {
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
    c: &mut Client,
    worker_id: &str,
    job: &pb::Job,
    params: &uop_labeler::Params,
    pool: &Arc<rayon::ThreadPool>,
    output: &Output,
    lease: &pb::LeaseResponse,
    cancel: &Arc<AtomicBool>,
) -> Result<Option<pb::CompleteRequest>, WorkerError> {
    let mut inputs = Vec::with_capacity(lease.objects.len());
    for o in &lease.objects {
        if cancel.load(Ordering::Relaxed) {
            return Ok(None);
        }
        let bytes = match &cfg.mesh_root {
            Some(root) => tokio::fs::read(root.join(&o.rel_path))
                .await
                .map_err(|e| format!("{}: {e}", o.rel_path)),
            None => fetch(cfg, c, worker_id, &o.object_id).await?,
        };
        inputs.push(Input {
            object_id: o.object_id.clone(),
            rel_path: o.rel_path.clone(),
            source: o.source.clone(),
            bytes,
        });
    }
    let params = params.clone();
    let pool = pool.clone();
    let cancel2 = cancel.clone();
    let scratch = cfg.scratch.clone();
    let (shard, job2) = (lease.shard, job.clone());
    let written = tokio::task::spawn_blocking(move || {
        let (records, failures) = label_objects(&inputs, &params, &pool, &cancel2)?;
        Some(
            write_shard(
                &scratch,
                shard,
                &job2.params_json,
                &job2.params_sha256,
                job2.seed,
                &records,
            )
            .map(|info| (info, failures)),
        )
    })
    .await
    .map_err(|e| WorkerError::Params(format!("labelling task: {e}")))?;
    let Some(written) = written else {
        return Ok(None);
    };
    let (info, failures) = written.map_err(|e| WorkerError::Params(e.to_string()))?;
    if cancel.load(Ordering::Relaxed) {
        let _ = std::fs::remove_file(&info.path);
        return Ok(None);
    }
    let name = uop_dataset::shard_file_name(lease.shard as u64);
    let location = output.publish(&info.path, &name).await?;
    Ok(Some(pb::CompleteRequest {
        worker_id: worker_id.to_string(),
        shard: lease.shard,
        attempt: lease.attempt,
        location,
        sha256: info.sha256,
        bytes: info.bytes,
        objects: info.objects as u32,
        views: info.views as u32,
        failures: failures
            .into_iter()
            .map(|f| pb::ObjectFailure {
                object_id: f.object_id,
                rel_path: f.rel_path,
                reason: f.reason,
            })
            .collect(),
    }))
}

/// A mesh's bytes from the coordinator; a missing mesh is the object's failure, not the shard's.
async fn fetch(
    cfg: &WorkerConfig,
    c: &mut Client,
    worker_id: &str,
    object_id: &str,
) -> Result<Result<Vec<u8>, String>, WorkerError> {
    let result = with_retry(cfg, "fetch mesh", || {
        let mut c = c.clone();
        let req = pb::FetchMeshRequest {
            worker_id: worker_id.to_string(),
            object_id: object_id.to_string(),
        };
        async move {
            let mut stream = match c.fetch_mesh(req).await {
                Ok(s) => s.into_inner(),
                Err(s) if s.code() == Code::NotFound => return Ok(Err(s.message().to_string())),
                Err(s) => return Err(s),
            };
            let mut out = Vec::new();
            while let Some(chunk) = stream.message().await? {
                if out.is_empty() && chunk.total_bytes > 0 {
                    out.reserve(chunk.total_bytes.min(1 << 30) as usize);
                }
                out.extend_from_slice(&chunk.data);
            }
            Ok(Ok(out))
        }
    })
    .await?;
    Ok(result)
}
