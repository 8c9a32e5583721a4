//! The training loop: Adam with weight decay, linear warm-up then cosine decay, validation every
//! epoch, early stopping, checkpoints (last and best), resume, metrics CSV.

pub mod metrics;
mod step;

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use burn::module::AutodiffModule;
use burn::optim::decay::WeightDecayConfig;
use burn::optim::{AdamConfig, Optimizer};
use burn::prelude::*;
use burn::record::{FullPrecisionSettings, NamedMpkFileRecorder};
use burn::tensor::backend::AutodiffBackend;
use indicatif::{ProgressBar, ProgressStyle};
use serde::{Deserialize, Serialize};

use crate::checkpoint::{format_of, save_model, CheckpointMeta, Provenance};
use crate::data::Labels;
use crate::data::{epoch_batches, DataConfig, ObjectData};
use crate::infer::InferParams;
use crate::loss::LossConfig;
use crate::model::{Arch, ModelConfig, Network, UopBackend, UopNet};
use crate::TrainerError;
pub use metrics::EpochMetrics;
pub use step::{
    batch_tensors, evaluate, evaluate_upright, train_step, BatchTensors, Evaluation, Trainable,
    Validate,
};

/// Everything that decides what a training run computes: its recipe, saved with the run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    /// The network's architecture.
    pub model: ModelConfig,
    /// The loss weights and margins.
    pub loss: LossConfig,
    /// Points, batch, views and augmentation.
    pub data: DataConfig,
    /// Post-processing stored in the checkpoints for prediction.
    pub infer: InferParams,
    /// Clouds per forward and backward pass: each batch of `data.batch_size` runs as
    /// micro-batches of this many, their gradients summed into one optimiser step. Peak
    /// memory follows this, not the batch size (CPU: about 1.5 GB per 8 clouds of 2048 points).
    #[serde(default = "default_micro_batch")]
    pub micro_batch: usize,
    /// Most epochs to run.
    pub epochs: usize,
    /// Peak learning rate (Adam).
    pub lr: f64,
    /// Decoupled weight decay.
    pub weight_decay: f64,
    /// Epochs of linear warm-up from `lr / 100` to `lr`, at most a tenth of the run (a short
    /// run would otherwise never reach `lr`).
    pub warmup_epochs: usize,
    /// The cosine decay ends at this learning rate.
    pub min_lr: f64,
    /// Stop after this many epochs without a better validation loss.
    pub patience: usize,
    /// Validation clouds per epoch on which the full inference runs for the plane-normal error.
    pub normal_check_clouds: usize,
    /// Seed of initialisation, data order, augmentation and synthesised views.
    pub seed: u64,
}

/// Eight clouds of 2048 points fit in a few GB on the CPU; the default batch of 32 runs as
/// four of them.
fn default_micro_batch() -> usize {
    8
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            model: ModelConfig::default(),
            loss: LossConfig::default(),
            data: DataConfig::default(),
            infer: InferParams::default(),
            micro_batch: default_micro_batch(),
            epochs: 200,
            lr: 1e-3,
            weight_decay: 1e-4,
            warmup_epochs: 5,
            min_lr: 1e-5,
            patience: 50,
            normal_check_clouds: 16,
            seed: 0,
        }
    }
}

impl TrainConfig {
    /// Refuses recipes that cannot run (k beyond the cloud, zero sizes, bad rates).
    pub fn validate(&self) -> Result<(), TrainerError> {
        let bad = |m: String| Err(TrainerError::Config(m));
        if self.data.points < 2 || self.model.k < 1 || self.model.k > self.data.points {
            return bad(format!(
                "k = {} neighbours need 1 ≤ k ≤ points per cloud ({})",
                self.model.k, self.data.points
            ));
        }
        if self.data.batch_size == 0 || self.micro_batch == 0 || self.epochs == 0 {
            return bad("batch size, micro-batch and epochs must be positive".into());
        }
        if !(self.lr > 0.0 && self.lr.is_finite()) || self.min_lr < 0.0 || self.weight_decay < 0.0 {
            return bad("learning rates and weight decay must be finite and non-negative".into());
        }
        if self.data.pca_frame != self.infer.pca_frame {
            return bad(
                "the principal frame must be on in both training and inference, or in neither"
                    .into(),
            );
        }
        match (self.model.arch, self.data.labels) {
            (Arch::UopNet, Labels::Stable) => {}
            (Arch::UprightNet, Labels::UprightBase { fraction })
                if fraction > 0.0 && fraction < 1.0 => {}
            (Arch::Completion, Labels::Surface { points }) if points > 0 => {}
            (arch, labels) => {
                return bad(format!(
                    "{} does not train on {labels:?} labels (uop-net: stable, upright-net: an \
                     upright base fraction in (0, 1), completion: a surface of some points)",
                    arch.name()
                ))
            }
        }
        Ok(())
    }

    /// Learning rate at `step` of `total` (0-based), `warmup` steps of warm-up.
    pub fn lr_at(&self, step: usize, warmup: usize, total: usize) -> f64 {
        if step < warmup {
            let f = (step + 1) as f64 / warmup as f64;
            return self.lr * (0.01 + 0.99 * f);
        }
        let span = total.saturating_sub(warmup).max(1);
        let t = ((step - warmup) as f64 / span as f64).min(1.0);
        self.min_lr + 0.5 * (self.lr - self.min_lr) * (1.0 + (std::f64::consts::PI * t).cos())
    }
}

/// Where training writes.
#[derive(Debug)]
pub struct OutputPaths {
    /// The run's output directory.
    pub dir: PathBuf,
}

impl OutputPaths {
    /// The checkpoint with the lowest validation loss so far.
    pub fn best(&self) -> PathBuf {
        self.dir.join("best.safetensors")
    }
    /// The checkpoint of the last completed epoch.
    pub fn last(&self) -> PathBuf {
        self.dir.join("last.safetensors")
    }
    /// One CSV row per epoch.
    pub fn metrics(&self) -> PathBuf {
        self.dir.join("metrics.csv")
    }
    /// The [`TrainState`] for `--resume`, as JSON.
    pub fn state(&self) -> PathBuf {
        self.dir.join("state.json")
    }
    /// burn records (with parameter ids) of the model and the optimiser, for `--resume`.
    pub fn resume_model(&self) -> PathBuf {
        self.dir.join("resume-model")
    }
    /// The optimiser's record for `--resume`.
    pub fn resume_optim(&self) -> PathBuf {
        self.dir.join("resume-optimizer")
    }
}

/// What `--resume` needs besides the records.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainState {
    /// The recipe the run was started with.
    pub config: TrainConfig,
    /// Epochs completed.
    pub epoch: usize,
    /// The lowest validation loss so far.
    pub best_val_loss: f64,
    /// The epoch (1-based) that reached it.
    pub best_epoch: usize,
    /// Epochs since it was reached, for the early stop.
    pub epochs_without_improvement: usize,
}

/// How a finished run went.
#[derive(Debug, Clone)]
pub struct TrainSummary {
    /// One row per epoch this call ran (a resumed run lists only its new epochs).
    pub history: Vec<EpochMetrics>,
    /// The lowest validation loss.
    pub best_val_loss: f64,
    /// The epoch (1-based) that reached it.
    pub best_epoch: usize,
    /// Whether `patience` ended the run before `epochs`.
    pub stopped_early: bool,
    /// Path of `best.safetensors`.
    pub best: PathBuf,
    /// Path of `last.safetensors`.
    pub last: PathBuf,
}

/// Options that are not part of the model's recipe.
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// Continue from the output directory's saved state instead of starting afresh.
    pub resume: bool,
    /// Show a progress bar.
    pub progress: bool,
    /// What the checkpoints record about the run's inputs; training fills in the recipe and
    /// its own version.
    pub provenance: Provenance,
}

/// burn's backends seed one global generator; holding this while seeding and initialising
/// keeps concurrent initialisations (tests in one process) from interleaving.
static INIT_LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Touches every parameter: burn initialises parameters lazily, on first use, and the draws
/// must happen here, in a fixed order, while the generator is ours.
struct Materialise;

impl<B: Backend> burn::module::ModuleVisitor<B> for Materialise {
    fn visit_float<const D: usize>(&mut self, param: &burn::module::Param<Tensor<B, D>>) {
        let _ = param.val();
    }
}

/// A freshly initialised UOP-Net, the same for the same seed.
pub fn init_model<B: Backend>(cfg: &ModelConfig, seed: u64, device: &B::Device) -> UopNet<B> {
    init_network::<B, UopNet<B>>(cfg, seed, device)
}

/// A freshly initialised network of type `M`, the same for the same seed.
pub fn init_network<B: Backend, M: Network<B>>(
    cfg: &ModelConfig,
    seed: u64,
    device: &B::Device,
) -> M {
    let _guard = INIT_LOCK.lock().unwrap_or_else(|e| e.into_inner());
    B::seed(device, seed);
    let model = M::fresh(cfg, device);
    model.visit(&mut Materialise);
    model
}

fn write_json(path: &Path, value: &impl Serialize) -> Result<(), TrainerError> {
    let text =
        serde_json::to_string_pretty(value).map_err(|e| TrainerError::checkpoint(path, e))?;
    let tmp = crate::checkpoint::tmp_path(path);
    std::fs::write(&tmp, text).map_err(|e| TrainerError::io(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| TrainerError::io(path, e))
}

/// Trains the network `M` on `train` objects, validating on `val`, writing into `out`.
pub fn train<B, M>(
    train: Vec<ObjectData>,
    val: Vec<ObjectData>,
    cfg: &TrainConfig,
    out: &Path,
    opts: &RunOptions,
    device: &B::Device,
) -> Result<TrainSummary, TrainerError>
where
    B: AutodiffBackend + UopBackend,
    B::InnerBackend: UopBackend,
    M: Trainable<B> + AutodiffModule<B>,
    M::InnerModule: Validate<B::InnerBackend>,
{
    if M::ARCH != cfg.model.arch {
        return Err(TrainerError::Config(format!(
            "the recipe is for {}, the network {}",
            cfg.model.arch.name(),
            M::ARCH.name()
        )));
    }
    cfg.validate()?;
    if train.is_empty() || val.is_empty() {
        return Err(TrainerError::NoData(
            "empty training or validation set".into(),
        ));
    }
    std::fs::create_dir_all(out).map_err(|e| TrainerError::io(out, e))?;
    let paths = OutputPaths {
        dir: out.to_path_buf(),
    };
    let recorder = NamedMpkFileRecorder::<FullPrecisionSettings>::new();
    let adam =
        AdamConfig::new().with_weight_decay(Some(WeightDecayConfig::new(cfg.weight_decay as f32)));
    let mut optim = adam.init::<B, M>();
    let mut model = init_network::<B, M>(&cfg.model, cfg.seed, device);
    let mut state = TrainState {
        config: cfg.clone(),
        epoch: 0,
        best_val_loss: f64::INFINITY,
        best_epoch: 0,
        epochs_without_improvement: 0,
    };
    if opts.resume {
        let text = std::fs::read_to_string(paths.state())
            .map_err(|e| TrainerError::io(paths.state(), e))?;
        let saved: TrainState =
            serde_json::from_str(&text).map_err(|e| TrainerError::checkpoint(paths.state(), e))?;
        if saved.config.model != cfg.model {
            return Err(TrainerError::checkpoint(
                paths.state(),
                "the checkpoint's architecture differs from the requested one",
            ));
        }
        model = model
            .load_file(paths.resume_model(), &recorder, device)
            .map_err(|e| TrainerError::checkpoint(paths.resume_model(), e))?;
        let record = burn::record::Recorder::<B>::load(&recorder, paths.resume_optim(), device)
            .map_err(|e| TrainerError::checkpoint(paths.resume_optim(), e))?;
        optim = optim.load_record(record);
        state = TrainState {
            config: cfg.clone(),
            ..saved
        };
        tracing::info!(epoch = state.epoch, "resuming");
    }

    let train = Arc::new(train);
    let val = Arc::new(val);
    let per_epoch = crate::data::loader::epoch_len(&train, &cfg.data);
    let steps_per_epoch = per_epoch.div_ceil(cfg.data.batch_size);
    let total = cfg.epochs * steps_per_epoch;
    let warmup = (cfg.warmup_epochs * steps_per_epoch).min(total / 10);
    let bar = if opts.progress {
        let b = ProgressBar::new((cfg.epochs.saturating_sub(state.epoch) * steps_per_epoch) as u64);
        b.set_style(
            ProgressStyle::with_template(
                "{elapsed_precise} [{bar:30}] {pos}/{len} steps, eta {eta} {msg}",
            )
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        b
    } else {
        ProgressBar::hidden()
    };
    // Without a terminal (a run in the background, logs to a file) the bar draws nothing:
    // plain lines every tenth of an epoch show progress there instead.
    let plain = opts.progress && bar.is_hidden();
    let plain_every = steps_per_epoch.div_ceil(10).max(1);

    let mut history = Vec::new();
    let mut stopped_early = false;
    for epoch in state.epoch..cfg.epochs {
        let started = Instant::now();
        let mut waited = 0.0;
        let (mut sum, mut sem, mut ins, mut seen) = (0.0, 0.0, 0.0, 0usize);
        let mut lr = cfg.lr;
        let rx = epoch_batches(
            train.clone(),
            cfg.data.clone(),
            cfg.seed,
            epoch as u64,
            true,
        );
        let mut step_in_epoch = 0;
        loop {
            let t = Instant::now();
            let Ok(batch) = rx.recv() else { break };
            waited += t.elapsed().as_secs_f64();
            lr = cfg.lr_at(epoch * steps_per_epoch + step_in_epoch, warmup, total);
            let parts: Vec<BatchTensors<B>> = batch
                .split(cfg.micro_batch)
                .iter()
                .map(|part| batch_tensors::<B>(part, device))
                .collect();
            let (next, losses) = train_step(model, &mut optim, &parts, &cfg.loss, lr);
            model = next;
            sum += losses.0 * batch.b as f64;
            sem += losses.1 * batch.b as f64;
            ins += losses.2 * batch.b as f64;
            seen += batch.b;
            step_in_epoch += 1;
            bar.inc(1);
            if plain && step_in_epoch % plain_every == 0 {
                eprintln!(
                    "epoch {}/{}: step {step_in_epoch}/{steps_per_epoch}, train loss {:.4}, {:.0} s",
                    epoch + 1,
                    cfg.epochs,
                    sum / seen.max(1) as f64,
                    started.elapsed().as_secs_f64()
                );
            }
        }
        let seen = seen.max(1) as f64;
        let eval = model.valid().validate(val.clone(), cfg, &device.clone());
        let m = EpochMetrics {
            epoch: epoch + 1,
            lr,
            train_loss: sum / seen,
            train_semantic: sem / seen,
            train_instance: ins / seen,
            val_loss: eval.loss,
            val_semantic: eval.semantic,
            val_instance: eval.instance,
            val_accuracy: eval.counts.accuracy(),
            val_stable_iou: eval.counts.iou(),
            val_normal_error_deg: eval.normal_error_deg,
            val_no_plane: eval.no_plane,
            data_wait_s: waited,
            epoch_s: started.elapsed().as_secs_f64(),
        };
        bar.set_message(format!(
            "epoch {} loss {:.4} val {:.4} acc {:.3}",
            m.epoch, m.train_loss, m.val_loss, m.val_accuracy
        ));
        if plain {
            eprintln!(
                "epoch {}/{} done: train loss {:.4}, val loss {:.4}, point accuracy {:.3}, {:.0} s",
                m.epoch, cfg.epochs, m.train_loss, m.val_loss, m.val_accuracy, m.epoch_s
            );
        }
        tracing::info!(
            epoch = m.epoch,
            train_loss = m.train_loss,
            val_loss = m.val_loss,
            val_accuracy = m.val_accuracy,
            data_wait_s = m.data_wait_s,
            "epoch done"
        );
        metrics::append_csv(&paths.metrics(), &m)?;

        state.epoch = epoch + 1;
        let meta = CheckpointMeta {
            format: format_of(M::ARCH).into(),
            model: cfg.model.clone(),
            points: cfg.data.points,
            infer: InferParams {
                points: cfg.data.points,
                ..cfg.infer.clone()
            },
            epoch: state.epoch,
            val_loss: Some(m.val_loss),
            provenance: Some(Provenance {
                trainer_version: env!("CARGO_PKG_VERSION").into(),
                // A plain struct of numbers and strings always serialises.
                recipe: serde_json::to_value(cfg).unwrap_or_default(),
                ..opts.provenance.clone()
            }),
        };
        let inner = model.valid();
        save_model(&inner, &meta, &paths.last())?;
        if m.val_loss < state.best_val_loss {
            state.best_val_loss = m.val_loss;
            state.best_epoch = state.epoch;
            state.epochs_without_improvement = 0;
            save_model(&inner, &meta, &paths.best())?;
        } else {
            state.epochs_without_improvement += 1;
        }
        // burn sets the extension ".mpk"; write under a temporary name and rename, so a crash leaves the
        // previous resume state whole.
        let tmp_model = paths.dir.join("resume-model-tmp");
        model
            .clone()
            .save_file(&tmp_model, &recorder)
            .map_err(|e| TrainerError::checkpoint(&tmp_model, e))?;
        let tmp_optim = paths.dir.join("resume-optimizer-tmp");
        burn::record::Recorder::<B>::record(&recorder, optim.to_record(), tmp_optim.clone())
            .map_err(|e| TrainerError::checkpoint(&tmp_optim, e))?;
        for (tmp, dst) in [
            (tmp_model, paths.resume_model()),
            (tmp_optim, paths.resume_optim()),
        ] {
            let (from, to) = (tmp.with_extension("mpk"), dst.with_extension("mpk"));
            std::fs::rename(&from, &to).map_err(|e| TrainerError::io(&to, e))?;
        }
        write_json(&paths.state(), &state)?;
        history.push(m);
        if state.epochs_without_improvement >= cfg.patience {
            stopped_early = true;
            tracing::info!(
                epoch = state.epoch,
                "early stop: no better validation loss in {} epochs",
                cfg.patience
            );
            break;
        }
    }
    bar.finish_and_clear();
    Ok(TrainSummary {
        history,
        best_val_loss: state.best_val_loss,
        best_epoch: state.best_epoch,
        stopped_early,
        best: paths.best(),
        last: paths.last(),
    })
}
