//! Entry points for the command line: train from a dataset directory on a chosen device, and
//! the speed measurements.

use std::path::Path;
use std::str::FromStr;
use std::time::Instant;

use burn::optim::decay::WeightDecayConfig;
use burn::optim::AdamConfig;
use burn::tensor::backend::AutodiffBackend;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::checkpoint::Provenance;
use crate::data::source::{load_dir, split_objects};
use crate::data::Batch;
use crate::infer::calibrate::{calibrate_threshold, threshold_grid, LabelledView};
use crate::infer::ThresholdCalibration;
use crate::model::{Arch, CompletionNet, UopBackend, UopNet, UprightNet};
use crate::train::{
    batch_tensors, init_model, train, train_step, RunOptions, TrainConfig, TrainSummary,
};
use crate::TrainerError;
use sha2::{Digest, Sha256};

/// Where training and benchmarks run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DeviceKind {
    /// burn's flex CPU backend (always built).
    Cpu,
    /// burn's CUDA backend (needs the `cuda` feature and a GPU).
    Cuda,
}

/// A device name that is neither `cpu` nor `cuda`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown device {0:?} (cpu or cuda)")]
pub struct UnknownDevice(pub String);

impl FromStr for DeviceKind {
    type Err = UnknownDevice;
    fn from_str(s: &str) -> Result<Self, UnknownDevice> {
        match s {
            "cpu" => Ok(DeviceKind::Cpu),
            "cuda" => Ok(DeviceKind::Cuda),
            _ => Err(UnknownDevice(s.to_string())),
        }
    }
}

/// Trains on the shards in `data` (its split.json, or the default 8:2 split), writing into `out`.
pub fn train_dir(
    data: &Path,
    out: &Path,
    cfg: &TrainConfig,
    device: DeviceKind,
    opts: &RunOptions,
) -> Result<TrainSummary, TrainerError> {
    cfg.validate()?;
    let objects = load_dir(data)?;
    let (train_set, val_set) = split_objects(data, objects)?;
    let opts = &RunOptions {
        provenance: Provenance {
            dataset: data.display().to_string(),
            dataset_manifest_sha256: file_sha256(&data.join(uop_dataset::MANIFEST_FILE))?,
            split_sha256: file_sha256(&data.join(uop_dataset::SPLIT_FILE))?,
            ..opts.provenance.clone()
        },
        ..opts.clone()
    };
    tracing::info!(
        train = train_set.len(),
        validation = val_set.len(),
        "objects loaded"
    );
    match device {
        DeviceKind::Cpu => train_arch::<crate::CpuTrainBackend>(train_set, val_set, cfg, out, opts),
        #[cfg(feature = "cuda")]
        DeviceKind::Cuda => {
            train_arch::<crate::CudaTrainBackend>(train_set, val_set, cfg, out, opts)
        }
        #[cfg(not(feature = "cuda"))]
        DeviceKind::Cuda => Err(TrainerError::DeviceUnavailable("cuda".into())),
    }
}

/// [`train`] of the recipe's architecture on backend `B`'s default device.
fn train_arch<B>(
    train_set: Vec<crate::data::ObjectData>,
    val_set: Vec<crate::data::ObjectData>,
    cfg: &TrainConfig,
    out: &Path,
    opts: &RunOptions,
) -> Result<TrainSummary, TrainerError>
where
    B: AutodiffBackend + UopBackend,
    B::InnerBackend: UopBackend,
{
    let device = Default::default();
    match cfg.model.arch {
        Arch::UopNet => train::<B, UopNet<B>>(train_set, val_set, cfg, out, opts, &device),
        Arch::UprightNet => train::<B, UprightNet<B>>(train_set, val_set, cfg, out, opts, &device),
        Arch::Completion => {
            train::<B, CompletionNet<B>>(train_set, val_set, cfg, out, opts, &device)
        }
    }
}

/// Chooses the stable threshold of the checkpoint `model` on the partial views of the validation
/// split of `data` (its split.json, else the default split: the same objects training held out)
/// and writes the checkpoint with it, and the whole grid in its provenance, to `out` (which may
/// be `model`). At most `max_views` views per object are used, each resampled to every count of
/// `point_counts` (empty: the checkpoint's own); `progress` gets its length and
/// advances by one per view.
pub fn calibrate_checkpoint(
    model: &Path,
    data: &Path,
    out: &Path,
    max_views: Option<usize>,
    point_counts: &[usize],
    progress: &indicatif::ProgressBar,
) -> Result<ThresholdCalibration, TrainerError> {
    let device = Default::default();
    let (net, mut meta) = crate::checkpoint::load_model::<crate::CpuBackend>(model, &device)?;
    let (_, val) = split_objects(data, load_dir(data)?)?;
    let views: Vec<LabelledView> = val
        .iter()
        .flat_map(|o| {
            o.views
                .iter()
                .take(max_views.unwrap_or(usize::MAX))
                .map(|v| {
                    let mut seen: Vec<usize> = v
                        .instance
                        .iter()
                        .filter_map(|&l| usize::try_from(l).ok())
                        .collect();
                    seen.sort_unstable();
                    seen.dedup();
                    LabelledView {
                        points: v.points.clone(),
                        stable_normals: seen
                            .iter()
                            .filter_map(|&l| o.plane_normals.get(l))
                            .map(|n| glam::DVec3::from_array(*n))
                            .collect(),
                    }
                })
        })
        .collect();
    if views.iter().all(|v| v.stable_normals.is_empty()) {
        return Err(TrainerError::NoData(format!(
            "no validation view of {} shows a stable plane: nothing to calibrate on",
            data.display()
        )));
    }
    if let Some(&bad) = point_counts.iter().find(|&&p| p < meta.model.k.max(3)) {
        return Err(TrainerError::Config(format!(
            "cannot resample to {bad} points: the network's neighbourhoods need at least {}",
            meta.model.k.max(3)
        )));
    }
    let own = [meta.infer.points];
    let point_counts = if point_counts.is_empty() {
        &own[..]
    } else {
        point_counts
    };
    let predictor = crate::infer::Predictor::from_model(net.clone(), meta.infer.clone());
    progress.set_length(
        views
            .iter()
            .filter(|v| !v.stable_normals.is_empty())
            .count() as u64,
    );
    let calibration = calibrate_threshold(
        &predictor,
        &views,
        point_counts,
        &threshold_grid(),
        SUCCESS_DEG,
        progress,
    )
    .map_err(|e| TrainerError::NoData(format!("a validation view: {e}")))?;
    meta.infer.stable_threshold = calibration.threshold;
    meta.infer.fallback = calibration.fallback;
    meta.infer.settle = calibration.settle;
    meta.infer.points = calibration.points;
    meta.provenance
        .get_or_insert_with(Provenance::default)
        .calibration = Some(calibration.clone());
    crate::checkpoint::save_model(&net, &meta, out)?;
    Ok(calibration)
}

/// The evaluation's success angle: a placement succeeds when the object turns less than this.
const SUCCESS_DEG: f64 = 10.0;

/// SHA-256 (hex) of a file, `None` when it does not exist.
fn file_sha256(path: &Path) -> Result<Option<String>, TrainerError> {
    match std::fs::read(path) {
        Ok(bytes) => Ok(Some(hex::encode(Sha256::digest(bytes)))),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(TrainerError::io(path, e)),
    }
}

/// A batch of random clouds with random labels: speed does not depend on the values.
pub fn random_batch(b: usize, n: usize, seed: u64) -> Batch {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let instance: Vec<Vec<i32>> = (0..b)
        .map(|_| (0..n).map(|_| rng.gen_range(-1..4)).collect())
        .collect();
    Batch {
        b,
        n,
        points: (0..b * n * 3).map(|_| rng.gen_range(-1.0..1.0)).collect(),
        stable: instance
            .iter()
            .map(|c| c.iter().map(|l| *l >= 0).collect())
            .collect(),
        instance,
        plane_normals: vec![Vec::new(); b],
        base_planes: vec![None; b],
        targets: Vec::new(),
    }
}

fn bench_steps<B: AutodiffBackend + UopBackend>(
    cfg: &TrainConfig,
    steps: usize,
    device: &B::Device,
) -> Vec<f64> {
    let mut model = init_model::<B>(&cfg.model, cfg.seed, device);
    let mut optim = AdamConfig::new()
        .with_weight_decay(Some(WeightDecayConfig::new(cfg.weight_decay as f32)))
        .init::<B, crate::model::UopNet<B>>();
    let batch = random_batch(cfg.data.batch_size, cfg.data.points, cfg.seed);
    let mut times = Vec::with_capacity(steps);
    for _ in 0..steps {
        let t = Instant::now();
        let parts: Vec<_> = batch
            .split(cfg.micro_batch)
            .iter()
            .map(|part| batch_tensors::<B>(part, device))
            .collect();
        // Reading the loss back synchronises, so the time covers the whole step.
        let (next, _) = train_step(model, &mut optim, &parts, &cfg.loss, cfg.lr);
        model = next;
        times.push(t.elapsed().as_secs_f64());
    }
    times
}

/// Seconds per training step (batch × points of `cfg`, in micro-batches of `cfg.micro_batch`)
/// for `steps` steps; the first includes warm-up (allocations, kernel compilation on CUDA).
pub fn bench_train(
    cfg: &TrainConfig,
    steps: usize,
    device: DeviceKind,
) -> Result<Vec<f64>, TrainerError> {
    match device {
        DeviceKind::Cpu => Ok(bench_steps::<crate::CpuTrainBackend>(
            cfg,
            steps,
            &Default::default(),
        )),
        #[cfg(feature = "cuda")]
        DeviceKind::Cuda => Ok(bench_steps::<crate::CudaTrainBackend>(
            cfg,
            steps,
            &Default::default(),
        )),
        #[cfg(not(feature = "cuda"))]
        DeviceKind::Cuda => Err(TrainerError::DeviceUnavailable("cuda".into())),
    }
}

/// Milliseconds per forward pass of the network alone (inference mode, CPU) on a random cloud
/// of `points` points, for `calls` calls.
pub fn bench_network(cfg: &TrainConfig, points: usize, calls: usize) -> Vec<f64> {
    use burn::prelude::*;
    let device = Default::default();
    let model = init_model::<crate::CpuBackend>(&cfg.model, cfg.seed, &device);
    let cloud = random_batch(1, points, cfg.seed).points;
    (0..calls)
        .map(|_| {
            let t = Instant::now();
            let x = Tensor::<crate::CpuBackend, 3>::from_data(
                TensorData::new(cloud.clone(), [1, points, 3]),
                &device,
            );
            let out = model.forward(x);
            let _ = out.embeddings.into_data();
            t.elapsed().as_secs_f64() * 1e3
        })
        .collect()
}

/// Milliseconds per `Predictor::predict` call on CPU for a random cloud of `points` points
/// (an untrained network of `cfg`: the cost does not depend on the weights, except through how
/// many points the post-processing sees as stable).
pub fn bench_inference(cfg: &TrainConfig, points: usize, calls: usize) -> Vec<f64> {
    let model = init_model::<crate::CpuBackend>(&cfg.model, cfg.seed, &Default::default());
    let predictor = crate::infer::Predictor::from_model(
        model,
        crate::infer::InferParams {
            points: cfg.data.points,
            ..cfg.infer.clone()
        },
    );
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let cloud: Vec<[f32; 3]> = (0..points)
        .map(|_| [0; 3].map(|_: i32| rng.gen_range(-0.1f32..0.1)))
        .collect();
    (0..calls)
        .map(|_| {
            let t = Instant::now();
            let _ = predictor.predict(&cloud);
            t.elapsed().as_secs_f64() * 1e3
        })
        .collect()
}
