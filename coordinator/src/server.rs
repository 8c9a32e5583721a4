//! Running the coordinator: gRPC (farm, health, reflection) and the metrics endpoint.

use crate::commit::CommitStore;
use crate::group_commit::Durable;
use crate::jobs::Coordinator;
use crate::metrics::Metrics;
use crate::service::{check_token, now_ms, FarmService, RequestLimits};
use std::future::Future;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use thiserror::Error;
use tokio::net::TcpListener;
use tokio_stream::wrappers::TcpListenerStream;
use tokio_stream::StreamExt;
use tonic::transport::ServerTlsConfig;
use uop_proto::farm::v1::farm_server::FarmServer;

/// Why the coordinator's servers could not start or stopped.
#[derive(Debug, Error)]
pub enum ServeError {
    /// A listen address could not be bound.
    #[error("cannot listen on {addr}: {source}")]
    Bind {
        /// The address.
        addr: String,
        /// Why not.
        #[source]
        source: std::io::Error,
    },
    /// The gRPC server failed.
    #[error("gRPC server: {0}")]
    Transport(#[from] tonic::transport::Error),
    /// The job state could not be stored: the coordinator stopped (a restart resumes it).
    #[error("the job state could not be stored: {0}")]
    Store(String),
    /// The reflection service could not be built.
    #[error("reflection: {0}")]
    Reflection(String),
    /// The TLS settings could not be applied.
    #[error("TLS: {0}")]
    Tls(String),
    /// An open listener nobody asked for: anyone who reaches it could lease, complete and read
    /// meshes.
    #[error(
        "refusing to listen on {addr} without a token or client certificates: give --token \
         (or UOP_TOKEN), --tls-client-ca, a loopback address, or --insecure to accept an \
         unauthenticated farm on the network"
    )]
    Insecure {
        /// The address asked for.
        addr: SocketAddr,
    },
    /// The token would cross the network in plain text, where anyone on the path can read it
    /// and then act as any worker.
    #[error(
        "refusing to take the token in plain text on {addr}: anyone on the network path could \
         read it; give --tls-cert and --tls-key, a loopback address, or --insecure where the \
         network itself is private (one host's docker network)"
    )]
    PlaintextToken {
        /// The address asked for.
        addr: SocketAddr,
    },
}

/// How the coordinator serves: addresses, token, message size, TLS.
pub struct ServeConfig {
    /// The gRPC listen address.
    pub listen: SocketAddr,
    /// Where `/metrics` and `/healthz` are served (none: not served).
    pub metrics_listen: Option<SocketAddr>,
    /// The bearer token every Farm call must carry (none: no token).
    pub token: Option<String>,
    /// Maximum size of one gRPC message, bytes (workers use [`uop_proto::rpc::MAX_MESSAGE_BYTES`]).
    pub max_message_bytes: usize,
    /// TLS on the gRPC listener (server certificate, optionally required client certificates).
    pub tls: Option<ServerTlsConfig>,
    /// A plain-text listener that serves only `grpc.health.v1`: Kubernetes' native gRPC
    /// probes cannot speak TLS, and it reveals nothing but SERVING / NOT_SERVING.
    pub health_listen: Option<SocketAddr>,
    /// Whether `tls` requires client certificates (which authenticate workers as a token does).
    pub client_auth: bool,
    /// Serve a non-loopback address without a token or client certificates anyway.
    pub insecure: bool,
    /// The output: completions are checked against it, and the manifest is written to it.
    pub commits: Arc<dyn CommitStore>,
}

// The token is a secret: a debug print says only whether there is one.
impl std::fmt::Debug for ServeConfig {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ServeConfig")
            .field("listen", &self.listen)
            .field("metrics_listen", &self.metrics_listen)
            .field("token", &self.token.as_ref().map(|_| "<redacted>"))
            .field("max_message_bytes", &self.max_message_bytes)
            .field("tls", &self.tls.is_some())
            .field("health_listen", &self.health_listen)
            .field("client_auth", &self.client_auth)
            .field("insecure", &self.insecure)
            .finish_non_exhaustive()
    }
}

impl ServeConfig {
    /// Serving `listen` (and metrics on `metrics_listen`) without a token, TLS or a health
    /// listener, at the workers' message size: a farm on one machine (`uop farm local`, the
    /// coordinator benchmark). A non-loopback `listen` is still refused by
    /// [`check_exposure`](Self::check_exposure).
    pub fn plain(
        listen: SocketAddr,
        metrics_listen: Option<SocketAddr>,
        commits: Arc<dyn CommitStore>,
    ) -> Self {
        ServeConfig {
            listen,
            metrics_listen,
            token: None,
            max_message_bytes: uop_proto::rpc::MAX_MESSAGE_BYTES,
            tls: None,
            health_listen: None,
            client_auth: false,
            insecure: false,
            commits,
        }
    }

    /// Refuses, on a non-loopback address, a listener without a token or client certificates,
    /// and a token in plain text (no TLS), unless `insecure` says it is meant.
    pub fn check_exposure(&self) -> Result<(), ServeError> {
        let token = self.token.as_deref().is_some_and(|t| !t.is_empty());
        if self.listen.ip().is_loopback() {
            return Ok(());
        }
        let refusal = if !(token || self.client_auth) {
            ServeError::Insecure { addr: self.listen }
        } else if token && self.tls.is_none() {
            ServeError::PlaintextToken { addr: self.listen }
        } else {
            return Ok(());
        };
        if self.insecure {
            tracing::warn!("serving anyway (--insecure): {refusal}");
            return Ok(());
        }
        Err(refusal)
    }
}

/// Where the servers ended up listening (port 0 picks a free one).
#[derive(Debug, Clone, Copy)]
pub struct Bound {
    /// The gRPC listener.
    pub grpc: SocketAddr,
    /// The metrics listener, if any.
    pub metrics: Option<SocketAddr>,
    /// The plain-text health listener, if any.
    pub health: Option<SocketAddr>,
}

/// Binds the listeners, reports the addresses through `on_bound`, and serves until
/// `shutdown` resolves.
pub async fn serve(
    coordinator: Coordinator,
    cfg: ServeConfig,
    on_bound: impl FnOnce(Bound),
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> Result<(), ServeError> {
    serve_with(coordinator, cfg, on_bound, shutdown, |_| {}).await
}

/// [`serve`], telling `on_stopped` how many transactions the group committer made of how many
/// calls' batches once the server has stopped (what the simulation reports).
pub async fn serve_with(
    coordinator: Coordinator,
    cfg: ServeConfig,
    on_bound: impl FnOnce(Bound),
    shutdown: impl Future<Output = ()> + Send + 'static,
    on_stopped: impl FnOnce(crate::group_commit::GroupTally),
) -> Result<(), ServeError> {
    cfg.check_exposure()?;
    let metrics = Arc::new(Metrics::new());
    metrics.update(&coordinator.status_page(now_ms(), crate::jobs::Page::NONE));
    // No request is larger than a Complete of a whole shard; each RPC holds its own to less
    // (`RequestLimits`, which the service applies). Answers (a status with every failure) may be larger.
    let limits = RequestLimits::for_shard_size(coordinator.spec().shard_size);
    let decode_limit = cfg.max_message_bytes.min(limits.largest());
    let inner = Arc::new(Mutex::new(coordinator));

    // Pings on every connection: a worker that vanished without closing its connection (a
    // host gone, a partition) frees the connection and its streams within a minute.
    let mut builder = tonic::transport::Server::builder()
        .http2_keepalive_interval(Some(KEEPALIVE_INTERVAL))
        .http2_keepalive_timeout(Some(KEEPALIVE_TIMEOUT));
    if let Some(tls) = cfg.tls {
        builder = builder
            .tls_config(tls)
            .map_err(|e| ServeError::Tls(uop_proto::rpc::error_chain(&e)))?;
    }
    let (grpc, grpc_addr) = bind(cfg.listen).await?;
    let metrics_listener = match cfg.metrics_listen {
        Some(addr) => Some(bind(addr).await?),
        None => None,
    };
    let health_listener = match cfg.health_listen {
        Some(addr) => Some(bind(addr).await?),
        None => None,
    };
    let metrics_addr = metrics_listener.as_ref().map(|(_, a)| *a);

    let (health, health_service) = tonic_health::server::health_reporter();
    // Not SERVING until the farm service is mounted and listening.
    health.set_not_serving::<FarmServer<FarmService>>().await;
    let reflection = tonic_reflection::server::Builder::configure()
        .register_encoded_file_descriptor_set(uop_proto::FILE_DESCRIPTOR_SET)
        .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
        .build_v1()
        .map_err(|e| ServeError::Reflection(e.to_string()))?;

    let token: Option<Arc<str>> = cfg.token.filter(|t| !t.is_empty()).map(Arc::from);
    let service = Arc::new(FarmService::new(
        inner.clone(),
        metrics.clone(),
        cfg.commits,
    ));
    // A store that fails stops the server: memory would run ahead of what is durable.
    let mut durable = service.durable();
    let store_failed: Arc<Mutex<Option<String>>> = Arc::default();
    let noted = store_failed.clone();
    let shutdown = async move {
        tokio::select! {
            () = shutdown => {}
            d = durable.wait_for(|d| matches!(d, Durable::Failed(_))) => {
                let e = match d.as_deref() {
                    Ok(Durable::Failed(e)) => e.clone(),
                    _ => "the commit thread stopped".to_string(),
                };
                if let Ok(mut n) = noted.lock() {
                    *n = Some(e);
                }
            }
        }
    };
    // A job that finished before this start (or whose record write failed) gets its record.
    service.record_if_finished(true).await;
    // Time alone can end a run (the last leases expire into quarantine with no worker left to
    // call), so expiry is also driven here, not only by calls.
    let (ticking, finishing) = (service.clone(), service.clone());
    let ticker = tokio::spawn(async move {
        let mut every = tokio::time::interval(TICK);
        every.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        loop {
            every.tick().await;
            ticking.tick().await;
        }
    });
    let farm = tonic::service::interceptor::InterceptedService::new(
        FarmServer::from_arc(service)
            .max_decoding_message_size(decode_limit)
            .max_encoding_message_size(cfg.max_message_bytes),
        check_token(token),
    );

    if let Some((l, _)) = metrics_listener {
        let m = metrics.clone();
        let app = axum::Router::new()
            .route(
                "/metrics",
                // Renders the gauges the ticker set (at most a second old): a scrape never
                // takes the coordinator's lock, however often it comes.
                axum::routing::get(move || {
                    let m = m.clone();
                    async move {
                        (
                            [(
                                axum::http::header::CONTENT_TYPE,
                                "application/openmetrics-text; version=1.0.0; charset=utf-8",
                            )],
                            m.render(),
                        )
                    }
                }),
            )
            .route("/healthz", axum::routing::get(|| async { "ok" }));
        tokio::spawn(async move {
            if let Err(e) = axum::serve(l, app).await {
                tracing::error!("metrics server stopped: {e}");
            }
        });
    }

    let health_addr = health_listener.as_ref().map(|(_, a)| *a);
    let health_task = health_listener.map(|(l, _)| {
        let svc = health_service.clone();
        tokio::spawn(async move {
            let r = tonic::transport::Server::builder()
                .add_service(svc)
                .serve_with_incoming(TcpListenerStream::new(l))
                .await;
            if let Err(e) = r {
                tracing::error!("health listener stopped: {e}");
            }
        })
    });

    // Bound listeners queue connections already, so SERVING may be said before `on_bound`
    // tells anyone where to connect.
    health.set_serving::<FarmServer<FarmService>>().await;
    on_bound(Bound {
        grpc: grpc_addr,
        metrics: metrics_addr,
        health: health_addr,
    });
    let served = builder
        .add_service(health_service)
        .add_service(reflection)
        .add_service(farm)
        .serve_with_incoming_shutdown(
            // Without TCP_NODELAY a small streamed reply waits out the peer's delayed ACK
            // (~40 ms per mesh fetched).
            TcpListenerStream::new(grpc).map(|conn| {
                conn.inspect(|c| {
                    let _ = c.set_nodelay(true);
                })
            }),
            shutdown,
        )
        .await;
    ticker.abort();
    on_stopped(finishing.group_stats());
    // A record the ticker was writing when stopped is written whole now (every write replaces
    // its file whole, so a cut one is redone, not left half).
    finishing.record_if_finished(true).await;
    if let Some(t) = health_task {
        t.abort();
    }
    served?;
    if let Some(e) = store_failed.lock().ok().and_then(|mut n| n.take()) {
        return Err(ServeError::Store(e));
    }
    Ok(())
}

/// How often the server pings an HTTP/2 connection that is otherwise quiet, and how long the
/// answer may take before the connection is closed.
const KEEPALIVE_INTERVAL: std::time::Duration = std::time::Duration::from_secs(20);
const KEEPALIVE_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(20);

/// How often time is let pass on the job with no call (expiries, the run's end).
const TICK: std::time::Duration = std::time::Duration::from_secs(1);

async fn bind(addr: SocketAddr) -> Result<(TcpListener, SocketAddr), ServeError> {
    let err = |source| ServeError::Bind {
        addr: addr.to_string(),
        source,
    };
    let l = TcpListener::bind(addr).await.map_err(err)?;
    let bound = l.local_addr().map_err(err)?;
    Ok((l, bound))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::commit::Nowhere;

    fn cfg(listen: &str, token: Option<&str>, client_auth: bool, insecure: bool) -> ServeConfig {
        ServeConfig {
            listen: listen.parse().unwrap(),
            metrics_listen: None,
            token: token.map(String::from),
            max_message_bytes: 1 << 20,
            tls: None,
            health_listen: None,
            client_auth,
            insecure,
            commits: Arc::new(Nowhere),
        }
    }

    #[test]
    fn a_debug_print_does_not_show_the_token() {
        let shown = format!(
            "{:?}",
            cfg("127.0.0.1:0", Some("s3cr3t-t0ken"), false, false)
        );
        assert!(!shown.contains("s3cr3t-t0ken"), "{shown}");
        assert!(shown.contains("token: Some(\"<redacted>\")"), "{shown}");
        let none = format!("{:?}", cfg("127.0.0.1:0", None, false, false));
        assert!(none.contains("token: None"), "{none}");
    }

    #[test]
    fn an_open_listener_needs_a_token_client_certificates_or_insecure() {
        assert!(cfg("127.0.0.1:0", None, false, false)
            .check_exposure()
            .is_ok());
        assert!(cfg("[::1]:0", None, false, false).check_exposure().is_ok());
        let open = cfg("0.0.0.0:50051", None, false, false).check_exposure();
        assert!(matches!(open, Err(ServeError::Insecure { .. })));
        // An empty token is no token.
        assert!(cfg("0.0.0.0:0", Some(""), false, false)
            .check_exposure()
            .is_err());
        // A token in plain text off loopback could be read on the way.
        let plain = cfg("0.0.0.0:0", Some("t"), false, false).check_exposure();
        assert!(matches!(plain, Err(ServeError::PlaintextToken { .. })));
        assert!(cfg("0.0.0.0:0", Some("t"), false, true)
            .check_exposure()
            .is_ok());
        let tls = ServeConfig {
            tls: Some(ServerTlsConfig::new()),
            ..cfg("0.0.0.0:0", Some("t"), false, false)
        };
        assert!(tls.check_exposure().is_ok());
        assert!(cfg("127.0.0.1:0", Some("t"), false, false)
            .check_exposure()
            .is_ok());
        assert!(cfg("10.0.0.1:0", None, true, false)
            .check_exposure()
            .is_ok());
        assert!(cfg("0.0.0.0:0", None, false, true).check_exposure().is_ok());
    }
}
