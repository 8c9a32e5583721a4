//! Rigid-body trials in rapier: drops onto a level table and rests on a tilted one.
//!
//! The table is the plane z = 0. A tilted table is simulated by tilting gravity instead (the two
//! are the same physics), which lets every trial of an object share one world: each trial is a
//! body that collides only with the table.

pub mod contact;
pub mod instability;
pub mod orientations;
mod world;

pub use instability::{pose_delta, InstabilityTracker};
pub use world::{run_trials, run_trials_observed, RigidModel, SimSettings, TrialResult};
