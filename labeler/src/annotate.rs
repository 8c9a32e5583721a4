//! The labelling pipeline for one object: mesh in, annotation out.

use crate::cluster::{candidates, Candidate};
use crate::hull::ConvexHull;
use crate::mass::{mass_properties, MassSource};
use crate::mesh::{Mesh, MeshError};
use crate::params::{Params, ParamsError, AUDIT_BAND_DEG};
use crate::physics::orientations::{dedupe_by_down, down_in_object, sample};
use crate::physics::{run_trials, RigidModel, SimSettings, TrialResult};
use crate::rocking::{
    holding_faces, rocking_verdict, trial_start, RockingSettings, RockingVerdict,
};
use crate::support::{sample_surface, support_mask};
use crate::views::{SupportLabels, SupportPlane, ViewScene};
use glam::{DQuat, DVec3};
use serde::Serialize;
use sha2::{Digest, Sha256};
use std::time::{Duration, Instant};
use thiserror::Error;

/// Standard gravity, m/s².
pub const GRAVITY: f64 = 9.81;

/// Gravity in the table's frame when the table is tilted by `tilt_deg` downhill along +x: the
/// same physics as a tilted table under vertical gravity.
pub fn tilted_gravity(tilt_deg: f64) -> DVec3 {
    let th = tilt_deg.to_radians();
    DVec3::new(th.sin(), 0.0, -th.cos()) * GRAVITY
}
/// A tilt trial ends early once the object has turned this many times the rotation allowance:
/// it is tipping over and cannot come back within the allowance.
const TILT_ABORT_FACTOR: f64 = 4.0;
/// Voxel columns across the largest side for union-of-parts mass properties.
const VOXELS: usize = 128;

/// Why an object could not be labelled.
#[derive(Debug, Error)]
pub enum LabelError {
    /// The mesh could not be read or is unusable.
    #[error(transparent)]
    Mesh(#[from] MeshError),
    /// The parameters are invalid.
    #[error(transparent)]
    Params(#[from] ParamsError),
    /// The mesh loaded but its geometry defeats a stage (no volume, a flat hull, ...).
    #[error("{path}: {reason}")]
    Geometry {
        /// The mesh, as named to the labeller.
        path: String,
        /// What went wrong.
        reason: String,
    },
    /// Labelling took longer than the time budget it was given ([`crate::budget`]).
    #[error("{path}: timeout: labelling took longer than its time budget")]
    Timeout {
        /// The mesh, as named to the labeller.
        path: String,
    },
}

/// What the drop trials of one object came to.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct DropStats {
    /// Drops requested (each orientation of the sampling).
    pub total: usize,
    /// Drops that came to rest within the step limit.
    pub settled: usize,
    /// Drops that never settled.
    pub unsettled: usize,
    /// Distinct physical drops actually simulated (yaw-equivalent drops are simulated once).
    pub simulated: usize,
    /// Mean simulated steps per simulated drop.
    pub mean_steps: f64,
}

/// One tilted-table trial of a candidate plane.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct TiltTrial {
    /// Direction the table slopes down, relative to the plane's weakest direction, degrees.
    pub azimuth_deg: f64,
    /// Angle the object turned from its start to the end of the trial, degrees.
    pub rotation_deg: f64,
    /// Distance slid, in metres at the normalised scale.
    pub slide_m: f64,
    /// `U` at the end of the trial; `None` when the trial was cut short because the object had
    /// already turned or slid past the limits.
    pub instability: Option<f64>,
    /// Whether it held: at rest at the end, turned and slid less than the limits.
    pub stable: bool,
}

/// A candidate placement plane: a cluster of resting poses, with its verdicts.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Plane {
    /// Outward unit normal of the face it stands on (object → table), input frame.
    pub normal: [f64; 3],
    /// Drops that came to rest on it.
    pub drops: usize,
    /// The tilt verdict: it held on every tilted trial.
    pub stable: bool,
    /// Single-facet analytic margin `atan(d/h)` from the hull and the centre of mass, degrees:
    /// the tilt at which the gravity line leaves the one facet it stands on.
    pub tilt_margin_deg: f64,
    /// Whether the single-facet margin exceeds the test tilt. On real meshes the simulation
    /// may hold a plane whose own facet margin is smaller, when the object rocks onto a
    /// near-coplanar neighbouring facet within `tilt_max_rotation_deg` and stops there: the
    /// `rocking_*` fields follow that rocking.
    pub analytic_stable: bool,
    /// Rocking-aware analytic margin, degrees: the largest table tilt at which the object, rolled
    /// quasi-statically over its hull from this plane, comes to rest within
    /// `tilt_max_rotation_deg` at every azimuth (bisection; 0 when not even on a level table).
    pub rocking_margin_deg: f64,
    /// The rocking-aware verdict at `tilt_deg`: the analytic counterpart of `stable`.
    pub rocking_stable: bool,
    /// The azimuth (degrees from `weakest_direction`) that turned the rolled object furthest at
    /// `tilt_deg`.
    pub rocking_azimuth_deg: f64,
    /// Total rotation of the rolled object at that azimuth until it came to rest, degrees (past
    /// the allowance when it does not hold); `None` when it rolls away.
    pub rocking_rotation_deg: Option<f64>,
    /// Outward normal (object → table, input frame) of the hull facet the rolled object finally
    /// rests on at that azimuth; `None` when it rolls away.
    pub rocking_rest_normal: Option<[f64; 3]>,
    /// Surface samples in its support region.
    pub support_points: usize,
    /// Whether `normal` was snapped to the hull facet it rests on.
    pub refined: bool,
    /// Weakest tipping direction (unit, input frame, in the plane).
    pub weakest_direction: [f64; 3],
    /// The simulated tilt trials, weakest direction first.
    pub tilt_trials: Vec<TiltTrial>,
}

/// Mass properties as the annotation reports them.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct MassReport {
    /// Mass at the normalised scale, kg.
    pub mass_kg: f64,
    /// Volume in m³ at the normalised scale.
    pub volume_m3: f64,
    /// Inertia about the centre of mass, kg·m², at the normalised scale (row-major 3×3).
    pub inertia: [[f64; 3]; 3],
    /// Connected shells of the mesh.
    pub shells: usize,
    /// Of those, the closed ones.
    pub closed_shells: usize,
    /// Triangles whose winding was flipped to make closed shells consistent and outward.
    pub flipped_triangles: usize,
}

/// The labelled surface cloud (not part of the JSON summary).
///
/// Like the partial views it lives in the *normalised object frame*: the input's axes, origin at
/// the input's bounding-box centre, metres at the normalised size. An input-frame point is
/// `p / scale + bbox_center`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LabelledSurface {
    /// Sampled surface points.
    pub points: Vec<[f32; 3]>,
    /// Unit surface normals at those points.
    pub normals: Vec<[f32; 3]>,
    /// Per point: in the support region of a stable plane.
    pub stable: Vec<bool>,
    /// Per point: index (into `planes`) of the first stable plane whose region holds it, or −1.
    pub instance: Vec<i32>,
    /// Per point: bit k set when plane k's support region holds it.
    pub plane_mask: Vec<u64>,
    /// For each plane (same order as `planes`), the indices of its support points.
    pub support: Vec<Vec<u32>>,
}

/// Everything the labeller found out about one object; its JSON is `uop label --json`.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Annotation {
    /// The mesh as named to the labeller (a path).
    pub mesh: String,
    /// SHA-256 (hex) of the mesh file's bytes.
    pub mesh_sha256: String,
    /// Vertices of the input mesh.
    pub vertices: usize,
    /// Triangles of the input mesh.
    pub triangles: usize,
    /// Objects or parts in the file.
    pub parts: usize,
    /// Factor from input units to metres at the normalised size.
    pub scale: f64,
    /// How the mass properties were computed.
    pub mass_source: MassSource,
    /// Centre of the input's bounding box, input units: the origin of the normalised frame.
    pub bbox_center: [f64; 3],
    /// Sides of the input's bounding box, input units.
    pub bbox_size: [f64; 3],
    /// Centre of mass in input units and frame.
    pub center_of_mass: [f64; 3],
    /// Mass, volume and inertia.
    pub mass: MassReport,
    /// Vertices of the convex hull.
    pub hull_vertices: usize,
    /// Planar facets of the convex hull (coplanar triangles merged).
    pub hull_facets: usize,
    /// What the drop trials came to.
    pub drops: DropStats,
    /// Every candidate plane, most drops first.
    pub planes: Vec<Plane>,
    /// Hull faces the rocking-aware analysis holds on at `tilt_deg` plus the audit band that no
    /// drop came to rest on (no candidate plane's normal or rest facet within
    /// `cluster_eps_deg`): outward normals, input frame.
    pub uncovered_faces: Vec<[f64; 3]>,
    /// Partial views rendered (`params.views.views`).
    pub views_rendered: usize,
    /// Hash of the parameters ([`Params::hash_hex`]).
    pub params_sha256: String,
    /// The effective parameters.
    pub params: Params,
    /// The labelled surface cloud (not in the JSON).
    #[serde(skip)]
    pub surface: LabelledSurface,
    /// The rendered partial views (not in the JSON).
    #[serde(skip)]
    pub views: Vec<crate::views::PartialView>,
}

/// Wall time per stage, for benchmarks. Never part of an annotation: it would break determinism.
#[derive(Debug, Clone, Default)]
pub struct StageTimes {
    /// Normalisation, hull and mass properties (loading where the caller times it here).
    pub prepare: Duration,
    /// The drop trials.
    pub drops: Duration,
    /// Clustering the resting poses into candidate planes.
    pub cluster: Duration,
    /// The simulated tilt trials.
    pub tilt: Duration,
    /// The rocking-aware analytic verdicts and the uncovered faces.
    pub analytic: Duration,
    /// Surface sampling and support labels.
    pub support: Duration,
    /// Rendering the partial views.
    pub views: Duration,
}

/// Labels mesh bytes; `name` is the path reported in the annotation and in errors.
pub fn label_bytes(name: &str, bytes: &[u8], params: &Params) -> Result<Annotation, LabelError> {
    let mesh = crate::mesh::load_mesh_bytes(name, bytes)?;
    // The budget covers every stage: a mesh that took it all to parse is not labelled on.
    out_of_time(name)?;
    let sha = hex::encode(Sha256::digest(bytes));
    label_mesh(name, &sha, &mesh, params, &mut StageTimes::default())
}

/// Labels a file.
pub fn label_file(path: &std::path::Path, params: &Params) -> Result<Annotation, LabelError> {
    let name = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|source| MeshError::Io {
        path: name.clone(),
        source,
    })?;
    label_bytes(&name, &bytes, params)
}

fn arr(v: DVec3) -> [f64; 3] {
    // Round-trip-stable and free of negative zeros, so JSON bytes are canonical.
    v.to_array().map(|x| if x == 0.0 { 0.0 } else { x })
}

/// An object ready for physics: the mesh in the normalised object frame, its hull, mass
/// properties and the rigid model simulated by every trial.
#[derive(Debug, Clone)]
pub struct PreparedObject {
    /// The input's axes, origin at its bounding-box centre, metres at the normalised size: the
    /// frame of the surface clouds and partial views.
    pub normalised: Mesh,
    /// Hull of `normalised`, same frame.
    pub hull: ConvexHull,
    /// Mass properties in the normalised frame.
    pub props: crate::mass::MassProps,
    /// Hull relative to the centre of mass, mass and inertia.
    pub model: RigidModel,
    /// Bounding-box centre of the input, input units.
    pub centre: DVec3,
    /// Factor from input units to the normalised frame.
    pub scale: f64,
    /// Largest bounding-box side after normalisation.
    pub size: f64,
}

/// Normalises a mesh and computes what its trials need, exactly as [`label_mesh`] does.
pub fn prepare_object(
    name: &str,
    mesh: &Mesh,
    params: &Params,
) -> Result<PreparedObject, LabelError> {
    let geometry = |reason: String| LabelError::Geometry {
        path: name.to_string(),
        reason,
    };
    // Normalise: keep orientation, centre the bounding box, scale the largest side.
    let (lo, hi) = mesh
        .bounds()
        .ok_or_else(|| geometry("mesh has no vertices".into()))?;
    let centre = (DVec3::from_array(lo) + DVec3::from_array(hi)) * 0.5;
    let extent = mesh.max_extent();
    let scale = match params.target_size {
        Some(s) => s / extent,
        None => 1.0,
    };
    let mut norm = mesh.clone();
    for v in &mut norm.vertices {
        *v = ((DVec3::from_array(*v) - centre) * scale).to_array();
    }
    let size = extent * scale;

    let pts: Vec<DVec3> = norm
        .vertices
        .iter()
        .map(|v| DVec3::from_array(*v))
        .collect();
    let hull = ConvexHull::new(&pts).map_err(|e| geometry(e.to_string()))?;
    out_of_time(name)?;
    let props = mass_properties(
        &norm,
        params.density,
        (&hull.vertices, &hull.triangles),
        VOXELS,
    )
    .ok_or_else(|| geometry("mesh encloses no volume".into()))?;
    out_of_time(name)?;
    let com = props.com;
    let model = RigidModel {
        hull: hull.vertices.iter().map(|v| *v - com).collect(),
        triangles: hull.triangles.clone(),
        mass: props.mass,
        inertia: props.inertia,
        size,
    };
    Ok(PreparedObject {
        normalised: norm,
        hull,
        props,
        model,
        centre,
        scale,
        size,
    })
}

/// [`LabelError::Timeout`] once this thread's labelling deadline ([`crate::budget`]) has passed:
/// the physics loops stop stepping then, so what they returned must not be used. Checked after
/// every stage, parsing, hull and mass properties included.
fn out_of_time(name: &str) -> Result<(), LabelError> {
    if crate::budget::expired() {
        Err(LabelError::Timeout {
            path: name.to_string(),
        })
    } else {
        Ok(())
    }
}

/// Labels an already loaded and validated mesh.
pub fn label_mesh(
    name: &str,
    sha256: &str,
    mesh: &Mesh,
    params: &Params,
    times: &mut StageTimes,
) -> Result<Annotation, LabelError> {
    params.validate()?;
    let t0 = Instant::now();
    let geometry = |reason: String| LabelError::Geometry {
        path: name.to_string(),
        reason,
    };
    let PreparedObject {
        normalised: norm,
        hull,
        props,
        model,
        centre,
        scale,
        size,
    } = prepare_object(name, mesh, params)?;
    let (lo, hi) = mesh
        .bounds()
        .ok_or_else(|| geometry("mesh has no vertices".into()))?;
    let com = props.com;
    times.prepare += t0.elapsed();

    // Drops.
    let t1 = Instant::now();
    let orients = sample(params);
    let groups: Vec<(DQuat, Vec<usize>)> = if params.dedupe_yaw {
        dedupe_by_down(&orients)
    } else {
        orients
            .iter()
            .enumerate()
            .map(|(i, q)| (*q, vec![i]))
            .collect()
    };
    let jitter = DQuat::from_axis_angle(
        DVec3::new(1.0, 2.0, 3.0).normalize(),
        params.release_jitter_deg.to_radians(),
    );
    let starts: Vec<DQuat> = groups.iter().map(|g| g.0 * jitter).collect();
    let drop_settings = SimSettings {
        dt: params.dt,
        gravity: DVec3::new(0.0, 0.0, -GRAVITY),
        friction: params.friction,
        solver_iterations: params.solver_iterations,
        window: params.window,
        stop_at_rest: true,
        eps_rest: params.eps_rest,
        max_steps: params.max_steps,
        gap: params.release_gap * size,
        abort_beyond: None,
        full_support_contacts: params.full_support_contacts,
        held_contacts: false,
    };
    let results = run_trials(&model, &starts, &drop_settings);
    out_of_time(name)?;
    let mut downs = Vec::new();
    let mut settled = 0;
    for (g, r) in groups.iter().zip(&results) {
        if r.settled {
            settled += g.1.len();
            let d = down_in_object(r.rotation);
            downs.extend(std::iter::repeat_n(d, g.1.len()));
        }
    }
    let total = orients.len();
    let mean_steps =
        results.iter().map(|r| r.steps as f64).sum::<f64>() / results.len().max(1) as f64;
    times.drops += t1.elapsed();

    // Clustering; the hull is in the normalised frame, whose axes are the input's.
    let t2 = Instant::now();
    let cands = candidates(
        &downs,
        &hull,
        params.cluster_eps_deg,
        params.cluster_min_drops,
        params.refine_max_angle_deg,
        params.merge_angle_deg,
    );
    times.cluster += t2.elapsed();

    let t3 = Instant::now();
    let com_hull = ConvexHull {
        vertices: model.hull.clone(),
        triangles: hull.triangles.clone(),
        facets: Vec::new(),
    };
    let verdicts = tilt_verify(&model, &com_hull, &cands, params, size);
    times.tilt += t3.elapsed();
    out_of_time(name)?;

    // The analytic cross-check: from the hull and the centre of mass alone.
    let t_analytic = Instant::now();
    let rocking_settings = RockingSettings {
        tilt_deg: params.tilt_deg,
        max_rotation_deg: params.tilt_max_rotation_deg,
        trial_azimuths: params.tilt_azimuths + 1,
    };
    let rocking: Vec<RockingVerdict> = cands
        .iter()
        .zip(&verdicts)
        .map(|(c, v)| rocking_verdict(&com_hull.vertices, c.normal, v.weakest, &rocking_settings))
        .collect();
    let uncovered = uncovered_faces(&com_hull, &hull, &cands, &rocking, params);
    times.analytic += t_analytic.elapsed();

    // Support labels on the surface, in the normalised frame.
    let t4 = Instant::now();
    let sample = sample_surface(&norm, params.surface_points, params.seed);
    let labels = SupportLabels {
        planes: cands
            .iter()
            .zip(&verdicts)
            .map(|(c, v)| {
                SupportPlane::from_extent(
                    c.normal,
                    hull.min_along(c.normal),
                    hull.support(c.normal),
                    params.support_fraction,
                    v.stable,
                )
            })
            .collect(),
    };
    let mut surface = LabelledSurface {
        points: sample
            .points
            .iter()
            .map(|p| p.as_vec3().to_array())
            .collect(),
        normals: sample
            .normals
            .iter()
            .map(|n| n.as_vec3().to_array())
            .collect(),
        stable: Vec::with_capacity(sample.points.len()),
        instance: Vec::with_capacity(sample.points.len()),
        plane_mask: sample.points.iter().map(|p| labels.mask(*p)).collect(),
        support: Vec::with_capacity(cands.len()),
    };
    for p in &sample.points {
        let (st, inst) = labels.label(*p);
        surface.stable.push(st);
        surface.instance.push(inst);
    }
    let mut planes = Vec::with_capacity(cands.len());
    for ((c, v), rock) in cands.iter().zip(verdicts).zip(rocking) {
        let mask = support_mask(
            &sample.points,
            c.normal,
            hull.min_along(c.normal),
            hull.support(c.normal),
            params.support_fraction,
        );
        planes.push(Plane {
            normal: arr(c.normal),
            drops: c.drops,
            stable: v.stable,
            tilt_margin_deg: v.margin_deg,
            analytic_stable: v.margin_deg > params.tilt_deg,
            rocking_margin_deg: rock.margin_deg,
            rocking_stable: rock.stable,
            rocking_azimuth_deg: rock.azimuth_deg,
            rocking_rotation_deg: rock.rotation_deg,
            rocking_rest_normal: rock.rest_normal.map(arr),
            support_points: mask.len(),
            refined: c.refined,
            weakest_direction: arr(v.weakest),
            tilt_trials: v.trials,
        });
        surface.support.push(mask);
    }
    times.support += t4.elapsed();

    let t5 = Instant::now();
    let views = if params.views.views > 0 {
        ViewScene::new(&norm, labels)
            .map_err(|e| geometry(e.to_string()))?
            .render_views(&params.views, params.seed)
    } else {
        Vec::new()
    };
    times.views += t5.elapsed();
    out_of_time(name)?;

    let c = props.inertia;
    Ok(Annotation {
        mesh: name.to_string(),
        mesh_sha256: sha256.to_string(),
        vertices: mesh.vertices.len(),
        triangles: mesh.triangles.len(),
        parts: mesh.parts.len(),
        scale,
        mass_source: props.source,
        bbox_center: arr(centre),
        bbox_size: arr(DVec3::from_array(hi) - DVec3::from_array(lo)),
        center_of_mass: arr(com / scale + centre),
        mass: MassReport {
            mass_kg: props.mass,
            volume_m3: props.volume,
            inertia: [
                [c.x_axis.x, c.y_axis.x, c.z_axis.x],
                [c.x_axis.y, c.y_axis.y, c.z_axis.y],
                [c.x_axis.z, c.y_axis.z, c.z_axis.z],
            ],
            shells: props.shells,
            closed_shells: props.closed_shells,
            flipped_triangles: props.flipped_triangles,
        },
        hull_vertices: hull.vertices.len(),
        hull_facets: hull.facets.len(),
        drops: DropStats {
            total,
            settled,
            unsettled: total - settled,
            simulated: starts.len(),
            mean_steps,
        },
        planes,
        uncovered_faces: uncovered.into_iter().map(arr).collect(),
        views_rendered: views.len(),
        params_sha256: params.hash_hex(),
        params: params.clone(),
        surface,
        views,
    })
}

/// The hull faces that hold at `tilt_deg + AUDIT_BAND_DEG` by the rocking analysis and that no
/// candidate found.
fn uncovered_faces(
    com_hull: &ConvexHull,
    hull: &ConvexHull,
    cands: &[Candidate],
    rocking: &[RockingVerdict],
    params: &Params,
) -> Vec<DVec3> {
    let settings = RockingSettings {
        tilt_deg: params.tilt_deg + AUDIT_BAND_DEG,
        max_rotation_deg: params.tilt_max_rotation_deg,
        trial_azimuths: params.tilt_azimuths + 1,
    };
    let found = params.cluster_eps_deg.to_radians().cos();
    holding_faces(com_hull, &hull.facets, &settings, params.merge_angle_deg)
        .into_iter()
        .filter(|f| {
            !cands.iter().zip(rocking).any(|(c, v)| {
                c.normal.dot(*f) > found || v.rest_normal.is_some_and(|r| r.dot(*f) > found)
            })
        })
        .collect()
}

struct Verdict {
    stable: bool,
    margin_deg: f64,
    weakest: DVec3,
    trials: Vec<TiltTrial>,
}

/// Rests the object on each candidate on a table tilted by `tilt_deg`, downhill first towards
/// the plane's weakest direction, then at evenly spaced azimuths from it.
fn tilt_verify(
    model: &RigidModel,
    hull: &ConvexHull,
    cands: &[Candidate],
    params: &Params,
    size: f64,
) -> Vec<Verdict> {
    let k = params.tilt_azimuths + 1;
    let mut starts = Vec::with_capacity(cands.len() * k);
    let mut azimuths = Vec::with_capacity(cands.len() * k);
    let mut margins = Vec::with_capacity(cands.len());
    for c in cands {
        let (margin, weakest) = hull.tilt_margin(c.normal, DVec3::ZERO);
        margins.push((margin, weakest));
        // Plane normal onto −z, then yaw so the weakest direction points downhill (+x).
        for j in 0..k {
            let az = std::f64::consts::TAU * j as f64 / k as f64;
            starts.push(trial_start(c.normal, weakest, az));
            azimuths.push(az.to_degrees());
        }
    }
    let settings = SimSettings {
        dt: params.dt,
        gravity: tilted_gravity(params.tilt_deg),
        friction: params.friction,
        solver_iterations: params.solver_iterations,
        window: params.window,
        stop_at_rest: false,
        eps_rest: params.eps_tilt,
        max_steps: params.tilt_steps,
        gap: 0.0,
        // The allowance is judged on the pose at the end, not on the first sample past it: an
        // object that rocks onto a neighbouring facet overshoots its resting turn for a moment
        // (random_urdfs/005: 2.09° in flight, 1.2° at rest by the rocking analysis). Only a
        // turn far past the allowance, which no rock comes back from, ends a trial early.
        abort_beyond: Some((
            params.tilt_max_rotation_deg * TILT_ABORT_FACTOR,
            params.tilt_max_slide * size,
        )),
        full_support_contacts: params.full_support_contacts,
        held_contacts: true,
    };
    let results: Vec<TrialResult> = if starts.is_empty() {
        Vec::new()
    } else {
        run_trials(model, &starts, &settings)
    };
    cands
        .iter()
        .enumerate()
        .map(|(ci, _)| {
            let trials: Vec<TiltTrial> = (0..k)
                .map(|j| {
                    let r = &results[ci * k + j];
                    let rot = r.rotation_deg();
                    let slide = r.displacement.length();
                    // An aborted trial has no final `U`: it already moved too far.
                    let u = if r.steps < params.tilt_steps {
                        None
                    } else {
                        r.instability
                    };
                    TiltTrial {
                        azimuth_deg: azimuths[ci * k + j],
                        rotation_deg: rot,
                        slide_m: slide,
                        instability: u,
                        stable: u.is_some_and(|u| u < params.eps_tilt)
                            && rot < params.tilt_max_rotation_deg
                            && slide < params.tilt_max_slide * size,
                    }
                })
                .collect();
            Verdict {
                stable: trials.iter().all(|t| t.stable),
                margin_deg: margins[ci].0,
                weakest: margins[ci].1,
                trials,
            }
        })
        .collect()
}
