//! The worker's link to the coordinator: the endpoint (plain or TLS), the token on every call,
//! retries with backoff while the coordinator is unreachable, and the hints that turn a bare
//! "connection closed" into a TLS diagnosis.

use crate::error::WorkerError;
use std::time::Duration;
use tonic::codegen::InterceptedService;
use tonic::transport::{Channel, ClientTlsConfig, Endpoint};
use tonic::{Code, Request, Status};
use uop_proto::farm::v1::farm_client::FarmClient;
use uop_proto::rpc::{status_chain, MAX_MESSAGE_BYTES};

/// How long any call to the coordinator may take before it counts as unanswered (and is
/// retried like an unreachable coordinator).
pub const RPC_TIMEOUT: Duration = Duration::from_secs(30);

/// How long a streamed reply (a mesh) may go without its next message before the stream counts
/// as stalled and is fetched again: the call's deadline bounds only its first message.
pub const STREAM_STALL: Duration = RPC_TIMEOUT;

/// How often an HTTP/2 ping checks the connection when nothing else arrives, and how long its
/// answer may take: a coordinator that vanished without closing the connection (a host gone,
/// a partition, a frozen process) is noticed in under a minute rather than when the kernel's
/// TCP timeouts give up (many minutes), on idle connections too.
pub const KEEPALIVE_INTERVAL: Duration = Duration::from_secs(20);
/// See [`KEEPALIVE_INTERVAL`].
pub const KEEPALIVE_TIMEOUT: Duration = Duration::from_secs(20);

/// Where the coordinator is and how to reach it.
#[derive(Debug, Clone)]
pub struct Link {
    /// The coordinator URL (`http://` or `https://`).
    pub url: String,
    /// The shared token, sent as `authorization: Bearer …`.
    pub token: Option<String>,
    /// TLS settings for an `https://` URL (trusted CA, client certificate, name).
    pub tls: Option<ClientTlsConfig>,
    /// Give up when the coordinator has been unreachable this long.
    pub retry_for: Duration,
}

/// Adds the token to every call.
#[derive(Clone)]
pub struct Auth(Option<tonic::metadata::MetadataValue<tonic::metadata::Ascii>>);

// The token is a secret: a debug print says only whether there is one.
impl std::fmt::Debug for Auth {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_tuple("Auth")
            .field(&self.0.as_ref().map(|_| "<redacted>"))
            .finish()
    }
}

impl tonic::service::Interceptor for Auth {
    fn call(&mut self, mut req: Request<()>) -> Result<Request<()>, Status> {
        if let Some(v) = &self.0 {
            req.metadata_mut().insert("authorization", v.clone());
        }
        Ok(req)
    }
}

/// A farm client that sends the token.
pub type Client = FarmClient<InterceptedService<Channel, Auth>>;

fn retryable(s: &Status) -> bool {
    matches!(
        s.code(),
        Code::Unavailable | Code::DeadlineExceeded | Code::Unknown | Code::Cancelled
    )
}

/// Calls `f` until it succeeds, backing off exponentially while the coordinator is unreachable.
/// `what` names the call in logs and errors.
pub async fn with_retry<T, F, Fut>(link: &Link, what: &str, mut f: F) -> Result<T, WorkerError>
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
                        url: link.url.clone(),
                        reason,
                    });
                }
                if start.elapsed() > link.retry_for {
                    return Err(WorkerError::Unreachable {
                        url: link.url.clone(),
                        secs: link.retry_for.as_secs(),
                        last: status_chain(&s),
                        hint: hint(link, &s),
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
                    hint(link, &s)
                )))
            }
        }
    }
}

/// What a TLS mismatch looks like from here, where the error alone does not say it.
fn hint(link: &Link, s: &Status) -> &'static str {
    let t = status_chain(s);
    let closed =
        t.contains("connection closed") || t.contains("reset") || t.contains("broken pipe");
    if link.tls.is_none() && (closed || t.contains("h2 protocol")) {
        " (a plain-text client talking to a TLS port reads like this: if the coordinator \
         serves TLS, use an https:// URL and --tls-ca)"
    } else if link.tls.is_some() && closed {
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

/// The channel to the coordinator; TLS when the URL is `https://`.
pub fn endpoint(url: &str, tls: Option<&ClientTlsConfig>) -> Result<Endpoint, WorkerError> {
    let mut endpoint = Endpoint::from_shared(url.to_string())
        .map_err(|_| WorkerError::Url(url.to_string()))?
        .connect_timeout(Duration::from_secs(5))
        // Every call has a deadline: a partitioned coordinator must not hang a worker forever
        // (a streamed reply is bounded up to its first message; renewals have a shorter one).
        .timeout(RPC_TIMEOUT)
        .tcp_nodelay(true)
        .tcp_keepalive(Some(Duration::from_secs(30)))
        .http2_keep_alive_interval(KEEPALIVE_INTERVAL)
        .keep_alive_timeout(KEEPALIVE_TIMEOUT)
        .keep_alive_while_idle(true);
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

/// A client for `link`. Lazy: the first call connects, and failed connections are retried by
/// [`with_retry`].
pub fn client(link: &Link) -> Result<Client, WorkerError> {
    let endpoint = endpoint(&link.url, link.tls.as_ref())?;
    let auth = match &link.token {
        Some(t) => Some(
            format!("Bearer {t}")
                .parse()
                .map_err(|_| WorkerError::Refused("token is not valid ASCII".into()))?,
        ),
        None => None,
    };
    Ok(
        FarmClient::with_interceptor(endpoint.connect_lazy(), Auth(auth))
            .max_decoding_message_size(MAX_MESSAGE_BYTES)
            .max_encoding_message_size(MAX_MESSAGE_BYTES),
    )
}
