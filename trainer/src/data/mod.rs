//! Training data: objects from MCAP shards, partial views (stored, or synthesised from the
//! labelled surface), normalisation, augmentation and background batching.

pub mod augment;
pub mod cloud;
pub mod loader;
pub mod normalise;
pub mod source;
pub mod synth_view;

pub use augment::AugmentConfig;
pub use cloud::{Cloud, ObjectData};
pub use loader::{epoch_batches, Batch, DataConfig, Labels};
