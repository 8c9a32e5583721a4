//! Running the coordinator: gRPC (farm, health, reflection) and the metrics endpoint.

use crate::jobs::Coordinator;
use crate::metrics::Metrics;
use crate::service::{check_token, now_ms, FarmService};
use std::future::Future;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use thiserror::Error;
use tokio::net::TcpListener;
use tokio_stream::wrappers::TcpListenerStream;
use tokio_stream::StreamExt;
use uop_proto::farm::v1::farm_server::FarmServer;

#[derive(Debug, Error)]
pub enum ServeError {
    #[error("cannot listen on {addr}: {source}")]
    Bind {
        addr: String,
        #[source]
        source: std::io::Error,
    },
    #[error("gRPC server: {0}")]
    Transport(#[from] tonic::transport::Error),
    #[error("reflection: {0}")]
    Reflection(String),
}

pub struct ServeConfig {
    pub listen: SocketAddr,
    pub metrics_listen: Option<SocketAddr>,
    pub token: Option<String>,
    /// Maximum size of one gRPC message, bytes.
    pub max_message_bytes: usize,
}

/// Where the servers ended up listening (port 0 picks a free one).
#[derive(Debug, Clone, Copy)]
pub struct Bound {
    pub grpc: SocketAddr,
    pub metrics: Option<SocketAddr>,
}

/// Binds both listeners, reports the addresses through `on_bound`, and serves until
/// `shutdown` resolves.
pub async fn serve(
    coordinator: Coordinator,
    cfg: ServeConfig,
    on_bound: impl FnOnce(Bound),
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> Result<(), ServeError> {
    let metrics = Arc::new(Metrics::new());
    metrics.update(&coordinator.status(now_ms()));
    let inner = Arc::new(Mutex::new(coordinator));

    let grpc = TcpListener::bind(cfg.listen)
        .await
        .map_err(|source| ServeError::Bind {
            addr: cfg.listen.to_string(),
            source,
        })?;
    let grpc_addr = grpc.local_addr().map_err(|source| ServeError::Bind {
        addr: cfg.listen.to_string(),
        source,
    })?;
    let metrics_listener = match cfg.metrics_listen {
        Some(addr) => Some(
            TcpListener::bind(addr)
                .await
                .map_err(|source| ServeError::Bind {
                    addr: addr.to_string(),
                    source,
                })?,
        ),
        None => None,
    };
    let metrics_addr = metrics_listener.as_ref().and_then(|l| l.local_addr().ok());

    let (health, health_service) = tonic_health::server::health_reporter();
    // Not SERVING until the farm service is mounted and listening.
    health.set_not_serving::<FarmServer<FarmService>>().await;
    let reflection = tonic_reflection::server::Builder::configure()
        .register_encoded_file_descriptor_set(uop_proto::FILE_DESCRIPTOR_SET)
        .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
        .build_v1()
        .map_err(|e| ServeError::Reflection(e.to_string()))?;

    let token: Option<Arc<str>> = cfg.token.map(Arc::from);
    let farm = tonic::service::interceptor::InterceptedService::new(
        FarmServer::new(FarmService::new(inner.clone(), metrics.clone()))
            .max_decoding_message_size(cfg.max_message_bytes)
            .max_encoding_message_size(cfg.max_message_bytes),
        check_token(token),
    );

    if let Some(l) = metrics_listener {
        let m = metrics.clone();
        let c = inner.clone();
        let app = axum::Router::new()
            .route(
                "/metrics",
                axum::routing::get(move || {
                    let m = m.clone();
                    let c = c.clone();
                    async move {
                        if let Ok(c) = c.lock() {
                            m.update(&c.status(now_ms()));
                        }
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

    on_bound(Bound {
        grpc: grpc_addr,
        metrics: metrics_addr,
    });
    health.set_serving::<FarmServer<FarmService>>().await;
    tonic::transport::Server::builder()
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
        .await?;
    Ok(())
}
