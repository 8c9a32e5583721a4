//! uop-eval: how well a placement method puts unseen objects down.
//!
//! A method sees only a point cloud (a partial view or the whole surface) and answers with the
//! outward normal of the face to put down ([`PlacementMethod`]). The real mesh, turned so that
//! face points down, is set on the labeler's physics table and simulated; its accumulated
//! rotation and translation are the object stability (OS), and a placement succeeds when it
//! turned less than 10° in all (success rate, SR). The baselines of the UOP paper live here
//! (CHSA, BBF, RPF); UOP-Net comes in through the same trait from the command line.

#![warn(missing_docs)]

pub mod aggregate;
pub mod category;
pub mod data;
mod error;
pub mod methods;
pub mod plots;
pub mod protocol;
pub mod report;
pub mod run;
pub mod source;
pub mod stability;
pub mod trial;

pub use error::EvalError;
pub use methods::{bbf::Bbf, chsa::Chsa, rpf::Rpf, MethodError, Placement, PlacementMethod};
pub use protocol::Protocol;
pub use run::{evaluate, EvalConfig, EvalRun, TrialRecord, ViewKind, ViewSet};
pub use stability::Accumulator;
pub use trial::{run_placement, run_placements, InvalidSetting, PlacementSettings, TrialOutcome};
