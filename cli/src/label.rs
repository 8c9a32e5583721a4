//! `uop label`: label one mesh (JSON document) or many (JSON lines, in parallel).

use crate::params_args::ParamArgs;
use anyhow::{Context, Result};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use uop_labeler::{label_file, Annotation};

#[derive(Args)]
pub struct LabelArgs {
    /// Mesh files (.obj .ply .stl .off .gltf .glb) or directories to scan for them.
    #[arg(required = true, value_name = "MESH")]
    pub inputs: Vec<PathBuf>,
    /// Print the annotation as JSON (one document for one mesh, JSON lines for several).
    #[arg(long)]
    pub json: bool,
    /// Write JSON lines to this file instead of stdout (shows a progress bar).
    #[arg(long, value_name = "FILE.jsonl")]
    pub out: Option<PathBuf>,
    /// Worker threads [default: all cores].
    #[arg(long)]
    pub threads: Option<usize>,
    #[command(flatten)]
    pub params: ParamArgs,
}

pub const MESH_EXTENSIONS: [&str; 6] = ["obj", "ply", "stl", "off", "gltf", "glb"];

/// Files under `inputs` with a mesh extension, sorted, so runs are reproducible.
pub fn collect_meshes(inputs: &[PathBuf]) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    for input in inputs {
        if input.is_dir() {
            scan(input, &mut out).with_context(|| format!("scanning {}", input.display()))?;
        } else if input.exists() {
            out.push(input.clone());
        } else {
            anyhow::bail!("{}: no such file or directory", input.display());
        }
    }
    out.sort();
    out.dedup();
    Ok(out)
}

fn scan(dir: &Path, out: &mut Vec<PathBuf>) -> std::io::Result<()> {
    for entry in std::fs::read_dir(dir)? {
        let path = entry?.path();
        if path.is_dir() {
            scan(&path, out)?;
        } else if path
            .extension()
            .and_then(|e| e.to_str())
            .is_some_and(|e| MESH_EXTENSIONS.contains(&e.to_ascii_lowercase().as_str()))
        {
            out.push(path);
        }
    }
    Ok(())
}

pub fn thread_pool(threads: Option<usize>) -> Result<rayon::ThreadPool> {
    let mut b = rayon::ThreadPoolBuilder::new();
    if let Some(n) = threads {
        anyhow::ensure!(n >= 1, "--threads must be at least 1");
        b = b.num_threads(n);
    }
    b.build().context("cannot start worker threads")
}

fn print_summary(a: &Annotation) {
    println!("{}", a.mesh);
    println!(
        "  scale {:.6}  mass {:.4} kg ({})  centre of mass {:.5?}",
        a.scale,
        a.mass.mass_kg,
        a.mass_source.name(),
        a.center_of_mass
    );
    println!(
        "  drops {} settled, {} never settled ({} simulated)",
        a.drops.settled, a.drops.unsettled, a.drops.simulated
    );
    let stable = a.planes.iter().filter(|p| p.stable).count();
    println!("  {} candidate planes, {} stable:", a.planes.len(), stable);
    for p in &a.planes {
        println!(
            "    {:<8} normal [{:+.3} {:+.3} {:+.3}]  drops {:>4}  margin {:>6.2}°  support {}",
            if p.stable { "stable" } else { "unstable" },
            p.normal[0],
            p.normal[1],
            p.normal[2],
            p.drops,
            p.tilt_margin_deg,
            p.support_points
        );
    }
}

pub fn run(a: LabelArgs) -> Result<ExitCode> {
    let params = a.params.resolve()?;
    let meshes = collect_meshes(&a.inputs)?;
    anyhow::ensure!(!meshes.is_empty(), "no mesh files found in the given paths");

    if meshes.len() == 1 && a.out.is_none() {
        let ann = label_file(&meshes[0], &params)?;
        if a.json {
            println!("{}", serde_json::to_string_pretty(&ann)?);
        } else {
            print_summary(&ann);
        }
        return Ok(ExitCode::SUCCESS);
    }

    let pool = thread_pool(a.threads)?;
    let mut sink: Box<dyn Write> = match &a.out {
        Some(path) => Box::new(std::io::BufWriter::new(
            std::fs::File::create(path)
                .with_context(|| format!("cannot create {}", path.display()))?,
        )),
        None => Box::new(std::io::stdout().lock()),
    };
    let bar = ProgressBar::new(meshes.len() as u64);
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} meshes  {per_sec}  eta {eta}  {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    if a.out.is_none() {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    let mut failed = Vec::new();
    // In chunks so output stays in input order without holding every annotation in memory.
    for chunk in meshes.chunks(64) {
        let lines: Vec<(PathBuf, Result<String, String>)> = pool.install(|| {
            chunk
                .par_iter()
                .map(|m| {
                    let r = label_file(m, &params)
                        .map_err(|e| e.to_string())
                        .and_then(|ann| serde_json::to_string(&ann).map_err(|e| e.to_string()));
                    bar.inc(1);
                    (m.clone(), r)
                })
                .collect()
        });
        for (path, line) in lines {
            match line {
                Ok(l) => writeln!(sink, "{l}")?,
                Err(e) => {
                    bar.suspend(|| eprintln!("failed: {e}"));
                    failed.push(path);
                }
            }
        }
        bar.set_message(format!("{} failed", failed.len()));
    }
    sink.flush()?;
    bar.finish_and_clear();
    eprintln!(
        "labelled {} of {} meshes{}",
        meshes.len() - failed.len(),
        meshes.len(),
        a.out
            .as_ref()
            .map(|p| format!(" into {}", p.display()))
            .unwrap_or_default()
    );
    Ok(if failed.is_empty() {
        ExitCode::SUCCESS
    } else {
        eprintln!("{} meshes failed (reasons above)", failed.len());
        ExitCode::FAILURE
    })
}
