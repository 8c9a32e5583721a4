//! `uop coordinator`: the catalog, the shard plan, leases and durable job state, served over
//! gRPC with metrics.

use super::commits::OutputCommits;
use super::runtime::{rt, shutdown_signal};
use crate::params_args::ParamArgs;
use crate::tls_args::ServerTlsArgs;
use anyhow::{bail, Context, Result};
use clap::Args;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use uop_coordinator::catalog_cache::{cache_path, open_list, ListOpen};
use uop_coordinator::server::{serve, ServeConfig};
use uop_coordinator::{Catalog, Coordinator, JobSpec};
use uop_worker::output::Output;

/// Flags of `uop coordinator`.
#[derive(Args, Clone)]
pub struct CoordinatorArgs {
    /// Directory of meshes to label (scanned recursively).
    #[arg(long, conflicts_with_all = ["list", "catalog"], required_unless_present_any = ["list", "catalog"])]
    pub meshes: Option<PathBuf>,
    /// List file: one mesh path per line, relative to the file's folder. Read as a stream
    /// (ten million lines open in bounded memory, without walking the folders), and its
    /// catalog kept beside the job state (STATE with the extension .catalog), so that a
    /// resumed job whose list is byte for byte the same reads it back instead.
    #[arg(long, conflicts_with = "catalog")]
    pub list: Option<PathBuf>,
    /// Meshes in an object store: s3://BUCKET/PREFIX, every mesh file under the prefix (its
    /// listing read page by page; ids from the paths below the prefix, as for a directory).
    /// Reached with the usual AWS_* settings of this process's environment (AWS_ENDPOINT_URL
    /// for an S3-compatible server, AWS_ALLOW_HTTP=true for a plain-HTTP one, AWS_REGION,
    /// AWS_ACCESS_KEY_ID, AWS_SECRET_ACCESS_KEY, or an instance role). Workers then read each
    /// mesh from the store themselves, with a presigned URL their lease carries, and need no
    /// credentials: only a route to the store. The listing is kept beside the job state
    /// (STATE with the extension .catalog): a resumed job reads it back instead of listing
    /// again, and keeps the objects it started with.
    #[arg(long, value_name = "URL")]
    pub catalog: Option<String>,
    /// Where workers put shards: a directory or s3://bucket/prefix.
    #[arg(long)]
    pub out: String,
    /// Job state file (embedded transactional store) [default: OUT/uop-job.redb for a
    /// directory output, ./uop-job.redb otherwise].
    #[arg(long)]
    pub state: Option<PathBuf>,
    /// The catalog's licence as an SPDX id (e.g. CC-BY-4.0), written into the dataset card
    /// (`README.md` beside the manifest) [default: none given; the card says so].
    #[arg(long, env = "UOP_LICENSE")]
    pub license: Option<String>,
    /// gRPC listen address.
    #[arg(long, default_value = "0.0.0.0:50051", env = "UOP_LISTEN")]
    pub listen: SocketAddr,
    /// Prometheus metrics listen address (`/metrics`, `/healthz`; plain HTTP, no token)
    /// [default: port 9090 on the --listen address's IP, so metrics are no more exposed than
    /// gRPC: loopback when it is on loopback].
    #[arg(long, env = "UOP_METRICS_LISTEN")]
    pub metrics_listen: Option<SocketAddr>,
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
    /// Meshes larger than this fail as objects ("too_large") without being read; 0: no cap.
    #[arg(long, default_value_t = 1 << 30)]
    pub max_mesh_bytes: u64,
    /// Seconds one object may take to label before it fails as "timeout"; 0: no budget.
    #[arg(long, default_value_t = 600)]
    pub object_timeout_secs: u64,
    /// Longest a worker may hold one lease, renewing it, before the shard is taken back and the
    /// attempt counts as failed (a worker stuck on it without dying); 0: no maximum
    /// [default: --shard-size × --object-timeout-secs + 10 × --lease-secs, the most a shard of
    /// objects that each use their whole budget takes, with room to fetch and publish; no
    /// maximum when --object-timeout-secs is 0].
    #[arg(long)]
    pub max_lease_secs: Option<u64>,
    /// Do not duplicate straggling shards onto idle workers near the end.
    #[arg(long)]
    pub no_speculate: bool,
    /// Shared token every worker must present (also from UOP_TOKEN).
    #[arg(long, env = "UOP_TOKEN", hide_env_values = true)]
    pub token: Option<String>,
    /// On a non-loopback address, serve without a token or client certificates (anyone who
    /// reaches the port can then take part in the run), or take the token without TLS (anyone
    /// on the network path can read it): for a network that is itself private.
    #[arg(long)]
    pub insecure: bool,
    #[command(flatten)]
    pub tls: ServerTlsArgs,
    #[command(flatten)]
    pub params: ParamArgs,
}

/// The job state's file name, in the output directory (or the working directory for an object
/// store output) unless `--state` says otherwise.
pub const STATE_FILE: &str = "uop-job.redb";

/// The coordinator the flags describe: catalog scanned, job state opened (or resumed).
pub fn build_coordinator(a: &CoordinatorArgs) -> Result<Coordinator> {
    build_coordinator_in(a, &rt()?)
}

/// [`build_coordinator`], an object store's catalog listed on `runtime`: the one that then
/// serves, so that the store's client (its connections, credentials fetched from a metadata
/// service) lives on in it to sign the leases' URLs.
pub fn build_coordinator_in(
    a: &CoordinatorArgs,
    runtime: &tokio::runtime::Runtime,
) -> Result<Coordinator> {
    let params = a.params.resolve()?;
    anyhow::ensure!(a.shard_size >= 1, "--shard-size must be at least 1");
    anyhow::ensure!(a.lease_secs >= 1, "--lease-secs must be at least 1");
    anyhow::ensure!(a.max_attempts >= 1, "--max-attempts must be at least 1");
    // Parsed now so a typo fails here, not in every worker.
    let output = Output::parse(&a.out)?;
    let state = a.state.clone().unwrap_or_else(|| match output {
        Output::Dir(dir) => dir.join(STATE_FILE),
        Output::Store { .. } => PathBuf::from(STATE_FILE),
    });
    let catalog = match (&a.meshes, &a.list) {
        (Some(dir), _) => Catalog::scan(dir)?,
        (None, None) if a.catalog.is_some() => {
            let url = a.catalog.as_deref().unwrap_or_default();
            anyhow::ensure!(
                uop_coordinator::catalog::s3::is_store_url(url),
                "--catalog {url}: give an s3://BUCKET/PREFIX URL (a directory is --meshes, a list file --list)"
            );
            let started = std::time::Instant::now();
            let cache = cache_path(&state);
            // The error names the catalog and the store's answer already.
            let (catalog, how) = runtime.block_on(Catalog::open_s3(url, &cache, state.exists()))?;
            let done = match how {
                ListOpen::Read => "listed",
                ListOpen::Cached => "read back from the cache, as the job started with it",
            };
            tracing::info!(
                objects = catalog.len(),
                secs = started.elapsed().as_secs_f64(),
                "catalog: {url} {done}"
            );
            catalog
        }
        (None, Some(list)) => {
            let cache = cache_path(&state);
            let (catalog, how) = open_list(list, &cache, state.exists())
                .with_context(|| format!("reading the list {}", list.display()))?;
            if how == ListOpen::Cached {
                tracing::info!(cache = %cache.display(), "catalog: the list is unchanged, its catalog read back from the cache");
            }
            catalog
        }
        (None, None) => bail!("give --meshes DIR, --list FILE or --catalog s3://BUCKET/PREFIX"),
    };
    anyhow::ensure!(!catalog.is_empty(), "the catalog holds no mesh files");
    let spec = JobSpec {
        params_json: serde_json::to_string(&params)?,
        params_sha256: params.hash_hex(),
        seed: params.seed,
        shard_size: a.shard_size,
        lease_ms: a.lease_secs * 1000,
        max_attempts: a.max_attempts,
        speculate: !a.no_speculate,
        output: a.out.clone(),
        max_mesh_bytes: a.max_mesh_bytes,
        object_timeout_ms: a.object_timeout_secs.saturating_mul(1000),
        max_lease_ms: max_lease_ms(a),
    };
    tracing::info!(objects = catalog.len(), "catalog ready");
    Ok(Coordinator::open(
        &state,
        spec,
        catalog,
        uop_coordinator::service::now_ms(),
    )?)
}

/// `uop coordinator`: serves until SIGTERM or Ctrl-C.
pub fn run_coordinator(a: CoordinatorArgs) -> Result<ExitCode> {
    // Before the job state is opened: a bad certificate should leave nothing behind.
    let tls = a.tls.config()?;
    let runtime = rt()?;
    let coordinator = build_coordinator_in(&a, &runtime)?;
    let objects = coordinator.catalog().len();
    let shards = coordinator.plan().shards;
    let cfg = ServeConfig {
        listen: a.listen,
        metrics_listen: Some(metrics_addr(&a)),
        token: a.token.clone(),
        max_message_bytes: uop_proto::rpc::MAX_MESSAGE_BYTES,
        tls,
        health_listen: a.health_listen,
        client_auth: a.tls.tls_client_ca.is_some(),
        insecure: a.insecure,
        commits: Arc::new(OutputCommits {
            output: Output::parse(&a.out)?,
            license: a.license.clone(),
        }),
    };
    runtime.block_on(async move {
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

/// How long one lease may be held: `--max-lease-secs`, or what the shard size, the object
/// budget and the lease time allow ([`JobSpec::default_max_lease_ms`]); 0: no maximum.
pub fn max_lease_ms(a: &CoordinatorArgs) -> u64 {
    match a.max_lease_secs {
        Some(secs) => secs.saturating_mul(1000),
        None => JobSpec::default_max_lease_ms(
            a.shard_size,
            a.object_timeout_secs.saturating_mul(1000),
            a.lease_secs.saturating_mul(1000),
        ),
    }
}

/// Where metrics listen: `--metrics-listen`, or port 9090 on the gRPC listener's IP.
pub fn metrics_addr(a: &CoordinatorArgs) -> SocketAddr {
    a.metrics_listen
        .unwrap_or_else(|| SocketAddr::new(a.listen.ip(), DEFAULT_METRICS_PORT))
}

/// The metrics port when `--metrics-listen` is not given (the manifests' and Prometheus's).
pub const DEFAULT_METRICS_PORT: u16 = 9090;

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        a: CoordinatorArgs,
    }

    fn args(extra: &[&str]) -> CoordinatorArgs {
        let mut v = vec!["uop", "--out", "o", "--meshes", "m"];
        v.extend_from_slice(extra);
        Cli::try_parse_from(v).expect("parses").a
    }

    #[test]
    fn a_lease_lives_at_most_what_its_shard_may_take_unless_told() {
        // 64 objects × 600 s each, and ten leases of 60 s to fetch, write and publish.
        assert_eq!(max_lease_ms(&args(&[])), (64 * 600 + 10 * 60) * 1000);
        let small = args(&["--shard-size", "2", "--object-timeout-secs", "5"]);
        assert_eq!(max_lease_ms(&small), (2 * 5 + 10 * 60) * 1000);
        assert_eq!(max_lease_ms(&args(&["--max-lease-secs", "90"])), 90_000);
        assert_eq!(max_lease_ms(&args(&["--max-lease-secs", "0"])), 0);
        // No object budget: no bound follows from the job.
        assert_eq!(max_lease_ms(&args(&["--object-timeout-secs", "0"])), 0);
    }

    #[test]
    fn metrics_are_no_more_exposed_than_grpc_by_default() {
        let local = args(&["--listen", "127.0.0.1:7000"]);
        assert_eq!(metrics_addr(&local), "127.0.0.1:9090".parse().unwrap());
        let v6 = args(&["--listen", "[::1]:7000"]);
        assert_eq!(metrics_addr(&v6), "[::1]:9090".parse().unwrap());
        let given = args(&[
            "--listen",
            "127.0.0.1:7000",
            "--metrics-listen",
            "0.0.0.0:9191",
        ]);
        assert_eq!(metrics_addr(&given), "0.0.0.0:9191".parse().unwrap());
    }
}
