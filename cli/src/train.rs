//! `uop train` and `uop predict`: UOP-Net training on a dataset directory, and placement planes
//! for a point cloud from a trained checkpoint.

use anyhow::{bail, Context, Result};
use clap::Args;
use indicatif::ProgressBar;
use rayon::prelude::*;
use serde_json::json;
use std::path::PathBuf;
use std::process::ExitCode;
use uop_trainer::infer::{Prediction, Predictor};
use uop_trainer::run::{calibrate_checkpoint, train_dir, DeviceKind};
use uop_trainer::train::{RunOptions, TrainConfig};

/// The networks `uop train` fits.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum ArchArg {
    /// UOP-Net: stable points and their planes, from the shards' physics labels.
    UopNet,
    /// Upright-Net (Pang et al. 2022): the points of the object's natural base, labelled from
    /// the mesh's own upright pose (its bottom 5 %), for `uop eval --methods upright`.
    UprightNet,
    /// Point-cloud completion (PCN's encoder and coarse decoder): the whole labelled surface
    /// from a partial view, by Chamfer distance, for `uop eval --methods chsa-completion`.
    Completion,
}

#[derive(Args)]
pub struct TrainArgs {
    /// Which network to train.
    #[arg(long, value_enum, default_value = "uop-net")]
    pub arch: ArchArg,
    /// Dataset directory of MCAP shards (uses its split.json, else the default 8:2 split).
    #[arg(long)]
    pub data: PathBuf,
    /// Output directory: best.safetensors, last.safetensors, metrics.csv, resume state.
    #[arg(long)]
    pub out: PathBuf,
    /// cpu, or cuda (needs a build with `--features cuda`).
    #[arg(long, default_value = "cpu")]
    pub device: DeviceKind,
    #[arg(long, default_value_t = 200)]
    pub epochs: usize,
    /// Clouds per optimiser step (the effective batch).
    #[arg(long, default_value_t = 32)]
    pub batch_size: usize,
    /// Clouds per forward/backward pass: each batch runs as micro-batches of this many with
    /// their gradients accumulated, so memory follows this, not --batch-size (about 1.5 GB per
    /// 8 clouds of 2048 points on the CPU). BatchNorm statistics are per micro-batch.
    #[arg(long, default_value_t = 8)]
    pub micro_batch: usize,
    /// Points per cloud.
    #[arg(long, default_value_t = 2048)]
    pub points: usize,
    /// Neighbours per point in the EdgeConv layers.
    #[arg(long, default_value_t = 40)]
    pub k: usize,
    #[arg(long, default_value_t = 1e-3)]
    pub lr: f64,
    /// Early stopping: epochs without a better validation loss.
    #[arg(long, default_value_t = 50)]
    pub patience: usize,
    /// Views synthesised per object and epoch from the labelled surface, besides stored ones.
    #[arg(long, default_value_t = 2)]
    pub synth_views: usize,
    /// Upright-Net only: turn every cloud into its principal frame (covariance axes, signed by
    /// skew) before the network, in training and in inference, so that clouds of any rotation
    /// look alike to it (recorded in the checkpoint; the shipped Upright-Net has it on).
    #[arg(long)]
    pub pca_frame: bool,
    /// Train without rotation, shear, jitter, noise and dropout.
    #[arg(long)]
    pub no_augment: bool,
    /// Continue from the resume state in --out.
    #[arg(long)]
    pub resume: bool,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// The source revision this binary was built from (e.g. `git rev-parse HEAD`), recorded in
    /// the checkpoints' metadata beside the dataset's manifest hash and the recipe.
    #[arg(long)]
    pub source_revision: Option<String>,
}

pub fn run_train(a: TrainArgs) -> Result<ExitCode> {
    let mut cfg = TrainConfig {
        epochs: a.epochs,
        lr: a.lr,
        patience: a.patience,
        seed: a.seed,
        ..TrainConfig::default()
    };
    cfg.data.batch_size = a.batch_size;
    cfg.micro_batch = a.micro_batch;
    cfg.data.points = a.points;
    cfg.data.synth_views = a.synth_views;
    cfg.infer.points = a.points;
    cfg.model.k = a.k;
    cfg.data.pca_frame = a.pca_frame;
    cfg.infer.pca_frame = a.pca_frame;
    match a.arch {
        ArchArg::UopNet => {}
        ArchArg::UprightNet => {
            cfg.model.arch = uop_trainer::model::Arch::UprightNet;
            cfg.data.labels = uop_trainer::data::Labels::UPRIGHT;
        }
        ArchArg::Completion => {
            cfg.model.arch = uop_trainer::model::Arch::Completion;
            cfg.data.labels = uop_trainer::data::Labels::SURFACE;
        }
    }
    if a.no_augment {
        cfg.data.augment = uop_trainer::data::AugmentConfig::none();
    }
    let summary = train_dir(
        &a.data,
        &a.out,
        &cfg,
        a.device,
        &RunOptions {
            resume: a.resume,
            progress: true,
            provenance: uop_trainer::checkpoint::Provenance {
                source_revision: a.source_revision.clone(),
                ..Default::default()
            },
        },
    )
    .with_context(|| format!("training on {}", a.data.display()))?;
    if let Some(last) = summary.history.last() {
        match a.arch {
            ArchArg::Completion => println!(
                "epoch {}: train Chamfer {:.4}, val Chamfer {:.4} (unit-sphere frame)",
                last.epoch, last.train_loss, last.val_loss
            ),
            ArchArg::UopNet | ArchArg::UprightNet => println!(
                "epoch {}: train loss {:.4}, val loss {:.4}, {} accuracy {:.3}, IoU {:.3}, normal error {:.1}°",
                last.epoch,
                last.train_loss,
                last.val_loss,
                if a.arch == ArchArg::UopNet { "stable" } else { "base" },
                last.val_accuracy,
                last.val_stable_iou,
                last.val_normal_error_deg
            ),
        }
    }
    println!(
        "best val loss {:.4} at epoch {}{}; model {}",
        summary.best_val_loss,
        summary.best_epoch,
        if summary.stopped_early {
            " (stopped early)"
        } else {
            ""
        },
        summary.best.display()
    );
    Ok(ExitCode::SUCCESS)
}

/// `uop calibrate`: the stable threshold, point count, fallback and resting step that place the
/// most validation views.
#[derive(Args)]
pub struct CalibrateArgs {
    /// A checkpoint written by `uop train` (best.safetensors).
    #[arg(long)]
    pub model: PathBuf,
    /// The dataset the model was trained on: its split.json's validation objects are used.
    #[arg(long)]
    pub data: PathBuf,
    /// Where to write the calibrated checkpoint [default: over --model].
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Partial views per validation object at most [default: all].
    #[arg(long)]
    pub max_views: Option<usize>,
    /// Point counts to try resampling each cloud to, comma-separated [default: the count the
    /// model was trained with].
    #[arg(long, value_delimiter = ',')]
    pub points: Vec<usize>,
}

pub fn run_calibrate(a: CalibrateArgs) -> Result<ExitCode> {
    let out = a.out.clone().unwrap_or_else(|| a.model.clone());
    let bar = ProgressBar::new(0);
    let cal = calibrate_checkpoint(&a.model, &a.data, &out, a.max_views, &a.points, &bar)
        .with_context(|| {
            format!(
                "calibrating {} on the validation split of {}",
                a.model.display(),
                a.data.display()
            )
        })?;
    bar.finish_and_clear();
    println!(
        "points  threshold  placed  with fallback  rested  fallback+rested  no plane  (of {} validation views; placed = best plane within {}° of a visible stable plane; rested = set down on the cloud's hull)",
        cal.clouds, cal.success_deg
    );
    let pct = |n: usize| 100.0 * n as f64 / cal.clouds.max(1) as f64;
    for s in &cal.grid {
        let chosen = if s.threshold != cal.threshold || s.points != cal.points {
            String::new()
        } else {
            let mut with = Vec::new();
            if cal.fallback {
                with.push("fallback");
            }
            if cal.settle {
                with.push("rested");
            }
            if with.is_empty() {
                "  <- chosen".to_string()
            } else {
                format!("  <- chosen, {}", with.join(" + "))
            }
        };
        println!(
            "{:6}  {:9.2}  {:5.1}%  {:12.1}%  {:5.1}%  {:14.1}%  {:7.1}%{chosen}",
            s.points,
            s.threshold,
            pct(s.placed),
            pct(s.placed_with_fallback),
            pct(s.placed_settled),
            pct(s.placed_with_fallback_settled),
            pct(s.no_plane),
        );
    }
    println!(
        "{} points, stable threshold {:.2}{}{}; wrote {}",
        cal.points,
        cal.threshold,
        if cal.fallback { ", with fallback" } else { "" },
        if cal.settle {
            ", planes rested on the cloud's hull"
        } else {
            ""
        },
        out.display()
    );
    Ok(ExitCode::SUCCESS)
}

#[derive(Args)]
pub struct PredictArgs {
    /// A checkpoint written by `uop train` (best.safetensors) [default: the UOP-Net shipped in
    /// this binary, see `trainer/model/README.md`].
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// .ply, .pcd (ascii or binary) or .mcap (every partial view of the shard, or --object/--view).
    #[arg(long)]
    pub cloud: PathBuf,
    /// With an .mcap: only this object.
    #[arg(long)]
    pub object: Option<String>,
    /// With an .mcap: only this view index.
    #[arg(long)]
    pub view: Option<u32>,
    /// One JSON object per cloud, one per line.
    #[arg(long)]
    pub json: bool,
}

/// A cloud to predict on, with where it came from and, from a shard, the true stable normals.
struct Input {
    label: String,
    object: Option<String>,
    view: Option<u32>,
    points: Vec<[f32; 3]>,
    truth: Vec<[f64; 3]>,
}

fn shard_inputs(a: &PredictArgs) -> Result<Vec<Input>> {
    let reader = uop_dataset::ShardReader::open(&a.cloud)?;
    let rec = reader.read_objects();
    if let Some(e) = &rec.error {
        eprintln!("warning: {e}");
    }
    let mut out = Vec::new();
    for r in &rec.items {
        if a.object.as_ref().is_some_and(|o| o != r.object_id()) {
            continue;
        }
        let truth: Vec<[f64; 3]> = r
            .annotation
            .planes
            .iter()
            .filter(|p| p.stable && p.normal.len() == 3)
            .map(|p| [p.normal[0], p.normal[1], p.normal[2]])
            .collect();
        for v in &r.views {
            if a.view.is_some_and(|w| w != v.view_index) {
                continue;
            }
            out.push(Input {
                label: format!("{} view {}", r.object_id(), v.view_index),
                object: Some(r.object_id().to_string()),
                view: Some(v.view_index),
                points: v
                    .points
                    .chunks_exact(3)
                    .map(|c| [c[0], c[1], c[2]])
                    .collect(),
                truth: truth.clone(),
            });
        }
    }
    if out.is_empty() {
        bail!("{}: no partial view matches", a.cloud.display());
    }
    Ok(out)
}

fn matrix(q: [f64; 4]) -> [[f64; 3]; 3] {
    let m = glam::DMat3::from_quat(glam::DQuat::from_xyzw(q[0], q[1], q[2], q[3]));
    [
        m.row(0).to_array(),
        m.row(1).to_array(),
        m.row(2).to_array(),
    ]
}

fn truth_error_deg(p: &Prediction, truth: &[[f64; 3]]) -> Option<f64> {
    let best = p.planes.first()?;
    let n = glam::DVec3::from_array(best.normal);
    truth
        .iter()
        .map(|t| n.angle_between(glam::DVec3::from_array(*t)).to_degrees())
        .reduce(f64::min)
}

fn json_line(a: &PredictArgs, input: &Input, p: &Prediction) -> String {
    let v = json!({
        "cloud": a.cloud.display().to_string(),
        "object_id": input.object,
        "view": input.view,
        "points": input.points.len(),
        "planes": p.planes,
        "rotation": p.rotation.map(|q| json!({"quaternion_xyzw": q, "matrix": matrix(q)})),
        "normal_error_deg": truth_error_deg(p, &input.truth),
    });
    format!("{v}\n")
}

fn table(input: &Input, p: &Prediction) -> String {
    use std::fmt::Write;
    let mut out = String::new();
    let _ = writeln!(out, "{} ({} points)", input.label, input.points.len());
    if p.planes.is_empty() {
        let _ = writeln!(out, "  no plane found");
        return out;
    }
    let _ = writeln!(
        out,
        "  {:>4} {:>10} {:>7} {:>7}  {:<28} point",
        "rank", "score", "inliers", "members", "outward normal"
    );
    for (i, pl) in p.planes.iter().enumerate() {
        let _ = writeln!(
            out,
            "  {:>4} {:>10.2} {:>7} {:>7}  ({:+.3}, {:+.3}, {:+.3})       ({:+.4}, {:+.4}, {:+.4})",
            i + 1,
            pl.score,
            pl.inliers,
            pl.members,
            pl.normal[0],
            pl.normal[1],
            pl.normal[2],
            pl.point[0],
            pl.point[1],
            pl.point[2]
        );
        if pl.normal != pl.fitted_normal {
            let turn = glam::DVec3::from_array(pl.normal)
                .angle_between(glam::DVec3::from_array(pl.fitted_normal))
                .to_degrees();
            let _ = writeln!(
                out,
                "       rested on the cloud's hull from the fitted normal ({:+.3}, {:+.3}, {:+.3}), {turn:.1}° away",
                pl.fitted_normal[0], pl.fitted_normal[1], pl.fitted_normal[2]
            );
        }
    }
    if let Some(q) = p.rotation {
        let _ = writeln!(
            out,
            "  rotation (best plane down) quaternion x y z w: {:+.5} {:+.5} {:+.5} {:+.5}",
            q[0], q[1], q[2], q[3]
        );
        for row in matrix(q) {
            let _ = writeln!(out, "    [{:+.5} {:+.5} {:+.5}]", row[0], row[1], row[2]);
        }
    }
    if let Some(e) = truth_error_deg(p, &input.truth) {
        let _ = writeln!(out, "  angle to the nearest labelled stable plane: {e:.1}°");
    }
    out
}

pub fn run_predict(a: PredictArgs) -> Result<ExitCode> {
    let predictor = match &a.model {
        Some(m) => {
            Predictor::load(m).with_context(|| format!("loading the model {}", m.display()))?
        }
        None => uop_trainer::shipped::predictor()
            .context("loading the UOP-Net shipped in this binary")?,
    };
    let is_mcap = a
        .cloud
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("mcap"));
    if !is_mcap && (a.object.is_some() || a.view.is_some()) {
        bail!("--object and --view select views of an .mcap shard");
    }
    let inputs = if is_mcap {
        shard_inputs(&a)?
    } else {
        vec![Input {
            label: a.cloud.display().to_string(),
            object: None,
            view: None,
            points: uop_trainer::cloud_io::read_cloud(&a.cloud)?,
            truth: Vec::new(),
        }]
    };
    // One view takes about a second on the CPU: a shard gets a progress bar (on stderr).
    let bar = if inputs.len() > 1 {
        ProgressBar::new(inputs.len() as u64)
    } else {
        ProgressBar::hidden()
    };
    let mut failed = 0;
    // Views run side by side, a window at a time, and print in input order: one view's
    // operations are too small to keep both cores busy, and each waits on the other's.
    let window = rayon::current_num_threads() * 4;
    for chunk in inputs.chunks(window) {
        let results: Vec<_> = chunk
            .par_iter()
            .map(|input| {
                let r = predictor.predict(&input.points);
                bar.inc(1);
                r
            })
            .collect();
        for (input, result) in chunk.iter().zip(results) {
            let p = match result {
                Ok(p) => p,
                Err(e) => {
                    failed += 1;
                    bar.suspend(|| eprintln!("{}: {e}", input.label));
                    continue;
                }
            };
            let text = if a.json {
                json_line(&a, input, &p)
            } else {
                table(input, &p)
            };
            bar.suspend(|| print!("{text}"));
        }
    }
    bar.finish_and_clear();
    Ok(if failed == 0 {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}
