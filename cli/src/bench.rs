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

#[derive(Subcommand)]
pub enum BenchCommand {
    /// Label meshes and print objects per core-hour and the time in each stage.
    Label(BenchLabelArgs),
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
    }
}

fn bench_label(a: BenchLabelArgs) -> Result<ExitCode> {
    let params = a.params.resolve()?;
    // Load first, so the figure is labelling, not disk.
    let mut inputs: Vec<(String, String, uop_labeler::Mesh)> = Vec::new();
    if a.meshes.is_empty() {
        for i in 0..a.limit.unwrap_or(30) as u64 {
            let o = uop_labeler::synth::generate(0, i);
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
    let busy =
        total.prepare + total.drops + total.cluster + total.tilt + total.support + total.views;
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
    row("support", total.support);
    row("views", total.views);
    Ok(ExitCode::SUCCESS)
}
