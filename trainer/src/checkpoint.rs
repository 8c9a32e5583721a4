//! Checkpoints: the model's tensors in safetensors, with the architecture, the input
//! normalisation and the inference parameters as JSON in the file's metadata, so one file is
//! enough to predict, on any device. Training state for `--resume` lives beside it.

use std::path::{Path, PathBuf};

use burn::prelude::*;
use burn_store::{ModuleSnapshot, SafetensorsStore};
use serde::{Deserialize, Serialize};

use crate::infer::params::{InferParams, ThresholdCalibration};
use crate::model::{Arch, ModelConfig, Network, UopNet};
use crate::TrainerError;

/// The `format` a UOP-Net checkpoint's metadata must carry; bumped when the tensor layout
/// changes.
pub const CHECKPOINT_FORMAT: &str = "uop-net/1";
/// The `format` of an Upright-Net checkpoint.
pub const UPRIGHT_FORMAT: &str = "upright-net/1";
/// The `format` of a completion network's checkpoint.
pub const COMPLETION_FORMAT: &str = "completion/1";

/// The `format` a checkpoint of `arch` carries.
pub fn format_of(arch: Arch) -> &'static str {
    match arch {
        Arch::UopNet => CHECKPOINT_FORMAT,
        Arch::UprightNet => UPRIGHT_FORMAT,
        Arch::Completion => COMPLETION_FORMAT,
    }
}
/// Metadata key holding [`CheckpointMeta`] as JSON.
const META_KEY: &str = "uop_net";

/// What a checkpoint says about itself, stored as JSON in the safetensors metadata.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CheckpointMeta {
    /// Always [`CHECKPOINT_FORMAT`]; a loader refuses anything else.
    pub format: String,
    /// The network's architecture, enough to rebuild it before loading the tensors.
    pub model: ModelConfig,
    /// Points per cloud the network saw in training.
    pub points: usize,
    /// The inference parameters (mean-shift, RANSAC, scoring) that go with these weights.
    pub infer: InferParams,
    /// Epochs completed when this was written.
    pub epoch: usize,
    /// Validation loss of that epoch, when the run had a validation split.
    pub val_loss: Option<f64>,
    /// What the run was trained on and with; absent in checkpoints written before it existed.
    #[serde(default)]
    pub provenance: Option<Provenance>,
}

/// The inputs of a training run, recorded in its checkpoints so that a shipped model can be
/// traced back to its data, recipe and code.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Provenance {
    /// The dataset directory as given to training.
    pub dataset: String,
    /// SHA-256 (hex) of the dataset's `manifest.json`, which lists every shard's SHA-256; `None`
    /// when the directory had no manifest.
    pub dataset_manifest_sha256: Option<String>,
    /// SHA-256 (hex) of the dataset's `split.json`, when training used one.
    pub split_sha256: Option<String>,
    /// The source revision the binary was built from, as the caller stated it (`uop train
    /// --source-revision`); `None` when not stated.
    pub source_revision: Option<String>,
    /// The version of the trainer crate that wrote the checkpoint.
    pub trainer_version: String,
    /// The whole training configuration (`TrainConfig` as JSON, seed included).
    pub recipe: serde_json::Value,
    /// How `uop calibrate` chose the inference setting on the validation split; `None` when
    /// the setting is the training default.
    #[serde(default)]
    pub calibration: Option<ThresholdCalibration>,
}

/// Writes `model` to `path` (atomically: a temporary file renamed into place).
pub fn save_model<B: Backend, M: Module<B>>(
    model: &M,
    meta: &CheckpointMeta,
    path: &Path,
) -> Result<(), TrainerError> {
    let json = serde_json::to_string(meta).map_err(|e| TrainerError::checkpoint(path, e))?;
    let tmp = tmp_path(path);
    let mut store = SafetensorsStore::from_file(&tmp).metadata(META_KEY, json);
    model
        .save_into(&mut store)
        .map_err(|e| TrainerError::checkpoint(path, e))?;
    std::fs::rename(&tmp, path).map_err(|e| TrainerError::io(path, e))
}

pub(crate) fn tmp_path(path: &Path) -> PathBuf {
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(".tmp");
    path.with_file_name(name)
}

/// The metadata of a checkpoint, without loading its tensors.
pub fn read_meta(path: &Path) -> Result<CheckpointMeta, TrainerError> {
    let bytes = std::fs::read(path).map_err(|e| TrainerError::io(path, e))?;
    meta_of_bytes(&bytes, path)
}

/// The metadata of checkpoint bytes; `label` names them in errors (a path, or the shipped
/// model's name).
pub fn meta_of_bytes(bytes: &[u8], label: &Path) -> Result<CheckpointMeta, TrainerError> {
    let (_, header) = safetensors::SafeTensors::read_metadata(bytes)
        .map_err(|e| TrainerError::checkpoint(label, format!("not a safetensors file: {e}")))?;
    let json = header
        .metadata()
        .as_ref()
        .and_then(|m| m.get(META_KEY))
        .ok_or_else(|| {
            TrainerError::checkpoint(label, "no UOP-Net metadata (not a uop checkpoint)")
        })?;
    let meta: CheckpointMeta =
        serde_json::from_str(json).map_err(|e| TrainerError::checkpoint(label, e))?;
    let expected = format_of(meta.model.arch);
    if meta.format != expected {
        return Err(TrainerError::checkpoint(
            label,
            format!(
                "format {:?}, expected {expected:?} for a {} checkpoint",
                meta.format,
                meta.model.arch.name()
            ),
        ));
    }
    Ok(meta)
}

/// Loads a checkpoint onto `device`; every tensor of the architecture must be present.
pub fn load_model<B: Backend>(
    path: &Path,
    device: &B::Device,
) -> Result<(UopNet<B>, CheckpointMeta), TrainerError> {
    let bytes = std::fs::read(path).map_err(|e| TrainerError::io(path, e))?;
    load_model_bytes(bytes, path, device)
}

/// Loads checkpoint bytes (a file's, or the model shipped in the binary) onto `device`; `label`
/// names them in errors.
pub fn load_model_bytes<B: Backend>(
    bytes: Vec<u8>,
    label: &Path,
    device: &B::Device,
) -> Result<(UopNet<B>, CheckpointMeta), TrainerError> {
    load_network::<B, UopNet<B>>(bytes, label, device)
}

/// Loads checkpoint bytes of the network `M` onto `device`; a checkpoint of another
/// architecture is refused by name.
pub fn load_network<B: Backend, M: Network<B>>(
    bytes: Vec<u8>,
    label: &Path,
    device: &B::Device,
) -> Result<(M, CheckpointMeta), TrainerError> {
    let meta = meta_of_bytes(&bytes, label)?;
    if meta.model.arch != M::ARCH {
        return Err(TrainerError::checkpoint(
            label,
            format!(
                "it holds a network of architecture {}; this needs {}",
                meta.model.arch.name(),
                M::ARCH.name()
            ),
        ));
    }
    let mut model = M::fresh(&meta.model, device);
    let mut store = SafetensorsStore::from_bytes(Some(bytes));
    let result = model
        .load_from(&mut store)
        .map_err(|e| TrainerError::checkpoint(label, e))?;
    if !result.is_success() || !result.missing.is_empty() {
        return Err(TrainerError::checkpoint(
            label,
            format!("tensors do not match the architecture: {result}"),
        ));
    }
    Ok((model, meta))
}
