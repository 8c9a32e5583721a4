//! `uop coordinator`, `uop worker` and `uop farm status|local`.

use crate::params_args::ParamArgs;
use crate::tls_args::{ClientTlsArgs, ServerTlsArgs};
use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;
use uop_coordinator::server::{serve, ServeConfig};
use uop_coordinator::{Catalog, Coordinator, JobSpec};
use uop_proto::farm::v1 as pb;

#[derive(Args, Clone)]
pub struct CoordinatorArgs {
    /// Directory of meshes to label (scanned recursively).
    #[arg(long, conflicts_with = "list", required_unless_present = "list")]
    pub meshes: Option<PathBuf>,
    /// List file: one mesh path per line, relative to the file's folder.
    #[arg(long)]
    pub list: Option<PathBuf>,
    /// Where workers put shards: a directory or s3://bucket/prefix.
    #[arg(long)]
    pub out: String,
    /// Job state file (embedded transactional store) [default: OUT/uop-job.redb for a
    /// directory output, ./uop-job.redb otherwise].
    #[arg(long)]
    pub state: Option<PathBuf>,
    /// gRPC listen address.
    #[arg(long, default_value = "0.0.0.0:50051", env = "UOP_LISTEN")]
    pub listen: SocketAddr,
    /// Prometheus metrics listen address (`/metrics`, `/healthz`).
    #[arg(long, default_value = "0.0.0.0:9090", env = "UOP_METRICS_LISTEN")]
    pub metrics_listen: SocketAddr,
    /// Plain-text listener serving only grpc.health.v1, for probes that cannot speak TLS
    /// (Kubernetes' native gRPC probes) [default: none].
    #[arg(long, env = "UOP_HEALTH_LISTEN")]
    pub health_listen: Option<SocketAddr>,
    /// Objects per shard.
    #[arg(long, default_value_t = 64)]
    pub shard_size: usize,
    /// Lease length without renewal, seconds.
    #[arg(long, default_value_t = 60)]
    pub lease_secs: u64,
    /// Failed attempts before a shard is quarantined.
    #[arg(long, default_value_t = 3)]
    pub max_attempts: u32,
    /// Do not duplicate straggling shards onto idle workers near the end.
    #[arg(long)]
    pub no_speculate: bool,
    /// Shared token every worker must present (also from UOP_TOKEN).
    #[arg(long, env = "UOP_TOKEN", hide_env_values = true)]
    pub token: Option<String>,
    #[command(flatten)]
    pub tls: ServerTlsArgs,
    #[command(flatten)]
    pub params: ParamArgs,
}

#[derive(Args, Clone)]
pub struct WorkerArgs {
    /// Coordinator URL, e.g. http://coordinator:50051 (https:// for TLS).
    #[arg(long, env = "UOP_COORDINATOR")]
    pub coordinator: String,
    /// Shared token (also from UOP_TOKEN).
    #[arg(long, env = "UOP_TOKEN", hide_env_values = true)]
    pub token: Option<String>,
    /// Labelling threads [default: all cores].
    #[arg(long, env = "UOP_THREADS")]
    pub threads: Option<usize>,
    /// Name shown in the coordinator's status [default: host name and process id].
    #[arg(long, env = "UOP_WORKER_NAME")]
    pub name: Option<String>,
    /// Scratch directory for shards being written.
    #[arg(long, default_value = "/tmp/uop-worker", env = "UOP_SCRATCH")]
    pub scratch: PathBuf,
    /// Give up after the coordinator has been unreachable this long, seconds.
    #[arg(long, default_value_t = 300)]
    pub retry_secs: u64,
    /// Read meshes from this directory instead of fetching them from the coordinator.
    #[arg(long)]
    pub mesh_root: Option<PathBuf>,
    #[command(flatten)]
    pub tls: ClientTlsArgs,
}

#[derive(Subcommand)]
pub enum FarmCommand {
    /// Show a running coordinator's progress.
    Status(StatusArgs),
    /// Run a coordinator and workers on this machine and leave a verified dataset.
    Local(Box<LocalArgs>),
}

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

#[derive(Args)]
pub struct LocalArgs {
    /// Number of worker processes.
    #[arg(long, default_value_t = 2)]
    pub workers: usize,
    /// Label this directory of meshes...
    #[arg(long, conflicts_with = "synth")]
    pub meshes: Option<PathBuf>,
    /// ...or this many generated meshes [default: 64 when --meshes is not given].
    #[arg(long)]
    pub synth: Option<u64>,
    /// Output dataset directory.
    #[arg(long, default_value = "uop-data")]
    pub out: PathBuf,
    /// Threads per worker [default: cores / workers].
    #[arg(long)]
    pub threads: Option<usize>,
    #[arg(long, default_value_t = 16)]
    pub shard_size: usize,
    #[command(flatten)]
    pub params: ParamArgs,
}

fn rt() -> Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("cannot start the async runtime")
}

async fn shutdown_signal() {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{signal, SignalKind};
        if let Ok(mut term) = signal(SignalKind::terminate()) {
            tokio::select! {
                _ = term.recv() => {}
                _ = tokio::signal::ctrl_c() => {}
            }
            return;
        }
    }
    let _ = tokio::signal::ctrl_c().await;
}

fn now_ms() -> u64 {
    uop_coordinator::service::now_ms()
}

pub fn build_coordinator(a: &CoordinatorArgs) -> Result<Coordinator> {
    let params = a.params.resolve()?;
    let catalog = match (&a.meshes, &a.list) {
        (Some(dir), _) => Catalog::scan(dir)?,
        (None, Some(list)) => Catalog::from_list(list)?,
        (None, None) => bail!("give --meshes DIR or --list FILE"),
    };
    anyhow::ensure!(
        !catalog.entries.is_empty(),
        "the catalog holds no mesh files"
    );
    anyhow::ensure!(a.shard_size >= 1, "--shard-size must be at least 1");
    anyhow::ensure!(a.lease_secs >= 1, "--lease-secs must be at least 1");
    anyhow::ensure!(a.max_attempts >= 1, "--max-attempts must be at least 1");
    // Validate the output now so a typo fails here, not in every worker.
    uop_worker::output::Output::parse(&a.out)?;
    let state = a.state.clone().unwrap_or_else(|| {
        if a.out.contains("://") && !a.out.starts_with("file://") {
            PathBuf::from("uop-job.redb")
        } else {
            Path::new(a.out.trim_start_matches("file://")).join("uop-job.redb")
        }
    });
    let spec = JobSpec {
        params_json: serde_json::to_string(&params)?,
        params_sha256: params.hash_hex(),
        seed: params.seed,
        shard_size: a.shard_size,
        lease_ms: a.lease_secs * 1000,
        max_attempts: a.max_attempts,
        speculate: !a.no_speculate,
        output: a.out.clone(),
    };
    tracing::info!(objects = catalog.entries.len(), "catalog ready");
    Ok(Coordinator::open(&state, spec, catalog, now_ms())?)
}

pub fn run_coordinator(a: CoordinatorArgs) -> Result<ExitCode> {
    // Before the job state is opened: a bad certificate should leave nothing behind.
    let tls = a.tls.config()?;
    let coordinator = build_coordinator(&a)?;
    let objects = coordinator.catalog().entries.len();
    let shards = coordinator.plan().shards;
    let cfg = ServeConfig {
        listen: a.listen,
        metrics_listen: Some(a.metrics_listen),
        token: a.token.clone(),
        max_message_bytes: 256 << 20,
        tls,
        health_listen: a.health_listen,
    };
    rt()?.block_on(async move {
        serve(
            coordinator,
            cfg,
            |b| {
                // First line on stdout, for scripts and tests that start us on port 0.
                println!(
                    "listening grpc={} metrics={} health={}",
                    b.grpc,
                    b.metrics.map(|m| m.to_string()).unwrap_or_default(),
                    b.health.map(|m| m.to_string()).unwrap_or_default()
                );
                eprintln!("coordinator: {objects} objects in {shards} shards");
            },
            shutdown_signal(),
        )
        .await
    })?;
    Ok(ExitCode::SUCCESS)
}

pub fn run_worker(a: WorkerArgs) -> Result<ExitCode> {
    let threads = a.threads.unwrap_or_else(|| {
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1)
    });
    anyhow::ensure!(threads >= 1, "--threads must be at least 1");
    let name = a.name.clone().unwrap_or_else(|| {
        let host = std::fs::read_to_string("/etc/hostname").unwrap_or_default();
        format!("{}-{}", host.trim(), std::process::id())
    });
    let cfg = uop_worker::run::WorkerConfig {
        coordinator: a.coordinator.clone(),
        token: a.token.clone(),
        name,
        threads,
        scratch: a.scratch.clone(),
        retry_for: Duration::from_secs(a.retry_secs),
        mesh_root: a.mesh_root.clone(),
        tls: a.tls.config(&a.coordinator)?,
    };
    let exit = rt()?.block_on(async move {
        let (tx, rx) = tokio::sync::watch::channel(false);
        tokio::spawn(async move {
            shutdown_signal().await;
            tracing::info!("shutdown requested: finishing up and releasing the lease");
            let _ = tx.send(true);
        });
        uop_worker::run::run(cfg, rx).await
    })?;
    eprintln!("worker: {exit:?}");
    Ok(ExitCode::SUCCESS)
}

pub async fn status_of(url: &str) -> Result<pb::StatusResponse> {
    status_client(url, None, None).await
}

async fn status_client(
    url: &str,
    token: Option<&str>,
    tls: Option<&tonic::transport::ClientTlsConfig>,
) -> Result<pb::StatusResponse> {
    let channel = uop_worker::run::endpoint(url, tls)?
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
        .map_err(|s| anyhow::anyhow!("{}: {}", url, uop_worker::run::status_chain(&s)))?;
    Ok(r.into_inner())
}

fn error_chain(e: &dyn std::error::Error) -> String {
    let mut out = e.to_string();
    let mut cur = e.source();
    while let Some(c) = cur {
        let m = c.to_string();
        if !out.contains(&m) {
            out.push_str(": ");
            out.push_str(&m);
        }
        cur = c.source();
    }
    out
}

pub fn run_farm(cmd: FarmCommand) -> Result<ExitCode> {
    match cmd {
        FarmCommand::Status(a) => {
            let tls = a.tls.config(&a.url)?;
            let s = rt()?.block_on(status_client(&a.url, a.token.as_deref(), tls.as_ref()))?;
            if a.json {
                println!("{}", serde_json::to_string_pretty(&status_json(&s))?);
            } else {
                print_status(&s);
            }
            Ok(ExitCode::SUCCESS)
        }
        FarmCommand::Local(a) => crate::farm_local::run(*a),
    }
}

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

pub fn progress_bar(total: u64) -> ProgressBar {
    let bar = ProgressBar::new(total);
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} objects  {per_sec}  eta {eta}  {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar
}
