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
    /// Open a list file of many meshes as the coordinator does, and print the seconds, the
    /// memory per mesh and the restart's figures (the list hashed, its catalog read back from
    /// the cache beside the job state).
    ///
    /// The meshes are real files: hard links to a few small meshes, in folders of 10,000,
    /// made once in --dir and kept for the next run (10 M links take a few minutes and about
    /// 1 GB of directory entries, and no inodes).
    Catalog(BenchCatalogArgs),
}

#[derive(Args)]
pub struct BenchCatalogArgs {
    /// Meshes in the list.
    #[arg(long, default_value_t = 1_000_000)]
    pub meshes: usize,
    /// Where the meshes and the list go (kept) [default: a temporary directory, removed after].
    #[arg(long)]
    pub dir: Option<PathBuf>,
    /// Print one JSON object instead of the lines.
    #[arg(long)]
    pub json: bool,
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
        BenchCommand::Catalog(a) => bench_catalog(a),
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
        "  coordinator memory MiB: peak {:.0} before the kill, {:.0} after; restarted: {:.0} with its catalog, {:.0} with its job open",
        mib(report.first_peak_rss_bytes), mib(report.second_peak_rss_bytes),
        mib(report.restart_rss_catalog_bytes), mib(report.restart_rss_open_bytes)
    );
    let tenths: Vec<String> = report
        .rss_by_tenth_bytes
        .iter()
        .map(|&b| format!("{:.0}", mib(b)))
        .collect();
    println!(
        "  coordinator memory MiB at each tenth of the shards done (killed after the 5th): {}",
        tenths.join(" ")
    );
    println!(
        "  group commit (second half): {} transactions, {:.1} calls' batches each; a commit {:.1} ms on average, {:.1} ms at most, {} over 20 ms",
        report.commit_groups, report.batches_per_group, report.mean_commit_ms,
        report.max_commit_ms, report.slow_commits
    );
    println!(
        "  the run's record: a {:.1} MiB manifest, written entry by entry; the last Complete, which waits for it, took {:.0} ms",
        mib(report.manifest_bytes), report.max_complete_ms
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

/// Hard links per mesh file: ext4 allows 65,000 links to one inode.
const LINKS_PER_FILE: usize = 60_000;
/// Meshes per folder of the catalog benchmark.
const PER_FOLDER: usize = 10_000;

/// Makes (once) `n` meshes under `dir` as hard links, and the list naming them; returns the
/// list.
fn catalog_fixture(dir: &std::path::Path, n: usize) -> Result<PathBuf> {
    let list = dir.join(format!("meshes-{n}.txt"));
    if list.exists() {
        return Ok(list);
    }
    let files = dir.join("files");
    std::fs::create_dir_all(&files).with_context(|| format!("making {}", files.display()))?;
    let bar = indicatif::ProgressBar::new(n as u64);
    bar.set_message("making the meshes (hard links, kept for the next run)");
    bar.set_style(
        indicatif::ProgressStyle::with_template("{elapsed_precise} [{bar:40}] {pos}/{len} {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let tmp = dir.join(format!("meshes-{n}.txt.tmp"));
    let mut out = std::io::BufWriter::new(
        std::fs::File::create(&tmp).with_context(|| format!("writing {}", tmp.display()))?,
    );
    for i in 0..n {
        let base = files.join(format!("base{:05}.obj", i / LINKS_PER_FILE));
        if i % LINKS_PER_FILE == 0 && !base.exists() {
            std::fs::write(
                &base,
                "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n",
            )
            .with_context(|| format!("writing {}", base.display()))?;
        }
        let rel = format!("files/d{:05}/{i:09}.obj", i / PER_FOLDER);
        let link = dir.join(&rel);
        if i % PER_FOLDER == 0 {
            std::fs::create_dir_all(dir.join(format!("files/d{:05}", i / PER_FOLDER)))?;
        }
        match std::fs::hard_link(&base, &link) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
            Err(e) => return Err(e).with_context(|| format!("linking {}", link.display())),
        }
        use std::io::Write;
        writeln!(out, "{rel}")?;
        if i % 10_000 == 0 {
            bar.set_position(i as u64);
        }
    }
    use std::io::Write;
    out.flush()?;
    drop(out);
    std::fs::rename(&tmp, &list)?;
    bar.finish_and_clear();
    Ok(list)
}

fn bench_catalog(a: BenchCatalogArgs) -> Result<ExitCode> {
    use uop_coordinator::catalog_cache::{open_list, ListOpen};
    use uop_coordinator::simulate::own_rss;
    anyhow::ensure!(a.meshes > 0, "--meshes must be at least 1");
    let tmp;
    let dir = match &a.dir {
        Some(d) => d.clone(),
        None => {
            tmp = tempfile::Builder::new()
                .prefix("uop-bench-catalog")
                .tempdir()
                .context("making a temporary directory")?;
            tmp.path().to_path_buf()
        }
    };
    let list = catalog_fixture(&dir, a.meshes)?;
    let list_bytes = std::fs::metadata(&list)?.len();
    let cache = dir.join(format!("meshes-{}.catalog", a.meshes));
    let _ = std::fs::remove_file(&cache);
    let (_, before) = own_rss();
    let t = Instant::now();
    let (catalog, how) = open_list(&list, &cache, false)?;
    let open_s = t.elapsed().as_secs_f64();
    let (peak, _) = own_rss();
    anyhow::ensure!(
        how == ListOpen::Read && catalog.len() == a.meshes,
        "the list read short"
    );
    let digest_t = Instant::now();
    let digest = catalog.digest();
    let digest_s = digest_t.elapsed().as_secs_f64();
    drop(catalog);
    let t = Instant::now();
    let (again, how) = open_list(&list, &cache, true)?;
    let cached_s = t.elapsed().as_secs_f64();
    anyhow::ensure!(how == ListOpen::Cached, "the cache was not used");
    anyhow::ensure!(
        again.digest() == digest,
        "the cached catalog differs from the list's"
    );
    let cache_bytes = std::fs::metadata(&cache)?.len();
    let n = a.meshes as f64;
    let report = serde_json::json!({
        "meshes": a.meshes,
        "list_bytes": list_bytes,
        "open_s": open_s,
        "meshes_per_s": n / open_s,
        "peak_bytes_per_mesh": peak.saturating_sub(before) as f64 / n,
        "digest_s": digest_s,
        "cached_open_s": cached_s,
        "cache_bytes_per_mesh": cache_bytes as f64 / n,
    });
    if a.json {
        println!("{report}");
    } else {
        println!(
            "list of {} meshes ({:.0} MiB): opened in {:.1} s ({:.0} meshes/s), {:.0} bytes of memory per mesh at the peak; digest {:.2} s",
            a.meshes, list_bytes as f64 / (1 << 20) as f64, open_s, n / open_s,
            peak.saturating_sub(before) as f64 / n, digest_s
        );
        println!(
            "  restart: list hashed and its catalog read back from the cache in {:.2} s ({:.0} bytes per mesh on disk)",
            cached_s, cache_bytes as f64 / n
        );
    }
    Ok(ExitCode::SUCCESS)
}
