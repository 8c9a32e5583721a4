//! One optimisation step, and the evaluation pass.

use std::sync::Arc;

use burn::optim::{GradientsAccumulator, GradientsParams, Optimizer};
use burn::prelude::*;
use burn::tensor::activation::softmax;
use burn::tensor::backend::AutodiffBackend;
use glam::DVec3;

use super::metrics::SemanticCounts;
use crate::data::{epoch_batches, Batch, DataConfig, ObjectData};
use crate::infer::{extract_planes, InferParams, PointEvidence};
use crate::loss::{
    chamfer, one_hot_stable, semantic_cross_entropy, total_loss, upright_loss, BaseTargets,
    InstanceTargets, LossConfig, Losses,
};
use crate::model::{CompletionNet, Network, UopBackend, UopNet, UprightNet};
use crate::train::TrainConfig;

/// A batch on the device.
pub struct BatchTensors<B: Backend> {
    /// Normalised points `[b, n, 3]`.
    pub points: Tensor<B, 3>,
    /// One-hot stable labels `[b, n, 2]`.
    pub semantic: Tensor<B, 3>,
    /// The instance bookkeeping of the discriminative loss.
    pub instances: InstanceTargets<B>,
    /// The true base planes of Upright-Net's loss (upright-base labels only).
    pub base: Option<BaseTargets<B>>,
    /// The whole surfaces `[b, t, 3]` the completion network is fitted to (surface labels).
    pub surfaces: Option<Tensor<B, 3>>,
}

impl<B: Backend> std::fmt::Debug for BatchTensors<B> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("BatchTensors")
            .field("points", &self.points.dims())
            .field("semantic", &self.semantic.dims())
            .finish_non_exhaustive()
    }
}

/// Uploads a host batch to `device`.
pub fn batch_tensors<B: Backend>(batch: &Batch, device: &B::Device) -> BatchTensors<B> {
    BatchTensors {
        points: Tensor::from_data(
            TensorData::new(batch.points.clone(), [batch.b, batch.n, 3]),
            device,
        ),
        semantic: one_hot_stable(&batch.stable, device),
        instances: InstanceTargets::new(&batch.instance, device),
        base: batch
            .base_planes
            .iter()
            .any(Option::is_some)
            .then(|| BaseTargets::new(&batch.base_planes, &batch.stable, device)),
        surfaces: (!batch.targets.is_empty()).then(|| {
            Tensor::from_data(
                TensorData::new(batch.targets.clone(), [batch.b, batch.target_points(), 3]),
                device,
            )
        }),
    }
}

/// A network the training loop can fit: its losses on a batch.
pub trait Trainable<B: UopBackend>: Network<B> {
    /// The losses of the network on `batch` (in training mode when `B` is an autodiff backend).
    fn losses(&self, batch: &BatchTensors<B>, cfg: &LossConfig) -> Losses<B>;
}

impl<B: UopBackend> Trainable<B> for UopNet<B> {
    fn losses(&self, batch: &BatchTensors<B>, cfg: &LossConfig) -> Losses<B> {
        let out = self.forward(batch.points.clone());
        total_loss(
            out.semantic_logits,
            out.embeddings,
            batch.semantic.clone(),
            &batch.instances,
            cfg,
        )
    }
}

impl<B: UopBackend> Trainable<B> for UprightNet<B> {
    fn losses(&self, batch: &BatchTensors<B>, cfg: &LossConfig) -> Losses<B> {
        upright_losses(self.forward(batch.points.clone()), batch, cfg)
    }
}

/// Upright-Net's loss on its `logits` for `batch`; a batch without base planes (which
/// `TrainConfig::validate` rules out for this network) has the cross-entropy alone.
fn upright_losses<B: Backend>(
    logits: Tensor<B, 3>,
    batch: &BatchTensors<B>,
    cfg: &LossConfig,
) -> Losses<B> {
    match &batch.base {
        Some(base) => upright_loss(
            logits,
            batch.points.clone(),
            batch.semantic.clone(),
            base,
            &cfg.upright,
        ),
        None => {
            let bce = semantic_cross_entropy(logits, batch.semantic.clone());
            Losses {
                total: bce.clone().mul_scalar(cfg.upright.bce_weight),
                semantic: bce,
                instance: Tensor::zeros([1], &batch.points.device()),
            }
        }
    }
}

impl<B: UopBackend> Trainable<B> for CompletionNet<B> {
    /// The Chamfer distance to the whole surface as `total` and `semantic`; `instance` is 0.
    /// A batch without surfaces (which `TrainConfig::validate` rules out) has a zero loss.
    fn losses(&self, batch: &BatchTensors<B>, _cfg: &LossConfig) -> Losses<B> {
        let device = batch.points.device();
        let cd = match &batch.surfaces {
            Some(surfaces) => chamfer(self.forward(batch.points.clone()), surfaces.clone()),
            None => Tensor::zeros([1], &device),
        };
        Losses {
            total: cd.clone(),
            semantic: cd,
            instance: Tensor::zeros([1], &device),
        }
    }
}

/// The validation pass of a network (inference mode), once per epoch.
pub trait Validate<B: UopBackend> {
    /// Losses and metrics on the fixed views of `objects`.
    fn validate(
        &self,
        objects: Arc<Vec<ObjectData>>,
        cfg: &TrainConfig,
        device: &B::Device,
    ) -> Evaluation;
}

impl<B: UopBackend> Validate<B> for UopNet<B> {
    fn validate(
        &self,
        objects: Arc<Vec<ObjectData>>,
        cfg: &TrainConfig,
        device: &B::Device,
    ) -> Evaluation {
        evaluate(
            self,
            objects,
            &cfg.data,
            &cfg.loss,
            &cfg.infer,
            cfg.normal_check_clouds,
            cfg.seed,
            cfg.micro_batch,
            device,
        )
    }
}

impl<B: UopBackend> Validate<B> for CompletionNet<B> {
    /// The mean Chamfer distance (normalised frame) as the loss; no point metrics.
    fn validate(
        &self,
        objects: Arc<Vec<ObjectData>>,
        cfg: &TrainConfig,
        device: &B::Device,
    ) -> Evaluation {
        let mut e = Evaluation {
            normal_error_deg: f64::NAN,
            ..Evaluation::default()
        };
        let mut seen = 0usize;
        let parts = epoch_batches(objects, cfg.data.clone(), cfg.seed, 0, false)
            .into_iter()
            .flat_map(|batch| batch.split(cfg.micro_batch));
        for batch in parts {
            let bt = batch_tensors::<B>(&batch, device);
            let cd = scalar(self.losses(&bt, &cfg.loss).total) * batch.b as f64;
            e.loss += cd;
            e.semantic += cd;
            seen += batch.b;
        }
        e.loss /= seen.max(1) as f64;
        e.semantic /= seen.max(1) as f64;
        e
    }
}

impl<B: UopBackend> Validate<B> for UprightNet<B> {
    fn validate(
        &self,
        objects: Arc<Vec<ObjectData>>,
        cfg: &TrainConfig,
        device: &B::Device,
    ) -> Evaluation {
        evaluate_upright(self, objects, cfg, device)
    }
}

fn scalar<B: Backend>(t: Tensor<B, 1>) -> f64 {
    t.into_scalar().elem::<f64>()
}

/// Forward, backward and an Adam step at learning rate `lr` on one batch given as `parts`
/// (micro-batches, run one after the other so that memory holds one part's activations): each
/// part's loss is weighted by its share of the batch's clouds, so the summed gradients are the
/// whole batch's (BatchNorm statistics are each part's own). Returns the updated model and the
/// batch's (total, semantic, instance) losses.
pub fn train_step<B, M, O>(
    model: M,
    optim: &mut O,
    parts: &[BatchTensors<B>],
    loss_cfg: &LossConfig,
    lr: f64,
) -> (M, (f64, f64, f64))
where
    B: AutodiffBackend + UopBackend,
    M: Trainable<B> + burn::module::AutodiffModule<B>,
    O: Optimizer<M, B>,
{
    let clouds: usize = parts.iter().map(|p| p.points.dims()[0]).sum();
    let mut accumulated = GradientsAccumulator::<M>::new();
    let mut values = (0.0, 0.0, 0.0);
    for part in parts {
        let share = part.points.dims()[0] as f64 / clouds.max(1) as f64;
        let losses = model.losses(part, loss_cfg);
        let grads =
            GradientsParams::from_grads(losses.total.clone().mul_scalar(share).backward(), &model);
        accumulated.accumulate(&model, grads);
        values.0 += share * scalar(losses.total.detach());
        values.1 += share * scalar(losses.semantic.detach());
        values.2 += share * scalar(losses.instance.detach());
    }
    (optim.step(lr, model, accumulated.grads()), values)
}

/// Validation losses and metrics of a model, from [`evaluate`].
#[derive(Debug, Clone, Default)]
pub struct Evaluation {
    /// Mean total loss.
    pub loss: f64,
    /// Mean semantic loss.
    pub semantic: f64,
    /// Mean instance loss.
    pub instance: f64,
    /// Point classification counts.
    pub counts: SemanticCounts,
    /// Mean plane-normal error in degrees over the checked clouds that gave a plane (NaN when none did).
    pub normal_error_deg: f64,
    /// Checked clouds where no plane was found.
    pub no_plane: usize,
}

/// Losses and metrics of `model` (inference mode) on the fixed views of `objects`; the full
/// inference runs on the first `normal_clouds` clouds for the plane-normal error. Batches run
/// `micro_batch` clouds at a time.
#[allow(clippy::too_many_arguments)]
pub fn evaluate<B: UopBackend>(
    model: &UopNet<B>,
    objects: Arc<Vec<ObjectData>>,
    data: &DataConfig,
    loss_cfg: &LossConfig,
    infer: &InferParams,
    normal_clouds: usize,
    seed: u64,
    micro_batch: usize,
    device: &B::Device,
) -> Evaluation {
    let mut e = Evaluation::default();
    let (mut seen, mut checked, mut err_sum, mut err_n) = (0usize, 0usize, 0.0, 0usize);
    let parts = epoch_batches(objects, data.clone(), seed, 0, false)
        .into_iter()
        .flat_map(|batch| batch.split(micro_batch));
    for batch in parts {
        let bt = batch_tensors::<B>(&batch, device);
        let out = model.forward(bt.points.clone());
        let losses = total_loss(
            out.semantic_logits.clone(),
            out.embeddings.clone(),
            bt.semantic,
            &bt.instances,
            loss_cfg,
        );
        let b = batch.b as f64;
        e.loss += scalar(losses.total) * b;
        e.semantic += scalar(losses.semantic) * b;
        e.instance += scalar(losses.instance) * b;
        seen += batch.b;
        let prob: Vec<f32> = softmax(out.semantic_logits, 2)
            .slice([0..batch.b, 0..batch.n, 1..2])
            .into_data()
            .to_vec()
            .unwrap_or_default();
        for (bi, truth) in batch.stable.iter().enumerate() {
            for (i, &t) in truth.iter().enumerate() {
                e.counts.add(
                    f64::from(prob[bi * batch.n + i]) > infer.stable_threshold,
                    t,
                );
            }
        }
        if checked >= normal_clouds {
            continue;
        }
        let dim = out.embeddings.dims()[2];
        let emb: Vec<f32> = out.embeddings.into_data().to_vec().unwrap_or_default();
        for bi in 0..batch.b {
            if checked >= normal_clouds {
                break;
            }
            checked += 1;
            let n = batch.n;
            let pts: Vec<DVec3> = (0..n)
                .map(|i| {
                    let p = &batch.points[(bi * n + i) * 3..(bi * n + i) * 3 + 3];
                    DVec3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]))
                })
                .collect();
            let pr: Vec<f64> = prob[bi * n..(bi + 1) * n]
                .iter()
                .map(|p| f64::from(*p))
                .collect();
            let planes = extract_planes(
                &PointEvidence {
                    points: &pts,
                    stable_prob: &pr,
                    embeddings: &emb[bi * n * dim..(bi + 1) * n * dim],
                    dim,
                },
                infer,
            );
            // True stable planes seen in this cloud (validation clouds are not rotated, so the
            // object-frame normals hold).
            let mut truth: Vec<DVec3> = batch.instance[bi]
                .iter()
                .filter(|&&l| l >= 0)
                .filter_map(|&l| batch.plane_normals[bi].get(l as usize))
                .map(|n| DVec3::from_array(*n))
                .collect();
            truth.dedup();
            match (planes.first(), truth.is_empty()) {
                (Some(p), false) => {
                    let n = DVec3::from_array(p.normal);
                    let best = truth
                        .iter()
                        .map(|t| n.angle_between(*t).to_degrees())
                        .fold(f64::INFINITY, f64::min);
                    err_sum += best;
                    err_n += 1;
                }
                (None, _) => e.no_plane += 1,
                _ => {}
            }
        }
    }
    let seen = seen.max(1) as f64;
    e.loss /= seen;
    e.semantic /= seen;
    e.instance /= seen;
    e.normal_error_deg = if err_n > 0 {
        err_sum / err_n as f64
    } else {
        f64::NAN
    };
    e
}

/// Upright-Net's validation: its loss, the base points' classification and, on the first
/// `normal_check_clouds` clouds showing the base, the angle between its placement and the true
/// base's normal (a cloud where it places nothing counts in `no_plane`).
pub fn evaluate_upright<B: UopBackend>(
    model: &UprightNet<B>,
    objects: Arc<Vec<ObjectData>>,
    cfg: &TrainConfig,
    device: &B::Device,
) -> Evaluation {
    let mut e = Evaluation::default();
    let (mut seen, mut checked, mut err_sum, mut err_n) = (0usize, 0usize, 0.0, 0usize);
    let parts = epoch_batches(objects, cfg.data.clone(), cfg.seed, 0, false)
        .into_iter()
        .flat_map(|batch| batch.split(cfg.micro_batch));
    for batch in parts {
        let bt = batch_tensors::<B>(&batch, device);
        let logits = model.forward(bt.points.clone());
        let losses = upright_losses(logits.clone(), &bt, &cfg.loss);
        let b = batch.b as f64;
        e.loss += scalar(losses.total) * b;
        e.semantic += scalar(losses.semantic) * b;
        e.instance += scalar(losses.instance) * b;
        seen += batch.b;
        let prob: Vec<f32> = softmax(logits, 2)
            .slice([0..batch.b, 0..batch.n, 1..2])
            .into_data()
            .to_vec()
            .unwrap_or_default();
        for (bi, truth) in batch.stable.iter().enumerate() {
            let n = batch.n;
            for (i, &t) in truth.iter().enumerate() {
                e.counts
                    .add(f64::from(prob[bi * n + i]) > cfg.infer.stable_threshold, t);
            }
            let Some(plane) = batch.base_planes[bi] else {
                continue;
            };
            if checked >= cfg.normal_check_clouds || !truth.iter().any(|&t| t) {
                continue;
            }
            checked += 1;
            let pts: Vec<DVec3> = batch.points[bi * n * 3..(bi + 1) * n * 3]
                .chunks_exact(3)
                .map(|p| DVec3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2])))
                .collect();
            let pr: Vec<f64> = prob[bi * n..(bi + 1) * n]
                .iter()
                .map(|&p| f64::from(p))
                .collect();
            match crate::infer::upright::upright_placement(&pts, &pr, &cfg.infer) {
                Some(normal) => {
                    err_sum += normal
                        .angle_between(DVec3::new(plane[0], plane[1], plane[2]))
                        .to_degrees();
                    err_n += 1;
                }
                None => e.no_plane += 1,
            }
        }
    }
    let seen = seen.max(1) as f64;
    e.loss /= seen;
    e.semantic /= seen;
    e.instance /= seen;
    e.normal_error_deg = if err_n > 0 {
        err_sum / err_n as f64
    } else {
        f64::NAN
    };
    e
}
