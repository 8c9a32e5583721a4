//! `uop complete`: how close the completion network's clouds come to the objects' surfaces, as
//! Chamfer distances on a dataset's partial views.

use anyhow::{Context, Result};
use clap::Args;
use indicatif::ProgressBar;
use rayon::prelude::*;
use std::path::PathBuf;
use std::process::ExitCode;
use uop_trainer::infer::completion::{chamfer_distance, Completer};

#[derive(Args)]
#[command(
    long_about = "Complete every partial view of a dataset and measure it.\n\n\
    For each view, the Chamfer distance (PCN's: the mean nearest distance both ways, summed) \
    to the object's labelled surface cloud, of three clouds: the view alone, the network's \
    completed cloud, and the two joined (what `uop eval --methods chsa-completion` gives CHSA). \
    Distances are in millimetres of the annotation frame (the labeller's normalised size). \
    Prints means and medians, or one JSON object with --json."
)]
pub struct CompleteArgs {
    /// Dataset: a directory of MCAP shards (or one shard).
    #[arg(long, value_name = "DIR")]
    pub data: PathBuf,
    /// Completion checkpoint (`uop train --arch completion`) [default: the one shipped in this
    /// binary].
    #[arg(long, value_name = "M")]
    pub model: Option<PathBuf>,
    /// Partial views per object at most [default: all].
    #[arg(long)]
    pub max_views: Option<usize>,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// A partial view's points, with its object's labelled surface (shared by the object's views).
type ViewAndSurface = (Vec<[f32; 3]>, std::sync::Arc<Vec<[f32; 3]>>);

/// The Chamfer distances of one view, in metres.
struct ViewDistances {
    observed: f64,
    completed: f64,
    joined: f64,
}

fn summary(values: &mut [f64]) -> (f64, f64) {
    values.sort_by(f64::total_cmp);
    let mean = values.iter().sum::<f64>() / values.len().max(1) as f64;
    let median = values.get(values.len() / 2).copied().unwrap_or(f64::NAN);
    (mean * 1e3, median * 1e3)
}

pub fn run(a: CompleteArgs) -> Result<ExitCode> {
    let completer = match &a.model {
        Some(m) => Completer::load(m)
            .with_context(|| format!("loading the completion model {}", m.display()))?,
        None => uop_trainer::shipped::completer()
            .context("loading the completion network shipped in this binary")?,
    };
    let paths = if a.data.is_file() {
        vec![a.data.clone()]
    } else {
        uop_dataset::shard_paths(&a.data)
            .with_context(|| format!("listing shards in {}", a.data.display()))?
    };
    anyhow::ensure!(
        !paths.is_empty(),
        "no *.mcap shards in {}",
        a.data.display()
    );
    let mut views: Vec<ViewAndSurface> = Vec::new();
    for path in &paths {
        let rec = uop_dataset::ShardReader::open(path)
            .with_context(|| format!("opening {}", path.display()))?
            .read_objects();
        if let Some(e) = &rec.error {
            eprintln!("warning: {}: {e}; using its whole objects", path.display());
        }
        for r in &rec.items {
            let surface: std::sync::Arc<Vec<[f32; 3]>> = std::sync::Arc::new(
                r.surface
                    .points
                    .chunks_exact(3)
                    .map(|c| [c[0], c[1], c[2]])
                    .collect(),
            );
            for v in r.views.iter().take(a.max_views.unwrap_or(usize::MAX)) {
                let cloud: Vec<[f32; 3]> = v
                    .points
                    .chunks_exact(3)
                    .map(|c| [c[0], c[1], c[2]])
                    .collect();
                if !cloud.is_empty() && !surface.is_empty() {
                    views.push((cloud, surface.clone()));
                }
            }
        }
    }
    anyhow::ensure!(
        !views.is_empty(),
        "{}: no partial view to complete",
        a.data.display()
    );
    let bar = ProgressBar::new(views.len() as u64);
    let measured: Vec<ViewDistances> = views
        .par_iter()
        .map(|(cloud, surface)| {
            let completed = completer.complete(cloud)?;
            let mut joined = completed.clone();
            joined.extend_from_slice(cloud);
            bar.inc(1);
            // Both clouds are non-empty here, so every distance exists.
            let cd = |c: &[[f32; 3]]| chamfer_distance(c, surface).unwrap_or(f64::NAN);
            Ok(ViewDistances {
                observed: cd(cloud),
                completed: cd(&completed),
                joined: cd(&joined),
            })
        })
        .collect::<Result<_, uop_trainer::infer::InferError>>()
        .context("completing a view")?;
    bar.finish_and_clear();
    let pick = |f: fn(&ViewDistances) -> f64| {
        let mut v: Vec<f64> = measured.iter().map(f).collect();
        summary(&mut v)
    };
    // (what the table calls the cloud, its JSON key, (mean, median))
    let rows = [
        ("observed view", "observed_view", pick(|d| d.observed)),
        ("completed", "completed", pick(|d| d.completed)),
        (
            "completed + observed",
            "completed_and_observed",
            pick(|d| d.joined),
        ),
    ];
    if a.json {
        let mut obj: serde_json::Map<String, serde_json::Value> = rows
            .iter()
            .map(|(_, key, (mean, median))| {
                (
                    key.to_string(),
                    serde_json::json!({"mean_mm": mean, "median_mm": median}),
                )
            })
            .collect();
        obj.insert("views".into(), measured.len().into());
        println!("{}", serde_json::Value::Object(obj));
    } else {
        println!(
            "Chamfer distance to the labelled surface over {} views (mm):",
            measured.len()
        );
        println!("  {:<22} {:>8} {:>8}", "cloud", "mean", "median");
        for (name, _, (mean, median)) in rows {
            println!("  {name:<22} {mean:>8.2} {median:>8.2}");
        }
    }
    Ok(ExitCode::SUCCESS)
}
