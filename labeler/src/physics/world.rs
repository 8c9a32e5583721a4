//! One rapier world holding a batch of independent trials of the same object.

use super::contact::{SupportContacts, SEARCH_SLACK};
use super::instability::InstabilityTracker;
use crate::hull::HullGraph;
use glam::{DMat3, DQuat, DVec3};
use rapier3d::prelude::*;

/// The object as the physics sees it: its hull in the centre-of-mass frame and its mass.
#[derive(Debug, Clone)]
pub struct RigidModel {
    /// Hull vertices relative to the centre of mass (metres).
    pub hull: Vec<DVec3>,
    /// Hull triangles, indices into `hull` (the contact hook walks their edges); empty makes
    /// the hook scan every vertex.
    pub triangles: Vec<[u32; 3]>,
    /// Mass, kg.
    pub mass: f64,
    /// Inertia tensor about the centre of mass.
    pub inertia: DMat3,
    /// Largest bounding-box side, which sets the length scale of the solver.
    pub size: f64,
}

/// Settings of one simulated trial.
#[derive(Debug, Clone)]
pub struct SimSettings {
    /// Time step, s.
    pub dt: f64,
    /// Gravity, m/s².
    pub gravity: DVec3,
    /// Friction coefficient between the object and the table.
    pub friction: f64,
    /// Solver iterations per step.
    pub solver_iterations: usize,
    /// Steps over which the instability `U` (paper Eq. 1-2) is averaged.
    pub window: usize,
    /// Stop a trial as soon as `U < eps_rest` (drops); otherwise run all `max_steps` (tilts).
    pub stop_at_rest: bool,
    /// The rest threshold on `U`.
    pub eps_rest: f64,
    /// Most steps a trial runs.
    pub max_steps: usize,
    /// Height of the lowest hull point above the table at the start.
    pub gap: f64,
    /// End a trial early once it has turned more than this many degrees or moved more than this
    /// many metres from its start: its verdict can no longer change (tilts).
    pub abort_beyond: Option<(f64, f64)>,
    /// Use the support-polygon contact hook (see `contact`).
    pub full_support_contacts: bool,
    /// With the hook: a second table collider in the table's plane (eight contact slots), and
    /// each body keeps its contacts from step to step (tilt trials: a face resting on the
    /// table; see `contact`).
    pub held_contacts: bool,
}

/// How one trial ended.
#[derive(Debug, Clone, PartialEq)]
pub struct TrialResult {
    /// The orientation the object started in.
    pub start: DQuat,
    /// Whether `U` fell below the rest threshold.
    pub settled: bool,
    /// Steps simulated.
    pub steps: usize,
    /// Rotation from the start to the end orientation.
    pub rotation: DQuat,
    /// Centre-of-mass displacement from the start.
    pub displacement: DVec3,
    /// `U` at the end of the trial (`None` if it ended before one window).
    pub instability: Option<f64>,
}

impl TrialResult {
    /// Angle turned since the start, degrees.
    pub fn rotation_deg(&self) -> f64 {
        let q = self.rotation * self.start.inverse();
        2.0 * q.w.abs().clamp(0.0, 1.0).acos().to_degrees()
    }
}

fn to_rot(q: &Rotation) -> DQuat {
    DQuat::from_xyzw(q.x as f64, q.y as f64, q.z as f64, q.w as f64).normalize()
}

/// Simulates one trial per start orientation, all in one world, each body alone with the table.
pub fn run_trials(model: &RigidModel, starts: &[DQuat], s: &SimSettings) -> Vec<TrialResult> {
    run_trials_observed(model, starts, s, None, &mut |_, _, _, _| {})
}

/// Like [`run_trials`], and calls `observe(trial, step, rotation, offset)` with every trial's
/// pose before the first step (step 0) and after each step it simulates, `offset` being the
/// centre of mass relative to its start. With `rest_hold = Some(n)` a trial ends once
/// `U < s.eps_rest` has held for `n` consecutive steps (whatever `s.stop_at_rest` says), and
/// its result counts as settled.
pub fn run_trials_observed(
    model: &RigidModel,
    starts: &[DQuat],
    s: &SimSettings,
    rest_hold: Option<usize>,
    observe: &mut dyn FnMut(usize, usize, DQuat, DVec3),
) -> Vec<TrialResult> {
    let mut world = PhysicsWorld::new();
    world.gravity = s.gravity.as_vec3();
    let ip = &mut world.integration_parameters;
    ip.dt = s.dt as f32;
    ip.num_solver_iterations = s.solver_iterations;
    // Solver tolerances scale with the object (0.1 mm slop at 0.2 m). The prediction distance
    // exceeds the object so parry always reports the full support feature (see `contact`).
    let unit = (model.size * 0.1) as f32;
    ip.length_unit = unit;
    ip.normalized_prediction_distance = (1.5 * model.size) as f32 / unit;

    let table_groups = InteractionGroups::new(Group::GROUP_1, Group::GROUP_2, Default::default());
    let object_groups = InteractionGroups::new(Group::GROUP_2, Group::GROUP_1, Default::default());
    let table = world.insert_collider(
        ColliderBuilder::new(SharedShape::halfspace(Vector::Z))
            .friction(s.friction as f32)
            .restitution(0.0)
            .collision_groups(table_groups)
            .build(),
        None,
    );
    let hull32: Vec<Vector> = model.hull.iter().map(|v| v.as_vec3()).collect();
    let shape = SharedShape::convex_hull(&hull32);
    let mprops = MassProperties::with_inertia_matrix(
        Vector::ZERO,
        model.mass as f32,
        Mat3::from_cols(
            model.inertia.x_axis.as_vec3(),
            model.inertia.y_axis.as_vec3(),
            model.inertia.z_axis.as_vec3(),
        ),
    );
    let Some(shape) = shape else {
        return starts
            .iter()
            .map(|q| TrialResult {
                start: *q,
                settled: false,
                steps: 0,
                rotation: *q,
                displacement: DVec3::ZERO,
                instability: None,
            })
            .collect();
    };

    // Trials sit on a grid far enough apart that their bounding boxes never meet.
    let pitch = 4.0 * model.size + 3.0 * model.size;
    let cols = (starts.len() as f64).sqrt().ceil().max(1.0) as usize;
    let mut handles = Vec::with_capacity(starts.len());
    let mut origins = Vec::with_capacity(starts.len());
    for (i, q) in starts.iter().enumerate() {
        let lowest = model
            .hull
            .iter()
            .map(|v| (*q * *v).z)
            .fold(f64::INFINITY, f64::min);
        let origin = DVec3::new(
            (i % cols) as f64 * pitch,
            (i / cols) as f64 * pitch,
            s.gap - lowest,
        );
        let rb = RigidBodyBuilder::dynamic()
            .pose(Pose::from_parts(origin.as_vec3(), q.as_quat()))
            .additional_mass_properties(mprops)
            .can_sleep(false)
            .build();
        let h = world.insert_body(rb);
        world.insert_collider(
            ColliderBuilder::new(shape.clone())
                .density(0.0)
                .friction(s.friction as f32)
                .restitution(0.0)
                .collision_groups(object_groups)
                .active_hooks(if s.full_support_contacts {
                    ActiveHooks::MODIFY_SOLVER_CONTACTS
                } else {
                    ActiveHooks::empty()
                })
                .build(),
            Some(h),
        );
        handles.push(h);
        origins.push(origin);
        observe(i, 0, *q, DVec3::ZERO);
    }

    let mut hooks = SupportContacts::new(
        table,
        hull32,
        HullGraph::new(model.hull.len(), &model.triangles),
        (2.5e-4 * model.size) as f32,
        (SEARCH_SLACK * model.size) as f32,
        s.dt as f32,
    );
    if s.full_support_contacts && s.held_contacts {
        let second = world.insert_collider(
            ColliderBuilder::new(SharedShape::halfspace(Vector::Z))
                .friction(s.friction as f32)
                .restitution(0.0)
                .collision_groups(table_groups)
                .build(),
            None,
        );
        hooks = hooks.holding(vec![second]);
    }
    let mut trackers: Vec<InstabilityTracker> = starts
        .iter()
        .map(|_| InstabilityTracker::new(s.window))
        .collect();
    let mut done: Vec<Option<usize>> = vec![None; starts.len()];
    let mut rest_run = vec![0usize; starts.len()];
    let mut active = starts.len();
    for step in 1..=s.max_steps {
        // Past the object's time budget the results are thrown away (`LabelError::Timeout`).
        if active == 0 || (step % 16 == 0 && crate::budget::expired()) {
            break;
        }
        world.step_with_events(&hooks, &());
        for (i, h) in handles.iter().enumerate() {
            if done[i].is_some() {
                continue;
            }
            let Some(rb) = world.bodies.get(*h) else {
                continue;
            };
            let p = rb.position();
            let (rot, pos) = (to_rot(&p.rotation), p.translation.as_dvec3());
            trackers[i].push(rot, pos);
            observe(i, step, rot, pos - origins[i]);
            if let Some((deg, dist)) = s.abort_beyond {
                let turned = 2.0 * (rot * starts[i].inverse()).w.abs().min(1.0).acos();
                if turned.to_degrees() > deg || (pos - origins[i]).length() > dist {
                    done[i] = Some(step);
                    active -= 1;
                    if let Some(rb) = world.bodies.get_mut(*h) {
                        rb.set_enabled(false);
                    }
                    continue;
                }
            }
            if let Some(hold) = rest_hold {
                let resting = trackers[i].maybe_below(s.eps_rest)
                    && trackers[i].value().is_some_and(|u| u < s.eps_rest);
                rest_run[i] = if resting { rest_run[i] + 1 } else { 0 };
                if rest_run[i] >= hold.max(1) {
                    done[i] = Some(step);
                    active -= 1;
                    if let Some(rb) = world.bodies.get_mut(*h) {
                        rb.set_enabled(false);
                    }
                }
            } else if s.stop_at_rest && trackers[i].maybe_below(s.eps_rest) {
                if let Some(u) = trackers[i].value() {
                    if u < s.eps_rest {
                        done[i] = Some(step);
                        active -= 1;
                        if let Some(rb) = world.bodies.get_mut(*h) {
                            rb.set_enabled(false);
                        }
                    }
                }
            }
        }
    }

    handles
        .iter()
        .enumerate()
        .map(|(i, h)| {
            let (rotation, pos) = match world.bodies.get(*h) {
                Some(rb) => (
                    to_rot(&rb.position().rotation),
                    rb.position().translation.as_dvec3(),
                ),
                None => (starts[i], origins[i]),
            };
            let instability = trackers[i].value();
            let settled = match done[i] {
                Some(_) if rest_hold.is_some() => rest_run[i] > 0,
                Some(_) => s.stop_at_rest,
                None => !s.stop_at_rest && instability.is_some_and(|u| u < s.eps_rest),
            };
            TrialResult {
                start: starts[i],
                settled,
                steps: done[i].unwrap_or(s.max_steps),
                rotation,
                displacement: pos - origins[i],
                instability,
            }
        })
        .collect()
}
