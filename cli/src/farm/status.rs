//! `uop farm status`: a running coordinator's progress, as a summary or JSON.

use super::runtime::rt;
use crate::tls_args::ClientTlsArgs;
use anyhow::{Context, Result};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use std::process::ExitCode;
use uop_proto::audit::AuditCounts;
use uop_proto::farm::v1 as pb;
use uop_proto::rpc::{error_chain, status_chain};

/// Flags of `uop farm status`.
#[derive(Args)]
pub struct StatusArgs {
    /// Coordinator URL (https:// for TLS).
    pub url: String,
    /// Shared token (also from UOP_TOKEN).
    #[arg(long, env = "UOP_TOKEN", hide_env_values = true)]
    pub token: Option<String>,
    #[command(flatten)]
    pub tls: ClientTlsArgs,
    /// Print JSON instead of a summary.
    #[arg(long)]
    pub json: bool,
}

/// `uop farm status URL`: prints the coordinator's status once.
pub fn run(a: StatusArgs) -> Result<ExitCode> {
    let tls = a.tls.config(&a.url)?;
    let s = rt()?.block_on(status_client(&a.url, a.token.as_deref(), tls.as_ref()))?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&status_json(&s))?);
    } else {
        print_status(&s);
    }
    Ok(ExitCode::SUCCESS)
}

/// The status of the plain-text coordinator at `url` (the local farm's).
pub async fn status_of(url: &str) -> Result<pb::StatusResponse> {
    status_client(url, None, None).await
}

async fn status_client(
    url: &str,
    token: Option<&str>,
    tls: Option<&tonic::transport::ClientTlsConfig>,
) -> Result<pb::StatusResponse> {
    let channel = uop_worker::transport::endpoint(url, tls)?
        .connect()
        .await
        .map_err(|e| anyhow::anyhow!("coordinator {url} unreachable: {}", error_chain(&e)))?;
    let mut client = pb::farm_client::FarmClient::new(channel);
    let mut req = tonic::Request::new(pb::StatusRequest {});
    if let Some(t) = token {
        req.metadata_mut().insert(
            "authorization",
            format!("Bearer {t}")
                .parse()
                .context("token is not ASCII")?,
        );
    }
    let r = client
        .status(req)
        .await
        .map_err(|s| anyhow::anyhow!("{}: {}", url, status_chain(&s)))?;
    Ok(r.into_inner())
}

/// The status as `uop farm status --json` prints it.
pub fn status_json(s: &pb::StatusResponse) -> serde_json::Value {
    serde_json::json!({
        "shards": {"total": s.shards_total, "pending": s.pending, "leased": s.leased,
                   "done": s.done, "quarantined": s.quarantined},
        "objects": {"total": s.objects_total, "done": s.objects_done, "failed": s.objects_failed},
        "objects_per_sec": s.objects_per_sec,
        "eta_secs": if s.eta_secs < 0.0 { serde_json::Value::Null } else { s.eta_secs.into() },
        "finished": s.finished,
        "output": s.output,
        "workers": s.workers.iter().map(|w| serde_json::json!({
            "id": w.id, "name": w.name, "threads": w.threads, "shards_done": w.shards_done,
            "last_seen_unix_ms": w.last_seen_unix_ms})).collect::<Vec<_>>(),
        "quarantine": s.quarantine.iter().map(|q| serde_json::json!({
            "shard": q.shard, "errors": q.errors})).collect::<Vec<_>>(),
        "failures": s.failures.iter().map(|f| serde_json::json!({
            "object_id": f.object_id, "path": f.rel_path, "reason": f.reason}))
            .collect::<Vec<_>>(),
        "audit": s.audit.map(AuditCounts::from),
        "shard_audits": s.shard_audits.iter().map(|a| serde_json::json!({
            "shard": a.shard, "audit": a.audit.map(AuditCounts::from)}))
            .collect::<Vec<_>>(),
    })
}

fn print_status(s: &pb::StatusResponse) {
    println!(
        "shards   {} total: {} pending, {} leased, {} done, {} quarantined",
        s.shards_total, s.pending, s.leased, s.done, s.quarantined
    );
    println!(
        "objects  {}/{} done, {} failed, {:.2}/s, eta {}",
        s.objects_done,
        s.objects_total,
        s.objects_failed,
        s.objects_per_sec,
        if s.eta_secs < 0.0 {
            "unknown".to_string()
        } else {
            format!("{:.0} s", s.eta_secs)
        }
    );
    if let Some(a) = s.audit {
        println!("labels   {}", AuditCounts::from(a).summary());
    }
    println!("output   {}", s.output);
    println!("workers  {}", s.workers.len());
    for w in &s.workers {
        println!(
            "  {:<24} {:>3} threads  {:>4} shards",
            w.id, w.threads, w.shards_done
        );
    }
    for q in &s.quarantine {
        println!("quarantined shard {}: {}", q.shard, q.errors.join("; "));
    }
    for f in &s.failures {
        println!("failed object {}: {}", f.rel_path, f.reason);
    }
    if s.finished {
        println!("finished");
    }
}

/// A progress bar over `total` objects.
pub fn progress_bar(total: u64) -> ProgressBar {
    let bar = ProgressBar::new(total);
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} objects  {per_sec}  eta {eta}  {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar
}
