//! UOP-Net trainer: the model, its losses, data loading from MCAP shards with augmentation, the
//! training loop with checkpoints, and inference (mean-shift, RANSAC, plane scoring, the
//! placement rotation).

pub mod checkpoint;
pub mod cloud_io;
pub mod data;
mod error;
pub mod infer;
pub mod loss;
pub mod model;
pub mod run;
pub mod shipped;
pub mod train;

pub use error::TrainerError;

/// The CPU backend: inference, tests and small trainings.
pub type CpuBackend = burn::backend::Flex;
/// The CPU backend with autodiff, for training.
pub type CpuTrainBackend = burn::backend::Autodiff<CpuBackend>;

#[cfg(feature = "cuda")]
/// The CUDA backend (burn's cubecl CUDA runtime with kernel fusion), for training on a GPU.
pub type CudaBackend = burn::backend::Cuda;
#[cfg(feature = "cuda")]
/// The CUDA backend with autodiff.
pub type CudaTrainBackend = burn::backend::Autodiff<CudaBackend>;
