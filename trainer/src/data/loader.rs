//! Batches for an epoch, built on a background thread (samples in parallel with rayon) and
//! handed over through a bounded channel, so loading overlaps the training step.

use std::sync::mpsc::{sync_channel, Receiver};
use std::sync::Arc;

use glam::DVec3;
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::augment::{augment, AugmentConfig};
use super::cloud::{Cloud, ObjectData};
use super::normalise::{normalise, resample, to_principal_frame};
use super::synth_view::{random_direction, visible_points};

/// What the loader feeds the network: cloud size, batch, which views, augmentation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DataConfig {
    /// Points per cloud.
    pub points: usize,
    /// Clouds per optimiser step (the effective batch; micro-batches split it).
    pub batch_size: usize,
    /// Use the partial views stored in the shards.
    pub stored_views: bool,
    /// Views synthesised per object and epoch from the labelled surface (fresh ones each epoch).
    pub synth_views: usize,
    /// Augmentation applied to every training cloud.
    pub augment: AugmentConfig,
    /// Batches prepared ahead of the training step.
    pub prefetch: usize,
    /// What each point's label says (the stable labels of the shards in every recipe before
    /// this field).
    #[serde(default)]
    pub labels: Labels,
    /// Turn each cloud, after augmentation, into its principal frame (and its labels' planes
    /// and targets with it); see [`super::normalise::principal_frame`].
    #[serde(default)]
    pub pca_frame: bool,
}

/// What the per-point label of a training cloud is.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Labels {
    /// The shards' labels: support points of stable planes, with their plane instances.
    #[default]
    Stable,
    /// The object's natural base, as Upright-Net's paper labels it: the points of the
    /// upright pose's bottom. The meshes' own frame is that pose (the labeller keeps the
    /// orientation; generated meshes stand on z = 0), so a point is on the base when its height
    /// above the surface's lowest point is within `fraction` of the surface's height, the
    /// support rule of the stable labels (paper: bottom 5 %) applied to the upright pose.
    UprightBase {
        /// Fraction of the object's height.
        fraction: f64,
    },
    /// The whole surface, for completion: the labelled surface cloud resampled to `points`,
    /// in the cloud's frame (normalised by the partial cloud, turned and sheared with it, not
    /// jittered).
    Surface {
        /// Points of the target cloud.
        points: usize,
    },
}

impl Labels {
    /// The upright base at the stable labels' 5 %.
    pub const UPRIGHT: Labels = Labels::UprightBase { fraction: 0.05 };
    /// The whole surface at 1,024 points.
    pub const SURFACE: Labels = Labels::Surface { points: 1024 };
}

impl Default for DataConfig {
    fn default() -> Self {
        DataConfig {
            points: 2048,
            batch_size: 32,
            stored_views: true,
            synth_views: 2,
            augment: AugmentConfig::default(),
            prefetch: 4,
            labels: Labels::Stable,
            pca_frame: false,
        }
    }
}

/// A batch, host side: `b` clouds of `n` normalised points.
#[derive(Debug, Clone, PartialEq)]
pub struct Batch {
    /// Clouds in the batch.
    pub b: usize,
    /// Points per cloud.
    pub n: usize,
    /// `b · n · 3` coordinates.
    pub points: Vec<f32>,
    /// Per cloud and point: a support point of some stable plane.
    pub stable: Vec<Vec<bool>>,
    /// Per cloud and point: the stable-plane instance label, −1 for none.
    pub instance: Vec<Vec<i32>>,
    /// Per cloud: the object's plane normals (index = instance label), in the cloud's
    /// (normalised, augmented) frame.
    pub plane_normals: Vec<Vec<[f64; 3]>>,
    /// Per cloud, with upright-base labels: the base plane in the cloud's (normalised,
    /// augmented) frame as an outward (downward) unit normal `n` and offset `d`, the plane
    /// `n · x = d`; `None` with stable labels.
    pub base_planes: Vec<Option<[f64; 4]>>,
    /// With surface labels: the whole surfaces, the same number of points for each cloud
    /// ([`Batch::target_points`]), `b · that · 3` coordinates in each cloud's frame; empty
    /// otherwise.
    pub targets: Vec<f32>,
}

impl Batch {
    /// Points of each cloud's surface target (0 without surface labels).
    pub fn target_points(&self) -> usize {
        self.targets.len() / (3 * self.b).max(1)
    }

    /// The batch cut into consecutive parts of at most `size` clouds (micro-batches), in
    /// order; `size` 0 is taken as 1.
    pub fn split(&self, size: usize) -> Vec<Batch> {
        let size = size.max(1);
        (0..self.b)
            .step_by(size)
            .map(|start| {
                let end = (start + size).min(self.b);
                Batch {
                    b: end - start,
                    n: self.n,
                    points: self.points[start * self.n * 3..end * self.n * 3].to_vec(),
                    stable: self.stable[start..end].to_vec(),
                    instance: self.instance[start..end].to_vec(),
                    plane_normals: self.plane_normals[start..end].to_vec(),
                    base_planes: self.base_planes[start..end].to_vec(),
                    targets: {
                        let t = self.target_points() * 3;
                        self.targets[start * t..end * t].to_vec()
                    },
                }
            })
            .collect()
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum ViewRef {
    Stored(usize),
    Synth(usize),
}

/// One source of a sample: an object and a view of it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Item {
    object: usize,
    view: ViewRef,
}

/// SplitMix64 finaliser: independent seeds from (seed, epoch, item).
fn mix(a: u64, b: u64, c: u64) -> u64 {
    let mut z = a
        .wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add(b.wrapping_mul(0xBF58_476D_1CE4_E5B9))
        .wrapping_add(c.wrapping_mul(0x94D0_49BB_1331_11EB));
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Fewest points a view may have before the sample falls back to the whole surface.
const MIN_VIEW_POINTS: usize = 32;

/// Which samples an epoch holds, in training order (shuffled when `shuffle`).
fn items(
    objects: &[ObjectData],
    cfg: &DataConfig,
    seed: u64,
    epoch: u64,
    shuffle: bool,
) -> Vec<Item> {
    let mut out = Vec::new();
    for (o, obj) in objects.iter().enumerate() {
        if cfg.stored_views {
            out.extend((0..obj.views.len()).map(|v| Item {
                object: o,
                view: ViewRef::Stored(v),
            }));
        }
        let synth = if cfg.stored_views && !obj.views.is_empty() {
            cfg.synth_views
        } else {
            cfg.synth_views.max(1)
        };
        out.extend((0..synth).map(|v| Item {
            object: o,
            view: ViewRef::Synth(v),
        }));
    }
    if shuffle {
        out.shuffle(&mut ChaCha8Rng::seed_from_u64(mix(seed, epoch, u64::MAX)));
    }
    out
}

/// Samples in an epoch (for progress bars).
pub fn epoch_len(objects: &[ObjectData], cfg: &DataConfig) -> usize {
    items(objects, cfg, 0, 0, false).len()
}

/// One training sample: the cloud, the object's plane normals, the base plane (upright labels),
/// the whole surface (surface labels).
type Sample = (Cloud, Vec<[f64; 3]>, Option<[f64; 4]>, Vec<[f32; 3]>);

fn sample(
    obj: &ObjectData,
    item: Item,
    cfg: &DataConfig,
    augment_cfg: &AugmentConfig,
    seed: u64,
) -> Sample {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut cloud = match item.view {
        ViewRef::Stored(v) => obj.views[v].clone(),
        ViewRef::Synth(_) => visible_points(obj, random_direction(&mut rng)),
    };
    if cloud.len() < MIN_VIEW_POINTS {
        cloud = obj.surface.clone();
    }
    let idx = resample(cloud.len(), cfg.points, mix(seed, 1, 0));
    let mut cloud = cloud.pick(&idx);
    let base = match cfg.labels {
        Labels::UprightBase { fraction } => Some(upright_base(obj, &mut cloud, fraction)),
        Labels::Stable | Labels::Surface { .. } => None,
    };
    let norm = normalise(&mut cloud.points);
    // Normals transform with the points' linear part; recover it from the augmentation by
    // augmenting unit vectors alongside the cloud is overkill for a metric, so normals are
    // reported only for unaugmented (validation) clouds.
    let mut linear = augment(&mut cloud, augment_cfg, &mut rng);
    if cfg.pca_frame {
        // A rotation: it moves planes and targets as it moves the points.
        linear = to_principal_frame(&mut cloud.points) * linear;
    }
    let base_plane = base.map(|z| {
        // The base plane z = z0, outward normal −z, through the cloud's transforms: a point of
        // it moves with the points, the normal with the inverse transpose.
        let c = norm.centroid.map(f64::from);
        let on_plane = DVec3::new(0.0, 0.0, z - c[2]) * f64::from(norm.scale);
        let point = linear * on_plane;
        let normal = (linear.inverse().transpose() * DVec3::NEG_Z).normalize_or_zero();
        [normal.x, normal.y, normal.z, normal.dot(point)]
    });
    let target = match cfg.labels {
        Labels::Surface { points } => {
            let idx = resample(obj.surface.len(), points, mix(seed, 2, 0));
            idx.iter()
                .map(|&i| {
                    let p = norm.apply(obj.surface.points[i]);
                    let v = linear * DVec3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
                    [v.x as f32, v.y as f32, v.z as f32]
                })
                .collect()
        }
        Labels::Stable | Labels::UprightBase { .. } => Vec::new(),
    };
    (cloud, obj.plane_normals.clone(), base_plane, target)
}

/// Replaces the labels of `cloud` (object frame) with the upright base's: `stable` for the
/// points within `fraction` of the object's height of its lowest surface point, no instances.
/// Returns the base's height z0.
fn upright_base(obj: &ObjectData, cloud: &mut Cloud, fraction: f64) -> f64 {
    let (lo, hi) = obj
        .surface
        .points
        .iter()
        .chain(&cloud.points)
        .fold((f64::MAX, f64::MIN), |(lo, hi), p| {
            (lo.min(f64::from(p[2])), hi.max(f64::from(p[2])))
        });
    let limit = lo + fraction * (hi - lo).max(0.0);
    for (p, s) in cloud.points.iter().zip(cloud.stable.iter_mut()) {
        *s = f64::from(p[2]) <= limit;
    }
    cloud.instance.iter_mut().for_each(|l| *l = -1);
    lo
}

/// The batches of one epoch, in order, computed on a background thread. `train` shuffles and
/// augments; otherwise the views are fixed (the same synthesised views every epoch).
pub fn epoch_batches(
    objects: Arc<Vec<ObjectData>>,
    cfg: DataConfig,
    seed: u64,
    epoch: u64,
    train: bool,
) -> Receiver<Batch> {
    let (tx, rx) = sync_channel(cfg.prefetch.max(1));
    std::thread::spawn(move || {
        let view_epoch = if train { epoch } else { 0 };
        let list = items(&objects, &cfg, seed, view_epoch, train);
        let aug = if train {
            cfg.augment.clone()
        } else {
            AugmentConfig::none()
        };
        for (bi, chunk) in list.chunks(cfg.batch_size.max(1)).enumerate() {
            let base = bi * cfg.batch_size.max(1);
            let samples: Vec<Sample> = chunk
                .par_iter()
                .enumerate()
                .map(|(j, it)| {
                    sample(
                        &objects[it.object],
                        *it,
                        &cfg,
                        &aug,
                        mix(seed, view_epoch, (base + j) as u64),
                    )
                })
                .collect();
            let batch = Batch {
                b: samples.len(),
                n: cfg.points,
                points: samples
                    .iter()
                    .flat_map(|(c, _, _, _)| c.points.iter().flatten().copied())
                    .collect(),
                stable: samples
                    .iter()
                    .map(|(c, _, _, _)| c.stable.clone())
                    .collect(),
                instance: samples
                    .iter()
                    .map(|(c, _, _, _)| c.instance.clone())
                    .collect(),
                base_planes: samples.iter().map(|(_, _, p, _)| *p).collect(),
                targets: samples
                    .iter()
                    .flat_map(|(_, _, _, t)| t.iter().flatten().copied())
                    .collect(),
                plane_normals: samples.into_iter().map(|(_, n, _, _)| n).collect(),
            };
            if tx.send(batch).is_err() {
                return;
            }
        }
    });
    rx
}
