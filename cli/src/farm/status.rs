//! `uop farm status`: a running coordinator's progress, as a summary or JSON.

use super::runtime::rt;
use crate::tls_args::ClientTlsArgs;
use anyhow::{Context, Result};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use std::process::ExitCode;
use uop_proto::farm::v1 as pb;
use uop_proto::rpc::{error_chain, status_chain, MAX_MESSAGE_BYTES};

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
    /// Failed objects to list (the status counts them all, by kind).
    #[arg(long, default_value_t = 20, conflicts_with = "all_failures")]
    pub failures: u32,
    /// List every failed object.
    #[arg(long)]
    pub all_failures: bool,
    /// Write every failed object to this JSON file (as `failures.json` of `uop farm local`).
    #[arg(long)]
    pub failures_file: Option<std::path::PathBuf>,
    /// Workers, quarantined shards and shard audits to list, each (the status counts them all):
    /// a page, so the answer stays small on a large fleet or plan.
    #[arg(long, default_value_t = 100, value_parser = clap::value_parser!(u32).range(1..))]
    pub list_limit: u32,
    /// Skip this many of each list first: the next page is `--list-offset 100`.
    #[arg(long, default_value_t = 0)]
    pub list_offset: u32,
}

/// The page of the status's lists a call asks for (see `StatusRequest.list_limit`).
#[derive(Debug, Clone, Copy, Default)]
pub struct Listing {
    /// Items of each list (0: the coordinator's default).
    pub limit: u32,
    /// Items skipped first.
    pub offset: u32,
}

/// Which failed objects a status call asks for.
#[derive(Debug, Clone, Copy)]
pub enum Failures {
    /// The first N.
    First(u32),
    /// All of them.
    All,
}

/// `uop farm status URL`: prints the coordinator's status once.
pub fn run(a: StatusArgs) -> Result<ExitCode> {
    let tls = a.tls.config(&a.url)?;
    let which = if a.all_failures || a.failures_file.is_some() {
        Failures::All
    } else {
        Failures::First(a.failures)
    };
    let listing = Listing {
        limit: a.list_limit,
        offset: a.list_offset,
    };
    let s = rt()?.block_on(status_client(
        &a.url,
        a.token.as_deref(),
        tls.as_ref(),
        which,
        listing,
    ))?;
    if let Some(path) = &a.failures_file {
        write_failures(path, &s.failures)?;
    }
    if a.json {
        println!("{}", serde_json::to_string_pretty(&status_json(&s))?);
    } else {
        print_status(&s, listing);
    }
    Ok(ExitCode::SUCCESS)
}

/// The status of the plain-text coordinator at `url` (the local farm's).
pub async fn status_of(url: &str, which: Failures) -> Result<pb::StatusResponse> {
    status_client(url, None, None, which, Listing::default()).await
}

/// Writes `failures` as a JSON list of `{object_id, path, kind, reason}`.
pub fn write_failures(path: &std::path::Path, failures: &[pb::ObjectFailure]) -> Result<()> {
    let report: Vec<_> = failures.iter().map(failure_json).collect();
    std::fs::write(path, serde_json::to_string_pretty(&report)?)
        .with_context(|| format!("writing {}", path.display()))
}

pub(crate) fn failure_json(f: &pb::ObjectFailure) -> serde_json::Value {
    serde_json::json!({"object_id": f.object_id, "path": f.rel_path, "kind": f.kind().name(),
                       "reason": f.reason})
}

async fn status_client(
    url: &str,
    token: Option<&str>,
    tls: Option<&tonic::transport::ClientTlsConfig>,
    which: Failures,
    listing: Listing,
) -> Result<pb::StatusResponse> {
    let channel = uop_worker::transport::endpoint(url, tls)?
        .connect()
        .await
        .map_err(|e| anyhow::anyhow!("coordinator {url} unreachable: {}", error_chain(&e)))?;
    // The server's own limit: a status it may send, this client takes.
    let mut client = pb::farm_client::FarmClient::new(channel)
        .max_decoding_message_size(MAX_MESSAGE_BYTES)
        .max_encoding_message_size(MAX_MESSAGE_BYTES);
    let (failures_limit, all_failures) = match which {
        Failures::First(n) => (n.max(1), false),
        Failures::All => (0, true),
    };
    let mut req = tonic::Request::new(pb::StatusRequest {
        failures_limit,
        all_failures,
        list_limit: listing.limit,
        list_offset: listing.offset,
    });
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
        "objects": {"total": s.objects_total, "done": s.objects_done, "failed": s.objects_failed,
                    "failed_by_kind": s.failure_counts.iter()
                        .map(|c| (c.kind.clone(), serde_json::Value::from(c.count)))
                        .collect::<serde_json::Map<_, _>>()},
        "objects_per_sec": s.objects_per_sec,
        "eta_secs": if s.eta_secs < 0.0 { serde_json::Value::Null } else { s.eta_secs.into() },
        "finished": s.finished,
        "output": s.output,
        "workers": s.workers.iter().map(|w| serde_json::json!({
            "id": w.id, "name": w.name, "threads": w.threads, "shards_done": w.shards_done,
            "last_seen_unix_ms": w.last_seen_unix_ms, "faults": w.faults,
            "last_fault": w.last_fault,
            "fenced_until_unix_ms": (w.fenced_until_unix_ms > 0).then_some(w.fenced_until_unix_ms)}))
            .collect::<Vec<_>>(),
        "workers_total": s.workers_total,
        "quarantine": s.quarantine.iter().map(|q| serde_json::json!({
            "shard": q.shard, "errors": q.errors})).collect::<Vec<_>>(),
        "failures": s.failures.iter().map(failure_json).collect::<Vec<_>>(),
        "audit": s.audit,
        "shard_audits": s.shard_audits.iter().map(|a| serde_json::json!({
            "shard": a.shard, "audit": a.audit}))
            .collect::<Vec<_>>(),
        "shard_audits_total": s.shard_audits_total,
        "lists_trimmed": s.lists_trimmed,
        "coordinator_bytes": {"rpc": s.rpc_bytes, "mesh_served": s.mesh_bytes_served},
    })
}

fn print_status(s: &pb::StatusResponse, listing: Listing) {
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
        println!("labels   {}", uop_labeler::audit::summary(&a));
    }
    println!("output   {}", s.output);
    println!(
        "carried  {} RPC bytes, of which {} mesh bytes served (since the coordinator started)",
        s.rpc_bytes, s.mesh_bytes_served
    );
    println!("workers  {}", s.workers_total);
    let now = uop_coordinator::service::now_ms();
    for w in &s.workers {
        println!(
            "  {:<24} {:>3} threads  {:>4} shards",
            w.id, w.threads, w.shards_done
        );
        if w.faults > 0 {
            let fenced = if w.fenced_until_unix_ms > now {
                format!(
                    ", fenced for {} s more",
                    (w.fenced_until_unix_ms - now).div_ceil(1000)
                )
            } else {
                String::new()
            };
            println!(
                "    {} faults in a row{fenced}; last: {}",
                w.faults, w.last_fault
            );
        }
    }
    let more = |listed: usize, total: usize, what: &str| {
        let after = listing.offset as usize + listed;
        if after < total {
            println!(
                "  ... {} more {what} (--list-offset {after})",
                total - after
            );
        }
    };
    more(s.workers.len(), s.workers_total as usize, "workers");
    if s.lists_trimmed {
        println!("  (lists cut to keep the answer within 64 KiB: page with --list-offset)");
    }
    for q in &s.quarantine {
        println!("quarantined shard {}: {}", q.shard, q.errors.join("; "));
    }
    more(
        s.quarantine.len(),
        s.quarantined as usize,
        "quarantined shards",
    );
    if s.objects_failed > 0 {
        let kinds: Vec<String> = s
            .failure_counts
            .iter()
            .map(|c| format!("{} {}", c.count, c.kind))
            .collect();
        println!(
            "failed   {} objects: {}",
            s.objects_failed,
            kinds.join(", ")
        );
    }
    for f in &s.failures {
        println!("failed object {}: {}", f.rel_path, f.reason);
    }
    let unlisted = s.objects_failed.saturating_sub(s.failures.len() as u64);
    if unlisted > 0 {
        println!("... and {unlisted} more (--all-failures or --failures-file FILE lists them)");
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
