//! `uop worker`: lease shards from a coordinator, label them, commit MCAP shards.

use super::runtime::{rt, shutdown_signal};
use crate::tls_args::ClientTlsArgs;
use anyhow::Result;
use clap::Args;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

/// Flags of `uop worker`.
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
    /// Read meshes from this directory instead of fetching them from the coordinator (or, for
    /// a catalog in an object store, from the store with the lease's presigned URLs: no
    /// credentials needed, only a route to the store).
    #[arg(long)]
    pub mesh_root: Option<PathBuf>,
    /// Where this machine mounts the job's directory output, when not at the path the
    /// coordinator's --out names (shards are published here, reported at the coordinator's
    /// path) [default: the coordinator's path].
    #[arg(long, env = "UOP_OUT_ROOT")]
    pub out_root: Option<PathBuf>,
    #[command(flatten)]
    pub tls: ClientTlsArgs,
}

/// `uop worker`: works until the run is finished, or until SIGTERM or Ctrl-C (then the current
/// lease is released).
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
        out_root: a.out_root.clone(),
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
