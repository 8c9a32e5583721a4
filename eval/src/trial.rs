//! A placement trial: the real mesh, turned so the chosen face points down, set on the
//! labeler's physics table and left alone, in a physics world of its own.

use crate::stability::Accumulator;
use glam::{DQuat, DVec3};
use serde::Serialize;
use uop_labeler::annotate::tilted_gravity;
use uop_labeler::physics::{run_trials_observed, RigidModel, SimSettings};
use uop_labeler::Params;

/// A placement succeeds when the object turned less than this in all (paper).
pub const SUCCESS_DEG: f64 = 10.0;

/// The labeler's physics of a placement, as the labelling parameters of its object set it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Physics {
    /// Physics time step, seconds.
    pub dt: f64,
    /// Friction coefficient of table and object.
    pub friction: f64,
    /// Rapier's solver iterations per step.
    pub solver_iterations: usize,
    /// Whether the labeler's support-polygon contact hook holds the object up.
    pub full_support_contacts: bool,
    /// Window `L` of the rest measure `U` (paper Eq. 1–2), steps.
    pub window: usize,
    /// Threshold ε₁ of the rest measure `U`.
    pub eps_rest: f64,
}

impl Physics {
    /// The physics of the labelling parameters `p`.
    pub fn from_params(p: &Params) -> Self {
        Physics {
            dt: p.dt,
            friction: p.friction,
            solver_iterations: p.solver_iterations,
            full_support_contacts: p.full_support_contacts,
            window: p.window,
            eps_rest: p.eps_rest,
        }
    }
}

/// Everything that fixes a placement besides the object and its normal.
#[derive(Debug, Clone, PartialEq)]
pub struct PlacementSettings {
    /// Simulated time, seconds (the paper speaks of a minute; the reference code runs 5 s).
    pub duration_s: f64,
    /// Table tilt, degrees (the table slopes down along +x of the world).
    pub tilt_deg: f64,
    /// Time step, friction, solver and rest measure of the labelling parameters.
    pub physics: Physics,
    /// A trial ends once it has been at rest for this long (`None`: always run `duration_s`).
    pub rest_hold_s: Option<f64>,
    /// Gap under the lowest hull point at the start, as a fraction of the object's size.
    pub clearance: f64,
    /// Time between samples of the stability curve, seconds.
    pub curve_dt: f64,
}

/// A setting of an evaluation run that it cannot run with.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InvalidSetting {
    /// The placement duration, in seconds.
    #[error("duration {0} s must be positive and at most an hour")]
    Duration(f64),
    /// The table's tilt, in degrees.
    #[error("tilt {0}° must be within [0, 90)")]
    Tilt(f64),
    /// The stability curve's sampling interval is shorter than a time step.
    #[error("the curve interval must be at least one time step")]
    CurveInterval,
    /// No placement method was given.
    #[error("no placement methods given")]
    NoMethods,
    /// Two methods share a name, so their results could not be told apart.
    #[error("method names must be distinct: {0:?}")]
    DuplicateMethods(Vec<String>),
}

impl PlacementSettings {
    /// The labeler's physics (time step, friction, solver, contact hook, rest measure) of the
    /// parameters the dataset was labelled with.
    pub fn from_params(p: &Params, duration_s: f64, tilt_deg: f64) -> Self {
        PlacementSettings {
            duration_s,
            tilt_deg,
            physics: Physics::from_params(p),
            rest_hold_s: Some(1.0),
            clearance: 1e-4,
            curve_dt: 0.1,
        }
    }

    /// Refuses a duration, tilt or curve interval the simulation cannot run with.
    pub fn validate(&self) -> Result<(), InvalidSetting> {
        if !(self.duration_s.is_finite() && self.duration_s > 0.0 && self.duration_s <= 3600.0) {
            return Err(InvalidSetting::Duration(self.duration_s));
        }
        if !(self.tilt_deg.is_finite() && (0.0..90.0).contains(&self.tilt_deg)) {
            return Err(InvalidSetting::Tilt(self.tilt_deg));
        }
        if !(self.physics.dt > 0.0 && self.curve_dt >= self.physics.dt) {
            return Err(InvalidSetting::CurveInterval);
        }
        Ok(())
    }

    /// Physics steps of the whole duration.
    pub fn steps(&self) -> usize {
        (self.duration_s / self.physics.dt).round().max(1.0) as usize
    }

    fn sample_every(&self) -> usize {
        (self.curve_dt / self.physics.dt).round().max(1.0) as usize
    }

    /// Samples of the stability curve, at 0, `curve_dt`, …, `duration_s`.
    pub fn curve_len(&self) -> usize {
        self.steps() / self.sample_every() + 1
    }
}

/// What happened to one placement.
#[derive(Debug, Clone, PartialEq)]
pub struct TrialOutcome {
    /// Accumulated rotation, degrees.
    pub rotation_deg: f64,
    /// Accumulated translation of the centre of mass, centimetres at the normalised scale.
    pub translation_cm: f64,
    /// Whether the rotation stayed under [`SUCCESS_DEG`].
    pub success: bool,
    /// Steps simulated (fewer than the duration's when it stopped at rest).
    pub steps: usize,
    /// Whether it ended at rest.
    pub settled: bool,
    /// Accumulated rotation (degrees) every `curve_dt` over the whole duration.
    pub curve: Vec<f32>,
}

/// The orientation that turns the outward normal `n` onto gravity's direction (0, 0, −1).
pub fn rotation_onto_table(n: DVec3) -> DQuat {
    DQuat::from_rotation_arc(n.normalize(), -DVec3::Z)
}

/// The labeler's simulation settings of a placement (one body, the table, tilted gravity).
fn sim_settings(model: &RigidModel, s: &PlacementSettings) -> SimSettings {
    SimSettings {
        dt: s.physics.dt,
        gravity: tilted_gravity(s.tilt_deg),
        friction: s.physics.friction,
        solver_iterations: s.physics.solver_iterations,
        window: s.physics.window,
        stop_at_rest: false,
        eps_rest: s.physics.eps_rest,
        max_steps: s.steps(),
        gap: s.clearance * model.size,
        abort_beyond: None,
        full_support_contacts: s.physics.full_support_contacts,
        // A placement is judged on the rotation it accumulates, never on coming to rest, so the
        // rest chatter that held contacts end in the tilt trials does not bear on it; it keeps
        // the contacts the published tables were measured with.
        held_contacts: false,
    }
}

/// Places the object once, on the face with outward normal `normal` (object frame), and
/// simulates it in a physics world of its own.
///
/// The outcome is a function of `model`, `normal` and `s` alone: no other body shares the
/// world, and the body always starts at the same place (over the world's origin), so the
/// solver's order and its floating-point rounding cannot depend on what else is evaluated, in
/// which order, or on how many threads.
pub fn run_placement(model: &RigidModel, normal: DVec3, s: &PlacementSettings) -> TrialOutcome {
    let start = rotation_onto_table(normal);
    let settings = sim_settings(model, s);
    // Stopping once at rest leaves the figures as they would be after the full duration: a body
    // at rest on a fixed table under constant gravity is a fixed point of the simulation (no
    // other body, no input, rapier's solver is deterministic), so every later step adds only
    // solver jitter far below eps_rest (≈ 0.8°/s at the default), and after a held second of
    // rest there is no motion left to restart. `early_stop_changes_nothing` checks this.
    let hold = s
        .rest_hold_s
        .map(|h| (h / s.physics.dt).round().max(1.0) as usize);
    let mut acc = Accumulator::new(s.sample_every());
    // One start: the labeler's batch of trials reduces to a world with one body in it.
    let results = run_trials_observed(model, &[start], &settings, hold, &mut |_, _, q, p| {
        acc.push(q, p)
    });
    let (steps, settled) = results.first().map_or((0, false), |r| (r.steps, r.settled));
    TrialOutcome {
        rotation_deg: acc.rotation_deg(),
        translation_cm: acc.translation_cm(),
        success: acc.rotation_deg() < SUCCESS_DEG,
        steps,
        settled,
        curve: acc.curve(s.curve_len()),
    }
}

/// [`run_placement`] once per normal, each placement in its own world: the outcome of a normal
/// is the same whichever other normals are given with it.
pub fn run_placements(
    model: &RigidModel,
    normals: &[DVec3],
    s: &PlacementSettings,
) -> Vec<TrialOutcome> {
    normals
        .iter()
        .map(|n| run_placement(model, *n, s))
        .collect()
}
