//! `uop farm local`: a coordinator and N worker processes on this machine.

use super::commits::OutputCommits;
use super::coordinator::{build_coordinator, CoordinatorArgs, STATE_FILE};
use super::status::{progress_bar, status_of, Failures};
use crate::params_args::ParamArgs;
use anyhow::{Context, Result};
use clap::Args;
use std::path::PathBuf;
use std::process::{Child, Command, ExitCode, Stdio};
use std::sync::Arc;
use std::time::{Duration, Instant};
use uop_coordinator::server::{serve, ServeConfig};
use uop_worker::output::Output;

/// Flags of `uop farm local`.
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
    /// Objects per shard.
    #[arg(long, default_value_t = 16)]
    pub shard_size: usize,
    /// Meshes larger than this fail as objects ("too_large") without being read; 0: no cap.
    #[arg(long, default_value_t = 1 << 30)]
    pub max_mesh_bytes: u64,
    /// Seconds one object may take to label before it fails as "timeout"; 0: no budget.
    #[arg(long, default_value_t = 600)]
    pub object_timeout_secs: u64,
    /// The meshes' licence as an SPDX id, for the dataset card (`README.md` in the output).
    #[arg(long)]
    pub license: Option<String>,
    #[command(flatten)]
    pub params: ParamArgs,
}

/// How long `farm local` waits, once every worker has exited, for the coordinator to say the run
/// is finished: the ticker that writes the record of a run ended by expiry runs every second.
const RECORD_GRACE: Duration = Duration::from_secs(5);

/// How long `farm local` keeps asking a coordinator whose status calls all fail before it gives
/// up: its own coordinator, on loopback, so anything longer is not a hiccup.
const STATUS_GIVE_UP: Duration = Duration::from_secs(60);

/// Times one worker is restarted after being killed by a signal (an abort, an out-of-memory
/// kill), as a container's restart policy would: its successor reports what it was labelling,
/// so the coordinator can isolate an object that kills the labeller. A worker that keeps dying
/// past this is left dead, with its signal said.
const MAX_RESTARTS: u32 = 8;

/// The worker processes, killed if the run ends early.
struct Workers(Vec<Child>);

impl Drop for Workers {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// The signal that ended a process, if one did.
fn killed_by(status: std::process::ExitStatus) -> Option<i32> {
    #[cfg(unix)]
    {
        use std::os::unix::process::ExitStatusExt;
        status.signal()
    }
    #[cfg(not(unix))]
    {
        let _ = status;
        None
    }
}

/// `uop farm local`: generates meshes unless given some, labels them with a local coordinator
/// and worker processes, and writes and verifies the dataset's manifest.
pub fn run(a: LocalArgs) -> Result<ExitCode> {
    anyhow::ensure!(a.workers >= 1, "--workers must be at least 1");
    std::fs::create_dir_all(&a.out)
        .with_context(|| format!("cannot create {}", a.out.display()))?;
    let meshes = match &a.meshes {
        Some(m) => m.clone(),
        None => {
            let dir = a.out.join("meshes");
            let n = a.synth.unwrap_or(64);
            let seed = a.params.seed.unwrap_or(0);
            uop_synth::write_dataset(&dir, n, seed)
                .with_context(|| format!("generating meshes in {}", dir.display()))?;
            eprintln!("generated {n} meshes in {}", dir.display());
            dir
        }
    };
    let cores = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1);
    let threads = a.threads.unwrap_or((cores / a.workers).max(1));
    let cargs = CoordinatorArgs {
        meshes: Some(meshes),
        list: None,
        catalog: None,
        out: a.out.display().to_string(),
        state: Some(a.out.join(STATE_FILE)),
        listen: "127.0.0.1:0".parse()?,
        metrics_listen: Some("127.0.0.1:0".parse()?),
        shard_size: a.shard_size,
        lease_secs: 30,
        max_attempts: 3,
        max_mesh_bytes: a.max_mesh_bytes,
        object_timeout_secs: a.object_timeout_secs,
        max_lease_secs: None,
        no_speculate: false,
        license: a.license.clone(),
        token: None,
        insecure: false,
        health_listen: None,
        tls: Default::default(),
        params: a.params.clone(),
    };
    let coordinator = build_coordinator(&cargs)?;
    let out_dir = a.out.clone();
    let total = coordinator.catalog().len() as u64;

    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    let (bound_tx, bound_rx) = std::sync::mpsc::channel();
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let server = rt.spawn(async move {
        serve(
            coordinator,
            ServeConfig::plain(
                cargs.listen,
                cargs.metrics_listen,
                Arc::new(OutputCommits {
                    output: Output::Dir(out_dir),
                    license: cargs.license.clone(),
                }),
            ),
            move |b| {
                let _ = bound_tx.send(b);
            },
            async move {
                let _ = stop_rx.await;
            },
        )
        .await
    });
    let bound = bound_rx
        .recv_timeout(Duration::from_secs(30))
        .context("the coordinator did not start")?;
    let url = format!("http://{}", bound.grpc);
    eprintln!(
        "coordinator on {url} (metrics http://{}/metrics), {} workers × {threads} threads",
        bound.metrics.map(|m| m.to_string()).unwrap_or_default(),
        a.workers
    );

    let exe = std::env::current_exe().context("cannot find the uop executable")?;
    let spawn = |i: usize| {
        Command::new(&exe)
            .args([
                "worker",
                "--coordinator",
                &url,
                "--threads",
                &threads.to_string(),
            ])
            .args(["--name", &format!("local-{i}")])
            .arg("--scratch")
            .arg(a.out.join(".scratch").join(i.to_string()))
            // The local link is plain text on loopback; an operator's TLS settings in the
            // environment (meant for a cluster worker) would make the worker refuse it.
            .env_remove("UOP_TLS_CA")
            .env_remove("UOP_TLS_CERT")
            .env_remove("UOP_TLS_KEY")
            .env_remove("UOP_TLS_DOMAIN")
            .stdin(Stdio::null())
            .spawn()
            .context("cannot start a worker process")
    };
    let mut workers = Workers(Vec::new());
    for i in 0..a.workers {
        workers.0.push(spawn(i)?);
    }
    let mut restarts = vec![0u32; a.workers];

    let bar = progress_bar(total);
    let started = Instant::now();
    let final_status = rt.block_on(async {
        let mut failing_since: Option<Instant> = None;
        let mut all_exited: Option<Instant> = None;
        loop {
            tokio::time::sleep(Duration::from_millis(500)).await;
            // Asked for the full list only once finished: a progress poll stays small.
            match status_of(&url, Failures::First(1)).await {
                Ok(s) if s.finished => {
                    break status_of(&url, Failures::All).await;
                }
                Ok(s) => {
                    failing_since = None;
                    bar.set_position(s.objects_done);
                    bar.set_message(format!(
                        "{} shards done, {} leased, {} failed objects",
                        s.done, s.leased, s.objects_failed
                    ));
                }
                Err(e) => {
                    bar.suspend(|| eprintln!("status: {e:#}"));
                    let since = *failing_since.get_or_insert_with(Instant::now);
                    if since.elapsed() > STATUS_GIVE_UP {
                        break Err(e.context(format!(
                            "the coordinator's status failed for {} s",
                            STATUS_GIVE_UP.as_secs()
                        )));
                    }
                }
            }
            let mut alive = 0;
            for (i, c) in workers.0.iter_mut().enumerate() {
                match c.try_wait() {
                    Ok(None) => alive += 1,
                    Ok(Some(st)) => {
                        let Some(sig) = killed_by(st) else { continue };
                        if restarts[i] >= MAX_RESTARTS {
                            continue;
                        }
                        restarts[i] += 1;
                        bar.suspend(|| {
                            eprintln!(
                                "worker local-{i} was killed by signal {sig}; restarting it ({} of {MAX_RESTARTS})",
                                restarts[i]
                            )
                        });
                        *c = spawn(i)?;
                        alive += 1;
                    }
                    Err(_) => {}
                }
            }
            // Workers leave once told the run is over, which can be a moment before its record
            // is written and the status says finished (a run ended by expiry, on the ticker).
            if alive == 0 && all_exited.get_or_insert_with(Instant::now).elapsed() > RECORD_GRACE {
                anyhow::bail!(
                    "every worker exited before the run finished (see their errors above)"
                );
            }
        }
    })?;
    bar.finish_and_clear();
    // Workers leave by themselves once told the run is finished.
    let deadline = Instant::now() + Duration::from_secs(30);
    for c in &mut workers.0 {
        while matches!(c.try_wait(), Ok(None)) && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(50));
        }
    }
    drop(workers);
    let _ = stop_tx.send(());
    let _ = rt.block_on(server);

    // The coordinator wrote failures.json and the manifest from its committed records when the
    // run finished; verification then holds the shards on disk against the manifest.
    if !final_status.failures.is_empty() {
        let path = a.out.join(super::commits::FAILURES_FILE);
        // The first few on the terminal; the file has them all.
        const SHOWN: usize = 20;
        for f in final_status.failures.iter().take(SHOWN) {
            eprintln!("failed object {}: {}", f.rel_path, f.reason);
        }
        if final_status.failures.len() > SHOWN {
            eprintln!(
                "... and {} more failed objects, all in {}",
                final_status.failures.len() - SHOWN,
                path.display()
            );
        }
    }
    let manifest_path = a.out.join(uop_dataset::MANIFEST_FILE);
    let problems = uop_dataset::verify_dir(&a.out)?;
    eprintln!(
        "labelled {} objects ({} failed) into {} shards in {:.1} s; manifest {}",
        final_status.objects_done - final_status.objects_failed,
        final_status.objects_failed,
        final_status.done,
        started.elapsed().as_secs_f64(),
        manifest_path.display()
    );
    // Per object: what the coordinator carried for the run (issue 27: with the catalog in an
    // object store it carries no mesh).
    let per_object = |n: u64| n as f64 / final_status.objects_total.max(1) as f64;
    eprintln!(
        "through the coordinator: {} mesh bytes served ({:.0} per object), {} RPC bytes ({:.0} per object)",
        final_status.mesh_bytes_served,
        per_object(final_status.mesh_bytes_served),
        final_status.rpc_bytes,
        per_object(final_status.rpc_bytes),
    );
    if let Some(a) = final_status.audit {
        eprintln!(
            "labels: {} (per shard: manifest.json, uop farm status)",
            uop_labeler::audit::summary(&a)
        );
    }
    for q in &final_status.quarantine {
        eprintln!("quarantined shard {}: {}", q.shard, q.errors.join("; "));
    }
    for p in &problems {
        eprintln!("verify: {p}");
    }
    let missing = final_status.shards_total.saturating_sub(final_status.done);
    if !problems.is_empty() {
        Ok(ExitCode::FAILURE)
    } else if missing > 0 {
        eprintln!(
            "incomplete: {missing} of {} shards not committed ({} quarantined)",
            final_status.shards_total, final_status.quarantined
        );
        Ok(ExitCode::FAILURE)
    } else {
        eprintln!("verified: dataset in {} is complete", a.out.display());
        Ok(ExitCode::SUCCESS)
    }
}
