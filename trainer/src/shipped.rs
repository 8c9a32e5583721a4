//! The UOP-Net shipped in the binary: `uop predict` and `uop eval --methods …,uop` use it when
//! no `--model` is given, so an installed `uop` needs no other file. How it was trained and what
//! it scores is in `trainer/model/README.md`; `checkpoint.json` there is its metadata.

use std::path::Path;

use sha2::{Digest, Sha256};

use crate::checkpoint::{meta_of_bytes, CheckpointMeta};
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
