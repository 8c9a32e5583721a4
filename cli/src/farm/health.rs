//! `uop farm health`: the gRPC health check (`grpc.health.v1`) that Kubernetes' gRPC probes make,
//! from the command line, so a container or a script can run the same probe without another
//! tool in the image.

use super::runtime::rt;
use anyhow::{Context, Result};
use clap::Args;
use std::process::ExitCode;
use std::time::Duration;
use tonic_health::pb::health_check_response::ServingStatus;
use tonic_health::pb::health_client::HealthClient;
use tonic_health::pb::HealthCheckRequest;
use uop_proto::rpc::{error_chain, status_chain};

/// Flags of `uop farm health`.
#[derive(Args)]
pub struct HealthArgs {
    /// The plain-text health listener, e.g. http://127.0.0.1:8081 (the coordinator's
    /// --health-listen).
    pub url: String,
    /// The service to ask about, e.g. uop.farm.v1.Farm [default: the server as a whole].
    #[arg(long, default_value = "")]
    pub service: String,
    /// Give up after this many seconds.
    #[arg(long, default_value_t = 5)]
    pub timeout_secs: u64,
}

/// `uop farm health URL`: prints SERVING (exit 0), or the status or error (exit 1).
pub fn run(a: HealthArgs) -> Result<ExitCode> {
    let timeout = Duration::from_secs(a.timeout_secs.max(1));
    let answer = rt()?.block_on(async {
        let endpoint = tonic::transport::Endpoint::from_shared(a.url.clone())
            .with_context(|| format!("invalid health URL {}", a.url))?
            .connect_timeout(timeout)
            .timeout(timeout);
        let channel = endpoint
            .connect()
            .await
            .map_err(|e| anyhow::anyhow!("{}: {}", a.url, error_chain(&e)))?;
        let r = HealthClient::new(channel)
            .check(HealthCheckRequest {
                service: a.service.clone(),
            })
            .await
            .map_err(|s| anyhow::anyhow!("{}: {}", a.url, status_chain(&s)))?;
        anyhow::Ok(r.into_inner().status)
    });
    let what = if a.service.is_empty() {
        "server".to_string()
    } else {
        a.service.clone()
    };
    match answer {
        Ok(s) if s == ServingStatus::Serving as i32 => {
            println!("{what}: SERVING");
            Ok(ExitCode::SUCCESS)
        }
        Ok(s) => {
            let name = ServingStatus::try_from(s)
                .map(|s| s.as_str_name().to_string())
                .unwrap_or_else(|_| format!("status {s}"));
            println!("{what}: {name}");
            Ok(ExitCode::FAILURE)
        }
        Err(e) => {
            eprintln!("uop farm health: {e:#}");
            Ok(ExitCode::FAILURE)
        }
    }
}
