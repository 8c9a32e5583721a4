//! `uop label`: label one mesh (JSON document) or many (JSON lines, in parallel).

use crate::params_args::ParamArgs;
use anyhow::{Context, Result};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::AtomicBool;
use uop_labeler::audit::{audit, Disagreement, LabelAudit};
use uop_labeler::{label_file, Annotation};
use uop_proto::farm::v1::ObjectFailure;
use uop_worker::shard::{label_shard, shard_provenance, Input, MeshSource};

#[derive(Args)]
pub struct LabelArgs {
    /// Mesh files (.obj .ply .stl .off .gltf .glb) or directories to scan for them.
    #[arg(required = true, value_name = "MESH")]
    pub inputs: Vec<PathBuf>,
    /// Print the annotation as JSON (one document for one mesh, JSON lines for several).
    #[arg(long)]
    pub json: bool,
    /// Write to this file instead of stdout, with a progress bar: JSON lines, or with a
    /// `.mcap` name a dataset shard (annotations, labelled surface clouds and partial views).
    #[arg(long, value_name = "FILE.jsonl|FILE.mcap")]
    pub out: Option<PathBuf>,
    /// After labelling, list every plane whose simulated verdict disagrees with the
    /// rocking-aware analytic verdict outside ±2° of the tilt, and every face that holds
    /// analytically beyond the band but has no candidate plane, each with its reason (stderr),
    /// then one summary line of the counts.
    #[arg(long)]
    pub audit: bool,
    /// Worker threads [default: all cores].
    #[arg(long)]
    pub threads: Option<usize>,
    #[command(flatten)]
    pub params: ParamArgs,
}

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
        } else if uop_proto::is_mesh(&path) {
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
            "    {:<8} normal [{:+.3} {:+.3} {:+.3}]  drops {:>4}  margin {:>6.2}° (facet) {:>6.2}° (rocking)  support {}",
            if p.stable { "stable" } else { "unstable" },
            p.normal[0],
            p.normal[1],
            p.normal[2],
            p.drops,
            p.tilt_margin_deg,
            p.rocking_margin_deg,
            p.support_points
        );
    }
}

pub fn run(a: LabelArgs) -> Result<ExitCode> {
    let params = a.params.resolve()?;
    let meshes = collect_meshes(&a.inputs)?;
    anyhow::ensure!(!meshes.is_empty(), "no mesh files found in the given paths");

    if let Some(out) = a
        .out
        .as_ref()
        .filter(|o| o.extension().is_some_and(|e| e == "mcap"))
    {
        return write_mcap(&meshes, &a.inputs, out, &params, a.threads);
    }
    if meshes.len() == 1 && a.out.is_none() {
        let ann = label_file(&meshes[0], &params)?;
        if a.json {
            println!("{}", serde_json::to_string_pretty(&ann)?);
        } else {
            print_summary(&ann);
        }
        if a.audit {
            let mut counts = LabelAudit::default();
            report_audit(&ann, &mut counts);
            eprintln!("{}", uop_labeler::audit::summary(&counts));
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
    let mut audited = LabelAudit::default();
    // In chunks so output stays in input order without holding every annotation in memory.
    for chunk in meshes.chunks(64) {
        type Labelled = Result<(String, Vec<String>, LabelAudit), String>;
        let lines: Vec<(PathBuf, Labelled)> = pool.install(|| {
            chunk
                .par_iter()
                .map(|m| {
                    let r = label_file(m, &params)
                        .map_err(|e| e.to_string())
                        .and_then(|ann| {
                            let json = serde_json::to_string(&ann).map_err(|e| e.to_string())?;
                            let mut counts = LabelAudit::default();
                            let listed = if a.audit {
                                audit_lines(&ann, &mut counts)
                            } else {
                                Vec::new()
                            };
                            Ok((json, listed, counts))
                        });
                    bar.inc(1);
                    (m.clone(), r)
                })
                .collect()
        });
        for (path, line) in lines {
            match line {
                Ok((l, listed, counts)) => {
                    writeln!(sink, "{l}")?;
                    for d in listed {
                        bar.suspend(|| eprintln!("{d}"));
                    }
                    audited.add(&counts);
                }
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
    if a.audit {
        eprintln!("{}", uop_labeler::audit::summary(&audited));
    }
    Ok(if failed.is_empty() {
        ExitCode::SUCCESS
    } else {
        eprintln!("{} meshes failed (reasons above)", failed.len());
        ExitCode::FAILURE
    })
}

/// One line per disagreement of `ann`'s audit, its counts added to `counts`.
fn audit_lines(ann: &Annotation, counts: &mut LabelAudit) -> Vec<String> {
    counts.planes += ann.planes.len() as u64;
    audit(ann)
        .iter()
        .map(|d| {
            uop_labeler::audit::count(counts, d.reason);
            audit_line(&ann.mesh, d)
        })
        .collect()
}

/// Prints `ann`'s audit to stderr, its counts added to `counts`.
fn report_audit(ann: &Annotation, counts: &mut LabelAudit) {
    for l in audit_lines(ann, counts) {
        eprintln!("{l}");
    }
}

fn audit_line(mesh: &str, d: &Disagreement) -> String {
    let n = d.normal;
    let (what, verdict) = match d.plane {
        Some(i) => (
            format!("plane {i}"),
            if d.stable {
                "simulated held, rocking margin"
            } else {
                "simulated rejected, rocking margin"
            },
        ),
        None => ("face".to_string(), "no drop rested on it, rocking margin ≥"),
    };
    let mut line = format!(
        "audit: {mesh} {what} [{:+.3} {:+.3} {:+.3}] {}: {verdict} {:.2}°",
        n[0],
        n[1],
        n[2],
        d.reason.name(),
        d.rocking_margin_deg,
    );
    if let Some(m) = d.tilt_margin_deg {
        line.push_str(&format!(", single-facet margin {m:.2}°"));
    }
    if let Some(r) = d.max_trial_rotation_deg {
        line.push_str(&format!(", trials turned up to {r:.2}°"));
    }
    line
}

/// Object id and source of a mesh named on the command line: its path relative to the input
/// directory it was found in (or its file name), as the farm's catalog would name it.
fn catalog_name(mesh: &Path, inputs: &[PathBuf]) -> (String, String) {
    for i in inputs.iter().filter(|i| i.is_dir()) {
        if let Ok(rel) = mesh.strip_prefix(i) {
            let rel = rel
                .components()
                .map(|c| c.as_os_str().to_string_lossy().into_owned())
                .collect::<Vec<_>>()
                .join("/");
            let source = match rel.split_once('/') {
                Some((first, _)) => first.to_string(),
                None => i
                    .file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_else(|| "meshes".into()),
            };
            return (rel, source);
        }
    }
    let name = mesh
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    (name, "cli".into())
}

/// `--out FILE.mcap`: the meshes as one dataset shard, through the farm worker's labelling path.
fn write_mcap(
    meshes: &[PathBuf],
    inputs: &[PathBuf],
    out: &Path,
    params: &uop_labeler::Params,
    threads: Option<usize>,
) -> Result<ExitCode> {
    let pool = thread_pool(threads)?;
    let dir = out
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let file = out
        .file_name()
        .and_then(|f| f.to_str())
        .context("the output needs a file name")?;
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let objects: Vec<Input> = meshes
        .iter()
        .map(|m| {
            let (rel_path, source) = catalog_name(m, inputs);
            Input {
                object_id: uop_coordinator::catalog::object_id(&rel_path),
                rel_path,
                source,
                mesh: MeshSource::File(m.clone()),
                alone: false,
            }
        })
        .collect();
    let meta = shard_provenance(
        0,
        &serde_json::to_string(params)?,
        &params.hash_hex(),
        params.seed,
    );
    let writer = uop_dataset::ShardWriter::create(dir, file, meta)?;
    let bar = ProgressBar::new(meshes.len() as u64);
    let never = AtomicBool::new(false);
    let on_object = |_: &str, failure: Option<&ObjectFailure>| {
        if let Some(f) = failure {
            bar.suspend(|| eprintln!("failed: {}", f.reason));
        }
        bar.inc(1);
    };
    let labelled = label_shard(
        objects,
        params,
        writer,
        &pool,
        &never,
        None,
        |_| {},
        on_object,
    )?
    .context("labelling was cancelled")?;
    bar.finish_and_clear();
    let info = &labelled.summary;
    eprintln!(
        "wrote {} objects ({} views) to {} ({} bytes, sha256 {})",
        info.objects,
        info.views,
        labelled.path.display(),
        info.bytes,
        info.sha256
    );
    let failed = labelled.failures.len();
    Ok(if failed == 0 {
        ExitCode::SUCCESS
    } else {
        eprintln!("{failed} meshes failed (reasons above)");
        ExitCode::FAILURE
    })
}
