//! `uop bench`: throughput figures.

use crate::label::{collect_meshes, thread_pool};
use crate::params_args::ParamArgs;
use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use rayon::prelude::*;
use sha2::{Digest, Sha256};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};
use uop_labeler::{label_mesh, StageTimes};

// Parsed once per run: the size of the variants does not matter.
#[allow(clippy::large_enum_variant)]
#[derive(Subcommand)]
pub enum BenchCommand {
    /// Label meshes and print objects per core-hour and the time in each stage.
    Label(BenchLabelArgs),
    /// Time UOP-Net training steps (default batch 32 × 2048 points in micro-batches of 8) and
    /// print seconds per step.
    Train(BenchTrainArgs),
    /// Time UOP-Net inference (network + mean-shift + RANSAC) per cloud on CPU, in ms.
    Infer(BenchInferArgs),
    /// Drive a real coordinator (gRPC over loopback, redb state on disk) with simulated
    /// workers that lease, renew and complete shards without labelling, and print cycles per
    /// second, latency per RPC, state size, memory, restart time and status size.
    ///
    /// The coordinator runs in a process of its own, so that its memory is its own; half-way
    /// it is killed (SIGKILL) and started again on the same state, and the restart is timed to
    /// its first answer. The output is a stub that holds what the workers say they wrote (no
    /// shard file is written or hashed); every check a completion passes in a real run is
    /// made. The figures are in the README; `docs/ARCHITECTURE.md` reads them.
    Coordinator(BenchCoordinatorArgs),
}

#[derive(Args)]
pub struct BenchCoordinatorArgs {
    /// Shards in the simulated job.
    #[arg(long, default_value_t = 10_000)]
    pub shards: u32,
    /// Simulated workers, each with its own connection.
    #[arg(long, default_value_t = 100)]
    pub workers: u32,
    /// Objects per shard.
    #[arg(long, default_value_t = 16)]
    pub shard_size: usize,
    /// Renewals per shard before its completion.
    #[arg(long, default_value_t = 1)]
    pub renewals: u32,
    /// Stop after this many seconds even if shards are left (0: run them all).
    #[arg(long, default_value_t = 0)]
    pub max_secs: u64,
    /// Simulated labelling time per shard, ms: a real worker spends seconds on a shard, so
    /// 1,000 of them at 2,000 cycles/s each take 500 ms a cycle. 0: back to back, which
    /// measures the coordinator's ceiling (latency is then mostly queueing).
    #[arg(long, default_value_t = 0)]
    pub work_ms: u64,
    /// Where the job state goes [default: a temporary directory, removed after].
    #[arg(long)]
    pub state_dir: Option<PathBuf>,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Be the coordinator process of a simulation (started by the bench itself).
    #[arg(long, hide = true)]
    pub serve: bool,
}

#[derive(Args)]
pub struct BenchTrainArgs {
    #[arg(long, default_value = "cpu")]
    pub device: uop_trainer::run::DeviceKind,
    /// Clouds per optimiser step.
    #[arg(long, default_value_t = 32)]
    pub batch_size: usize,
    /// Clouds per forward/backward pass (gradients accumulated), as `uop train`.
    #[arg(long, default_value_t = 8)]
    pub micro_batch: usize,
    /// Points per cloud.
    #[arg(long, default_value_t = 2048)]
    pub points: usize,
    /// Neighbours per point.
    #[arg(long, default_value_t = 40)]
    pub k: usize,
    /// Timed steps after one warm-up step.
    #[arg(long, default_value_t = 3)]
    pub steps: usize,
}

#[derive(Args)]
pub struct BenchInferArgs {
    /// Points in the input cloud.
    #[arg(long, default_value_t = 2048)]
    pub points: usize,
    #[arg(long, default_value_t = 40)]
    pub k: usize,
    /// Timed calls after one warm-up call.
    #[arg(long, default_value_t = 5)]
    pub calls: usize,
}

#[derive(Args)]
pub struct BenchLabelArgs {
    /// Directory (or files) of meshes [default: 30 generated meshes].
    #[arg(long)]
    pub meshes: Vec<PathBuf>,
    /// Use at most this many meshes.
    #[arg(long)]
    pub limit: Option<usize>,
    /// Threads [default: 1, so the figure is per core].
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    #[command(flatten)]
    pub params: ParamArgs,
}

pub fn run(cmd: BenchCommand) -> Result<ExitCode> {
    match cmd {
        BenchCommand::Label(a) => bench_label(a),
        BenchCommand::Train(a) => bench_train(a),
        BenchCommand::Infer(a) => bench_infer(a),
        BenchCommand::Coordinator(a) => bench_coordinator(a),
    }
}

fn summary(times: &[f64]) -> (f64, f64, f64) {
    let mean = times.iter().sum::<f64>() / times.len().max(1) as f64;
    let min = times.iter().copied().fold(f64::INFINITY, f64::min);
    let max = times.iter().copied().fold(0.0, f64::max);
    (mean, min, max)
}

fn bench_train(a: BenchTrainArgs) -> Result<ExitCode> {
    let mut cfg = uop_trainer::train::TrainConfig::default();
    cfg.data.batch_size = a.batch_size;
    cfg.micro_batch = a.micro_batch;
    cfg.data.points = a.points;
    cfg.model.k = a.k;
    cfg.validate()?;
    let times = uop_trainer::run::bench_train(&cfg, a.steps + 1, a.device)?;
    let (mean, min, max) = summary(&times[1..]);
    println!(
        "train step, {:?}, batch {} (micro-batches of {}) x {} points, k {}, {} rayon threads: first (warm-up) {:.3} s; {} steps mean {:.3} s (min {:.3}, max {:.3}); {:.1} clouds/s",
        a.device, a.batch_size, a.micro_batch.min(a.batch_size), a.points, a.k,
        rayon::current_num_threads(), times[0], a.steps, mean, min, max,
        a.batch_size as f64 / mean
    );
    Ok(ExitCode::SUCCESS)
}

fn bench_infer(a: BenchInferArgs) -> Result<ExitCode> {
    let mut cfg = uop_trainer::train::TrainConfig::default();
    cfg.model.k = a.k;
    let times = uop_trainer::run::bench_inference(&cfg, a.points, a.calls + 1);
    let (mean, min, max) = summary(&times[1..]);
    println!(
        "inference per cloud (CPU, {} points, k {}, {} rayon threads): mean {:.1} ms (min {:.1}, max {:.1}) over {} calls",
        a.points, a.k, rayon::current_num_threads(), mean, min, max, a.calls
    );
    let times = uop_trainer::run::bench_network(&cfg, a.points, a.calls + 1);
    let (mean, min, max) = summary(&times[1..]);
    println!(
        "  of which the network alone: mean {:.1} ms (min {:.1}, max {:.1})",
        mean, min, max
    );
    Ok(ExitCode::SUCCESS)
}

fn bench_label(a: BenchLabelArgs) -> Result<ExitCode> {
    let params = a.params.resolve()?;
    // Load first, so the figure is labelling, not disk.
    let mut inputs: Vec<(String, String, uop_labeler::Mesh)> = Vec::new();
    if a.meshes.is_empty() {
        for i in 0..a.limit.unwrap_or(30) as u64 {
            let o = uop_synth::generate(0, i);
            inputs.push((o.name.clone(), String::new(), o.mesh));
        }
    } else {
        let mut paths = collect_meshes(&a.meshes)?;
        if let Some(l) = a.limit {
            paths.truncate(l);
        }
        for p in paths {
            let bytes = std::fs::read(&p).with_context(|| format!("reading {}", p.display()))?;
            let name = p.display().to_string();
            match uop_labeler::mesh::load_mesh_bytes(&name, &bytes) {
                Ok(m) => inputs.push((name, hex::encode(Sha256::digest(&bytes)), m)),
                Err(e) => eprintln!("skipped: {e}"),
            }
        }
    }
    anyhow::ensure!(!inputs.is_empty(), "no meshes to benchmark");
    let pool = thread_pool(Some(a.threads))?;
    let start = Instant::now();
    let results: Vec<(StageTimes, Result<usize, String>)> = pool.install(|| {
        inputs
            .par_iter()
            .map(|(name, sha, mesh)| {
                let mut t = StageTimes::default();
                let r = label_mesh(name, sha, mesh, &params, &mut t)
                    .map(|ann| ann.drops.simulated)
                    .map_err(|e| e.to_string());
                (t, r)
            })
            .collect()
    });
    let wall = start.elapsed();
    let mut total = StageTimes::default();
    let mut ok = 0usize;
    let mut sims = 0usize;
    for (t, r) in &results {
        total.prepare += t.prepare;
        total.drops += t.drops;
        total.cluster += t.cluster;
        total.tilt += t.tilt;
        total.analytic += t.analytic;
        total.support += t.support;
        total.views += t.views;
        match r {
            Ok(s) => {
                ok += 1;
                sims += s;
            }
            Err(e) => eprintln!("failed: {e}"),
        }
    }
    let busy = total.prepare
        + total.drops
        + total.cluster
        + total.tilt
        + total.analytic
        + total.support
        + total.views;
    let core_secs = wall.as_secs_f64() * a.threads as f64;
    println!(
        "objects            {} labelled, {} failed",
        ok,
        results.len() - ok
    );
    println!("threads            {}", a.threads);
    println!("wall time          {:.2} s", wall.as_secs_f64());
    println!(
        "throughput         {:.0} objects per core-hour ({:.3} core-s per object)",
        ok as f64 * 3600.0 / core_secs,
        core_secs / ok.max(1) as f64
    );
    println!(
        "vs PyBullet        {:.1}x (reference: ~1,200 objects per core-hour)",
        ok as f64 * 3600.0 / core_secs / 1200.0
    );
    println!(
        "simulated drops    {:.1} per object",
        sims as f64 / ok.max(1) as f64
    );
    let row = |name: &str, d: Duration| {
        println!(
            "  {:<16} {:>8.1} ms/object  {:>5.1} %",
            name,
            d.as_secs_f64() * 1e3 / results.len() as f64,
            100.0 * d.as_secs_f64() / busy.as_secs_f64().max(1e-12)
        );
    };
    println!("time per stage:");
    row("load+prepare", total.prepare);
    row("drops", total.drops);
    row("cluster", total.cluster);
    row("tilt", total.tilt);
    row("analytic", total.analytic);
    row("support", total.support);
    row("views", total.views);
    Ok(ExitCode::SUCCESS)
}

fn bench_coordinator(a: BenchCoordinatorArgs) -> Result<ExitCode> {
    use uop_coordinator::simulate::{run, SimConfig};
    anyhow::ensure!(a.shards > 0, "--shards must be at least 1");
    anyhow::ensure!(a.workers > 0, "--workers must be at least 1");
    anyhow::ensure!(a.shard_size > 0, "--shard-size must be at least 1");
    let tmp;
    let state_dir = match (&a.state_dir, a.serve) {
        (Some(d), _) => d.clone(),
        (None, true) => anyhow::bail!("--serve needs --state-dir"),
        (None, false) => {
            tmp = tempfile::Builder::new()
                .prefix("uop-bench-coordinator")
                .tempdir()
                .context("making a temporary state directory")?;
            tmp.path().to_path_buf()
        }
    };
    let cfg = SimConfig {
        shards: a.shards,
        workers: a.workers,
        shard_size: a.shard_size,
        state_dir,
        renewals: a.renewals,
        max_secs: a.max_secs,
        work_ms: a.work_ms,
    };
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("starting the async runtime")?;
    if a.serve {
        rt.block_on(uop_coordinator::simulate::serve(&cfg))?;
        return Ok(ExitCode::SUCCESS);
    }
    let bar = indicatif::ProgressBar::new(a.shards as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{elapsed_precise} [{bar:40}] {pos}/{len} shards ({per_sec}, eta {eta})",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let exe = std::env::current_exe().context("finding this program, to start the coordinator")?;
    let (shards, shard_size, dir) = (a.shards, a.shard_size, cfg.state_dir.clone());
    let coordinator = move || {
        let mut c = std::process::Command::new(&exe);
        c.args(["bench", "coordinator", "--serve"])
            .arg("--shards")
            .arg(shards.to_string())
            .arg("--shard-size")
            .arg(shard_size.to_string())
            .arg("--state-dir")
            .arg(&dir);
        c
    };
    let report = rt.block_on(run(cfg, coordinator, |done, _| bar.set_position(done)))?;
    bar.finish_and_clear();
    if a.json {
        println!("{}", serde_json::to_string(&report)?);
        return Ok(ExitCode::SUCCESS);
    }
    let mib = |b: u64| b as f64 / (1 << 20) as f64;
    println!(
        "coordinator, {} shards of {} objects, {} simulated workers, {} renewal(s) and {} ms of simulated work per shard, restarted half-way:",
        report.shards, report.shard_size, report.workers, a.renewals, a.work_ms
    );
    println!(
        "  {} lease->complete cycles in {:.1} s: {:.0} cycles/s",
        report.cycles, report.secs, report.cycles_per_s
    );
    println!(
        "  latency ms (p50 / p99): lease {:.2} / {:.2}, renew {:.2} / {:.2}, complete {:.2} / {:.2}, register {:.2} / {:.2}",
        report.p50_lease_ms, report.p99_lease_ms, report.p50_renew_ms, report.p99_renew_ms,
        report.p50_complete_ms, report.p99_complete_ms, report.p50_register_ms,
        report.p99_register_ms
    );
    println!(
        "  state {:.1} MiB, {:.0} bytes per shard ({:.0} compacted); coordinator peak memory {:.0} MiB",
        mib(report.state_bytes), report.state_bytes_per_shard,
        report.compacted_bytes_per_shard, mib(report.peak_rss_bytes)
    );
    println!(
        "  group commit (second half): {} transactions, {:.1} calls' batches each",
        report.commit_groups, report.batches_per_group
    );
    if report.lost_races > 0 {
        println!(
            "  {} completions lost to another copy of their shard (speculation at the end)",
            report.lost_races
        );
    }
    println!(
        "  killed half-way, restarted to serving in {:.2} s ({:.2} s making the simulated catalog, {:.2} s opening the job); status {} bytes; {:.0} RPC bytes per object (no mesh through the coordinator)",
        report.restart_s, report.restart_catalog_s, report.restart_open_s, report.status_bytes,
        report.rpc_bytes_per_object
    );
    Ok(ExitCode::SUCCESS)
}
