//! The UOP-Net shipped in the binary: `uop predict` and `uop eval --methods …,uop` use it when
//! no `--model` is given, so an installed `uop` needs no other file. How it was trained and what
//! it scores is in `trainer/model/README.md`; `checkpoint.json` there is its metadata. The
//! Upright-Net of the paper's Table III is shipped beside it.

use std::path::Path;

use sha2::{Digest, Sha256};

use crate::checkpoint::{meta_of_bytes, CheckpointMeta};
use crate::infer::completion::Completer;
use crate::infer::upright::UprightPredictor;
use crate::infer::Predictor;
use crate::TrainerError;

/// The checkpoint's bytes, as `uop train` wrote them (`trainer/model/uop-net.safetensors`).
pub const MODEL: &[u8] = include_bytes!("../model/uop-net.safetensors");

/// How errors and the evaluation's protocol name the shipped model.
pub const NAME: &str = "the shipped UOP-Net (trainer/model/uop-net.safetensors)";

/// The shipped model, ready to predict on the CPU.
pub fn predictor() -> Result<Predictor, TrainerError> {
    Predictor::from_bytes(MODEL.to_vec(), Path::new(NAME))
}

/// The shipped checkpoint's metadata: architecture, points, inference parameters, provenance.
pub fn meta() -> Result<CheckpointMeta, TrainerError> {
    meta_of_bytes(MODEL, Path::new(NAME))
}

/// SHA-256 (hex) of the shipped checkpoint, which names it in evaluation protocols.
pub fn sha256() -> String {
    hex::encode(Sha256::digest(MODEL))
}

/// The Upright-Net shipped in the binary, for `uop eval --methods …,upright` without
/// `--upright-model` (`trainer/model/upright-net.safetensors`; how it was trained is in
/// `trainer/model/README.md`).
pub const UPRIGHT_MODEL: &[u8] = include_bytes!("../model/upright-net.safetensors");

/// How errors and the evaluation's protocol name the shipped Upright-Net.
pub const UPRIGHT_NAME: &str = "the shipped Upright-Net (trainer/model/upright-net.safetensors)";

/// The shipped Upright-Net, ready to place on the CPU.
pub fn upright_predictor() -> Result<UprightPredictor, TrainerError> {
    UprightPredictor::from_bytes(UPRIGHT_MODEL.to_vec(), Path::new(UPRIGHT_NAME))
}

/// SHA-256 (hex) of the shipped Upright-Net checkpoint.
pub fn upright_sha256() -> String {
    hex::encode(Sha256::digest(UPRIGHT_MODEL))
}

/// The completion network shipped in the binary, for `uop eval --methods …,chsa-completion`
/// without `--completion-model` (`trainer/model/completion.safetensors`).
pub const COMPLETION_MODEL: &[u8] = include_bytes!("../model/completion.safetensors");

/// How errors and the evaluation's protocol name the shipped completion network.
pub const COMPLETION_NAME: &str =
    "the shipped completion network (trainer/model/completion.safetensors)";

/// The shipped completion network, ready on the CPU.
pub fn completer() -> Result<Completer, TrainerError> {
    Completer::from_bytes(COMPLETION_MODEL.to_vec(), Path::new(COMPLETION_NAME))
}

/// SHA-256 (hex) of the shipped completion checkpoint.
pub fn completion_sha256() -> String {
    hex::encode(Sha256::digest(COMPLETION_MODEL))
}
