//! The completion network's inference: a partial cloud in, the whole surface out, in the input's
//! frame; and the Chamfer distance that measures it against an object's labelled surface.

use std::path::Path;

use burn::prelude::*;
use glam::DVec3;

use super::{InferError, InferParams};
use crate::data::normalise::{resample, Normalisation};
use crate::model::CompletionNet;
use crate::{CpuBackend, TrainerError};

/// Fewest points a cloud needs to be completed.
const MIN_POINTS: usize = 3;

/// A trained completion network on the CPU backend.
pub struct Completer {
    model: CompletionNet<CpuBackend>,
    /// The checkpoint's parameters (`points`: the input is resampled to this many).
    pub params: InferParams,
    device: burn::backend::flex::FlexDevice,
}

impl std::fmt::Debug for Completer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Completer")
            .field("params", &self.params)
            .finish_non_exhaustive()
    }
}

impl Completer {
    /// Loads a checkpoint written by `uop train --arch completion`.
    pub fn load(path: &Path) -> Result<Self, TrainerError> {
        let bytes = std::fs::read(path).map_err(|e| TrainerError::io(path, e))?;
        Self::from_bytes(bytes, path)
    }

    /// Loads checkpoint bytes; `label` names them in errors.
    pub fn from_bytes(bytes: Vec<u8>, label: &Path) -> Result<Self, TrainerError> {
        let device = Default::default();
        let (model, meta) = crate::checkpoint::load_network::<CpuBackend, CompletionNet<CpuBackend>>(
            bytes, label, &device,
        )?;
        Ok(Completer {
            model,
            params: meta.infer,
            device,
        })
    }

    /// A completer for a network in memory.
    pub fn from_model(model: CompletionNet<CpuBackend>, params: InferParams) -> Self {
        Completer {
            model,
            params,
            device: Default::default(),
        }
    }

    /// The completed surface of `points`, in their frame: the network's cloud alone (the
    /// caller may join the observed points to it).
    pub fn complete(&self, points: &[[f32; 3]]) -> Result<Vec<[f32; 3]>, InferError> {
        super::check_cloud(points, MIN_POINTS)?;
        let chosen = resample(points.len(), self.params.points, self.params.seed);
        let sample: Vec<[f32; 3]> = chosen.iter().map(|&i| points[i]).collect();
        let norm = Normalisation::of(&sample);
        let flat: Vec<f32> = sample.iter().flat_map(|p| norm.apply(*p)).collect();
        let input = Tensor::<CpuBackend, 3>::from_data(
            TensorData::new(flat, [1, sample.len(), 3]),
            &self.device,
        );
        let out: Vec<f32> = self
            .model
            .forward(input)
            .into_data()
            .to_vec()
            .unwrap_or_default();
        Ok(out
            .chunks_exact(3)
            .map(|c| [0, 1, 2].map(|a| c[a] / norm.scale + norm.centroid[a]))
            .collect())
    }
}

/// The Chamfer distance between two clouds, computed exactly on the host (every pair): the
/// mean nearest distance from `a` to `b` plus that from `b` to `a`; `None` if either is empty.
pub fn chamfer_distance(a: &[[f32; 3]], b: &[[f32; 3]]) -> Option<f64> {
    if a.is_empty() || b.is_empty() {
        return None;
    }
    let v = |p: &[f32; 3]| DVec3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
    let (a, b): (Vec<DVec3>, Vec<DVec3>) = (a.iter().map(v).collect(), b.iter().map(v).collect());
    let one_way = |from: &[DVec3], to: &[DVec3]| {
        from.iter()
            .map(|p| {
                to.iter()
                    .map(|q| p.distance_squared(*q))
                    .fold(f64::INFINITY, f64::min)
                    .sqrt()
            })
            .sum::<f64>()
            / from.len() as f64
    };
    Some(one_way(&a, &b) + one_way(&b, &a))
}
