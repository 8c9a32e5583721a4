//! `uop eval`: place every test object with each method and watch whether it stays put.

use crate::label::thread_pool;
use anyhow::{Context, Result};
use clap::{Args, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};
use sha2::Digest;
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;
use uop_eval::{Bbf, Chsa, EvalConfig, MethodError, Placement, PlacementMethod, Rpf, ViewSet};

#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, ValueEnum)]
pub enum Method {
    /// Convex-hull stability analysis: the most probable resting face of the cloud's hull.
    Chsa,
    /// Bounding-box fitting: the largest face of the PCA-oriented box.
    Bbf,
    /// RANSAC plane fitting: the plane with the most inliers.
    Rpf,
    /// UOP-Net through the trainer's inference (--model, or the model shipped in the binary).
    Uop,
    /// Upright-Net: a RANSAC plane through the points it calls the natural base
    /// (--upright-model, or the model shipped in the binary).
    Upright,
    /// CHSA on the cloud completed by the completion network (--completion-model, or the model
    /// shipped in the binary), joined to the observed points.
    ChsaCompletion,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Views {
    /// Each partial (single-view) cloud of the dataset: one trial per view.
    Partial,
    /// The whole labelled surface cloud: one trial per object.
    Whole,
    /// Both.
    Both,
}

#[derive(Args)]
#[command(
    long_about = "Place every test object with each method and simulate it.\n\n\
    Each method sees a point cloud only (a partial view or the whole surface) and names the face \
    to put down; the real mesh, turned so, is set on the labeler's physics table and simulated. \
    Object stability is the rotation (°) and translation (cm) accumulated step by step; a \
    placement succeeds when it turned less than 10°. Writes tables.md, table_i.csv (per source \
    dataset), table_ii.csv (partial vs whole), table_iii.csv (seen vs unseen categories), \
    protocol.json, trials.csv, success_rate.{png,svg} and stability.{png,svg} into --out. Every \
    placement runs in a physics world of its own, so a trial's result does not depend on which \
    other methods, views or objects are evaluated; the tables state the protocol (duration, \
    tilt, early stop, physics, each method's seed or checkpoint SHA-256).\n\n\
    Categories: a generated mesh belongs to the shape kind its folder's synth.json records, any \
    other mesh to the first folder below its source folder (or the source). Unseen: the categories given with \
    --unseen-categories, and with --split those that no training object has (training objects \
    are then left out of the evaluation)."
)]
pub struct EvalArgs {
    /// Dataset: a directory of MCAP shards (or one shard).
    #[arg(long, value_name = "DIR")]
    pub data: PathBuf,
    /// Output directory for tables and plots (created if missing).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Catalog root the annotations' mesh paths are relative to [default: DATA/meshes, where
    /// `uop farm local` puts generated meshes].
    #[arg(long, value_name = "DIR")]
    pub meshes: Option<PathBuf>,
    /// UOP-Net checkpoint for the `uop` method [default: the model shipped in this binary].
    #[arg(long, value_name = "M")]
    pub model: Option<PathBuf>,
    /// Upright-Net checkpoint for the `upright` method (`uop train --arch upright-net`)
    /// [default: the model shipped in this binary].
    #[arg(long, value_name = "M")]
    pub upright_model: Option<PathBuf>,
    /// Completion checkpoint for the `chsa-completion` method (`uop train --arch completion`)
    /// [default: the model shipped in this binary].
    #[arg(long, value_name = "M")]
    pub completion_model: Option<PathBuf>,
    /// Methods, comma-separated [default: chsa,bbf,rpf, and uop when --model is given].
    #[arg(long, value_enum, value_delimiter = ',')]
    pub methods: Vec<Method>,
    /// Which clouds the methods see.
    #[arg(long, value_enum, default_value_t = Views::Both)]
    pub views: Views,
    /// Simulated seconds per placement (the paper: a minute; the reference code: 5 s).
    #[arg(long, default_value_t = 60.0)]
    pub duration: f64,
    /// Table tilt in degrees (it slopes down along the world's +x).
    #[arg(long, default_value_t = 0.0)]
    pub tilt_deg: f64,
    /// Always simulate the whole duration instead of ending a placement after 1 s at rest.
    #[arg(long)]
    pub no_early_stop: bool,
    /// Seed of the methods' random choices (RPF's RANSAC).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Partial views per object at most.
    #[arg(long)]
    pub max_views: Option<usize>,
    /// Objects at most (in shard order).
    #[arg(long)]
    pub limit: Option<usize>,
    /// A split (split.json or its directory): its training objects are left out and
    /// categories without a training object count as unseen.
    #[arg(long, value_name = "FILE")]
    pub split: Option<PathBuf>,
    /// Categories that count as unseen, comma-separated.
    #[arg(long, value_delimiter = ',')]
    pub unseen_categories: Vec<String>,
    /// Worker threads [default: all cores].
    #[arg(long)]
    pub threads: Option<usize>,
}

/// How a protocol names a checkpoint file: its path and the SHA-256 of its bytes, so two
/// tables of one method can be told apart.
fn checkpoint_name(model: &Path, what: &str) -> anyhow::Result<String> {
    let bytes = std::fs::read(model)
        .with_context(|| format!("cannot read the {what} model {}", model.display()))?;
    Ok(format!(
        "checkpoint {} with SHA-256 {}",
        model.display(),
        hex::encode(sha2::Sha256::digest(&bytes))
    ))
}

/// Upright-Net as a placement method: the checkpoint `model`, or the shipped one.
fn upright_method(model: Option<&Path>) -> anyhow::Result<Box<dyn PlacementMethod + Send + Sync>> {
    let (predictor, checkpoint) = match model {
        None => (
            uop_trainer::shipped::upright_predictor()
                .context("loading the Upright-Net shipped in this binary")?,
            format!(
                "{} with SHA-256 {}",
                uop_trainer::shipped::UPRIGHT_NAME,
                uop_trainer::shipped::upright_sha256()
            ),
        ),
        Some(model) => (
            uop_trainer::infer::upright::UprightPredictor::load(model).with_context(|| {
                format!("cannot load the Upright-Net model {}", model.display())
            })?,
            checkpoint_name(model, "Upright-Net")?,
        ),
    };
    Ok(Box::new(UprightPlacement {
        predictor,
        checkpoint,
    }))
}

/// Upright-Net as a placement method: the normal of the plane through its base points.
struct UprightPlacement {
    predictor: uop_trainer::infer::upright::UprightPredictor,
    /// The checkpoint's path and SHA-256, for the protocol.
    checkpoint: String,
}

impl PlacementMethod for UprightPlacement {
    fn name(&self) -> &str {
        "upright"
    }

    fn place(&self, cloud: &[[f32; 3]]) -> Result<Option<Placement>, MethodError> {
        let normal = self.predictor.place(cloud).map_err(method_error)?;
        Ok(normal.map(|n| Placement {
            normal: n.to_array(),
        }))
    }

    fn protocol(&self) -> String {
        self.checkpoint.clone()
    }
}

/// The completion network for `chsa-completion`: the checkpoint `model`, or the shipped one.
fn completion_method(
    model: Option<&Path>,
) -> anyhow::Result<Box<dyn PlacementMethod + Send + Sync>> {
    let (completer, checkpoint) = match model {
        None => (
            uop_trainer::shipped::completer()
                .context("loading the completion network shipped in this binary")?,
            format!(
                "{} with SHA-256 {}",
                uop_trainer::shipped::COMPLETION_NAME,
                uop_trainer::shipped::completion_sha256()
            ),
        ),
        Some(model) => (
            uop_trainer::infer::completion::Completer::load(model)
                .with_context(|| format!("cannot load the completion model {}", model.display()))?,
            checkpoint_name(model, "completion")?,
        ),
    };
    Ok(Box::new(CompletedChsa {
        completer,
        checkpoint,
    }))
}

/// CHSA on a completed cloud: the network's points joined to the observed ones (PoinTr, the
/// paper's completion network, likewise joins its prediction of the missing part to the input).
struct CompletedChsa {
    completer: uop_trainer::infer::completion::Completer,
    /// The checkpoint's path and SHA-256, for the protocol.
    checkpoint: String,
}

impl PlacementMethod for CompletedChsa {
    fn name(&self) -> &str {
        "chsa-completion"
    }

    fn place(&self, cloud: &[[f32; 3]]) -> Result<Option<Placement>, MethodError> {
        let mut completed = self.completer.complete(cloud).map_err(method_error)?;
        completed.extend_from_slice(cloud);
        Chsa.place(&completed)
    }

    fn protocol(&self) -> String {
        self.checkpoint.clone()
    }
}

/// The trainer's reasons a cloud cannot be predicted on, as the evaluation's.
fn method_error(e: uop_trainer::infer::InferError) -> MethodError {
    use uop_trainer::infer::InferError;
    match e {
        InferError::EmptyCloud => MethodError::EmptyCloud,
        InferError::TooFewPoints { got, min } => MethodError::TooFewPoints { got, min },
        InferError::NonFinite { index } => MethodError::NonFinite { index },
    }
}

/// UOP-Net as a placement method: the checkpoint `model`, or the shipped one.
fn uop_method(model: Option<&Path>) -> anyhow::Result<Box<dyn PlacementMethod + Send + Sync>> {
    let Some(model) = model else {
        let predictor = uop_trainer::shipped::predictor()
            .context("loading the UOP-Net shipped in this binary")?;
        return Ok(Box::new(UopNetPlacement {
            predictor,
            checkpoint: format!(
                "{} with SHA-256 {}",
                uop_trainer::shipped::NAME,
                uop_trainer::shipped::sha256()
            ),
        }));
    };
    let predictor = uop_trainer::infer::Predictor::load(model)
        .with_context(|| format!("cannot load the UOP-Net model {}", model.display()))?;
    let checkpoint = checkpoint_name(model, "UOP-Net")?;
    Ok(Box::new(UopNetPlacement {
        predictor,
        checkpoint,
    }))
}

/// UOP-Net as a placement method (an adapter around the trainer's `Predictor`, not the
/// network `uop_trainer::model::UopNet`): the best-scored plane of its inference.
struct UopNetPlacement {
    predictor: uop_trainer::infer::Predictor,
    /// The checkpoint's path and SHA-256, for the protocol.
    checkpoint: String,
}

impl PlacementMethod for UopNetPlacement {
    fn name(&self) -> &str {
        "uop"
    }

    fn place(&self, cloud: &[[f32; 3]]) -> Result<Option<Placement>, MethodError> {
        let prediction = self.predictor.predict(cloud).map_err(method_error)?;
        Ok(prediction.planes.first().map(|best| Placement {
            normal: best.normal,
        }))
    }

    fn protocol(&self) -> String {
        self.checkpoint.clone()
    }
}

struct Bar(ProgressBar);

impl uop_eval::run::Progress for Bar {
    fn start(&self, total: u64) {
        self.0.set_length(total);
    }
    fn advance(&self, trials: u64) {
        self.0.inc(trials);
    }
}

fn default_meshes(data: &Path) -> Result<PathBuf> {
    let dir = if data.is_file() {
        data.parent().unwrap_or(Path::new("."))
    } else {
        data
    };
    let guess = dir.join("meshes");
    anyhow::ensure!(
        guess.is_dir(),
        "no --meshes given and {} does not exist: give the catalog root the dataset was labelled \
         from with --meshes DIR",
        guess.display()
    );
    Ok(guess)
}

pub fn run(a: EvalArgs) -> Result<ExitCode> {
    anyhow::ensure!(
        a.duration.is_finite() && a.duration > 0.0,
        "--duration must be a positive number of seconds"
    );
    let methods = if a.methods.is_empty() {
        let mut m = vec![Method::Chsa, Method::Bbf, Method::Rpf];
        if a.model.is_some() {
            m.push(Method::Uop);
        }
        m
    } else {
        a.methods.clone()
    };
    let mut seen_methods = BTreeSet::new();
    let mut boxed: Vec<Box<dyn PlacementMethod + Send + Sync>> = Vec::new();
    for m in &methods {
        anyhow::ensure!(seen_methods.insert(*m), "method {m:?} is listed twice");
        boxed.push(match m {
            Method::Chsa => Box::new(Chsa),
            Method::Bbf => Box::new(Bbf),
            Method::Rpf => Box::new(Rpf::with_seed(a.seed)),
            Method::Uop => uop_method(a.model.as_deref())?,
            Method::Upright => upright_method(a.upright_model.as_deref())?,
            Method::ChsaCompletion => completion_method(a.completion_model.as_deref())?,
        });
    }
    anyhow::ensure!(
        a.data.exists(),
        "{}: no such dataset directory or shard",
        a.data.display()
    );
    let meshes = match &a.meshes {
        Some(m) => m.clone(),
        None => default_meshes(&a.data)?,
    };
    let mut cfg = EvalConfig::new(&meshes);
    cfg.views = match a.views {
        Views::Partial => ViewSet::Partial,
        Views::Whole => ViewSet::Whole,
        Views::Both => ViewSet::Both,
    };
    cfg.duration_s = a.duration;
    cfg.tilt_deg = a.tilt_deg;
    cfg.rest_hold_s = (!a.no_early_stop).then_some(1.0);
    cfg.max_views = a.max_views;
    cfg.limit = a.limit;
    cfg.unseen_categories = a.unseen_categories.iter().cloned().collect();
    if let Some(split) = &a.split {
        let split = uop_dataset::Split::load(split)
            .with_context(|| format!("reading the split {}", split.display()))?;
        let catalogue = uop_eval::data::catalogue(&a.data, &meshes)
            .with_context(|| format!("reading annotations in {}", a.data.display()))?;
        let trained: BTreeSet<&str> = split
            .train
            .iter()
            .filter_map(|id| catalogue.get(id).map(|c| c.1.as_str()))
            .collect();
        for (id, (_, cat)) in &catalogue {
            if split.train.binary_search(id).is_err() && !trained.contains(cat.as_str()) {
                cfg.unseen_categories.insert(cat.clone());
            }
        }
        cfg.exclude = split.train.iter().cloned().collect();
    }

    let pool = thread_pool(a.threads)?;
    let threads = pool.current_num_threads();
    let bar = ProgressBar::new(0);
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} trials  {per_sec}  eta {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let progress = Bar(bar);
    let start = Instant::now();
    let run = pool
        .install(|| uop_eval::evaluate(&a.data, &cfg, &boxed, &progress))
        .with_context(|| format!("evaluating {}", a.data.display()))?;
    let wall = start.elapsed().as_secs_f64();
    progress.0.finish_and_clear();
    let written = uop_eval::report::write_all(&run, &a.out)
        .with_context(|| format!("writing results to {}", a.out.display()))?;

    let tables = uop_eval::report::tables(&run);
    println!("{}", uop_eval::report::markdown(&run, &tables));
    let n = run.trials.len() as f64;
    let busy = run.busy.as_secs_f64();
    eprintln!(
        "{} objects, {} trials in {:.1} s on {} threads: {:.1} trials/s, {:.2} trials per \
         core-second ({:.2} per busy thread-second), {:.0} physics body-steps per core-second",
        run.objects,
        run.trials.len(),
        wall,
        threads,
        n / wall,
        n / (wall * threads as f64),
        n / busy.max(1e-9),
        run.sim_steps as f64 / (wall * threads as f64),
    );
    eprintln!("wrote {} files to {}", written.len(), a.out.display());
    Ok(ExitCode::SUCCESS)
}
