//! Labelling parameters: every knob of the pipeline, with defaults and why they are what they are.
//!
//! Parameters travel with a job (the farm sends them to every worker) and are hashed into each
//! annotation, so two annotations are comparable exactly when their parameter hashes match.

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use thiserror::Error;

/// Half-width of the band around the test tilt inside which the label-fidelity audit does not
/// count a disagreement, degrees; the uncovered-face search looks at `tilt_deg` plus this.
/// A constant of the method, not a parameter: `crate::audit` re-exports it.
pub const AUDIT_BAND_DEG: f64 = 2.0;

/// How the drop orientations are chosen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OrientationSampling {
    /// Roll, pitch and yaw each at 0°, 45°, …, 315°: 512 distinct orientations.
    EulerGrid,
    /// `drops` orientations whose "down" directions are spread uniformly over the sphere
    /// (a Fibonacci lattice), each with a seeded random yaw.
    Sphere,
}

/// Every parameter of labelling one mesh; the defaults are the reference's (see the README's
/// parameter table).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Params {
    /// Largest bounding-box side after normalisation, in metres (reference code: 0.2 m).
    /// `None` keeps the source units (they are then taken as metres).
    pub target_size: Option<f64>,
    /// Uniform density in kg/m³ (reference: 500).
    pub density: f64,

    /// How the drop orientations are chosen.
    pub orientation_sampling: OrientationSampling,
    /// Number of drops for `Sphere` sampling (the Euler grid always has 512).
    pub drops: usize,
    /// On a level table a drop only depends on the object's "down" direction, not on the yaw
    /// about gravity; drops that differ only by yaw are simulated once and counted for each.
    pub dedupe_yaw: bool,
    /// Gap between the lowest hull point and the table at release, as a fraction of the object's
    /// largest side (0.01 → 2 mm at 0.2 m): "just above the table", so the drop does not bounce.
    pub release_gap: f64,
    /// Each simulated drop starts turned by this angle (about a fixed oblique object axis): a
    /// perfectly symmetric drop onto an edge would otherwise balance there forever, which no
    /// real drop does.
    pub release_jitter_deg: f64,

    /// Physics time step in seconds. 1/240 s is PyBullet's default, which the reference labels
    /// used, and keeps 1 cm features stable with the custom contact hook.
    pub dt: f64,
    /// Step limit of a drop trial (2400 steps = 10 s of simulated time).
    pub max_steps: usize,
    /// Window `L` of paper Eq. 2, in steps (48 steps = 0.2 s).
    pub window: usize,
    /// Rest threshold ε₁ on the mean pose change per step `U_i` (Frobenius norm of the 4×4 pose
    /// difference; metres for translation). 2e-5 per step at 240 Hz is ≈ 5 mm/s or ≈ 0.8°/s:
    /// far below any motion that changes which face an object ends on, far above solver jitter.
    pub eps_rest: f64,
    /// Coulomb friction coefficient between object and table.
    pub friction: f64,
    /// Solver iterations per step.
    pub solver_iterations: usize,
    /// Replace parry's ≤ 4-vertex face contacts with contacts spread over the whole support
    /// polygon (see `physics::contact`). Off reproduces stock rapier, for comparison only.
    pub full_support_contacts: bool,

    /// DBSCAN radius on the unit sphere, in degrees of arc between down directions.
    pub cluster_eps_deg: f64,
    /// DBSCAN minimum number of drops in a neighbourhood.
    pub cluster_min_drops: usize,
    /// Clusters whose refined normals are closer than this are merged.
    pub merge_angle_deg: f64,
    /// A cluster's normal snaps to the hull facet it rests on when that facet is this close.
    pub refine_max_angle_deg: f64,

    /// Table tilt for verification, in degrees (paper: 10°).
    pub tilt_deg: f64,
    /// Azimuths tried per plane besides the weakest one (evenly spaced from it).
    pub tilt_azimuths: usize,
    /// Duration of a tilt trial in steps (360 = 1.5 s).
    pub tilt_steps: usize,
    /// Stability threshold ε₂ on `U` at the end of a tilt trial.
    pub eps_tilt: f64,
    /// A plane also fails if the object turned more than this during the trial (degrees)...
    pub tilt_max_rotation_deg: f64,
    /// ...or slid further than this fraction of its largest side.
    pub tilt_max_slide: f64,

    /// Surface samples for support labels.
    pub surface_points: usize,
    /// A point supports plane k when its height along the normal is within this fraction of the
    /// object's extent from the table (paper: bottom 5 %).
    pub support_fraction: f64,

    /// Partial (single-view) point clouds rendered per object for the dataset.
    pub views: crate::views::ViewParams,

    /// Seed for every random choice (sphere yaws, surface samples, camera poses).
    pub seed: u64,
}

impl Default for Params {
    fn default() -> Self {
        Self {
            target_size: Some(0.2),
            density: 500.0,
            orientation_sampling: OrientationSampling::EulerGrid,
            drops: 512,
            dedupe_yaw: true,
            release_gap: 0.01,
            release_jitter_deg: 1.0,
            dt: 1.0 / 240.0,
            max_steps: 2400,
            window: 48,
            eps_rest: 2e-5,
            friction: 0.5,
            solver_iterations: 4,
            full_support_contacts: true,
            cluster_eps_deg: 6.0,
            cluster_min_drops: 3,
            merge_angle_deg: 3.0,
            refine_max_angle_deg: 8.0,
            tilt_deg: 10.0,
            tilt_azimuths: 4,
            tilt_steps: 360,
            eps_tilt: 2e-5,
            tilt_max_rotation_deg: 2.0,
            tilt_max_slide: 0.025,
            surface_points: 10_000,
            support_fraction: 0.05,
            views: crate::views::ViewParams::default(),
            seed: 0,
        }
    }
}

/// Why a parameter set was refused.
#[derive(Debug, Error)]
pub enum ParamsError {
    /// A parameter is out of its range.
    #[error("invalid parameter `{name}`: {reason}")]
    Invalid {
        /// The parameter, as the TOML key names it.
        name: &'static str,
        /// Its range, and what was given.
        reason: String,
    },
    /// A `[views]` parameter is out of its range.
    #[error("invalid parameter `views.{}`: {}", .0.field, .0.reason)]
    Views(#[from] crate::views::InvalidViewParam),
    /// The TOML document could not be parsed (or had an unknown key).
    #[error("cannot parse parameters: {0}")]
    Parse(#[from] toml::de::Error),
}

fn check(ok: bool, name: &'static str, reason: impl Into<String>) -> Result<(), ParamsError> {
    if ok {
        Ok(())
    } else {
        Err(ParamsError::Invalid {
            name,
            reason: reason.into(),
        })
    }
}

impl Params {
    /// Parses a TOML document; missing keys take their defaults, unknown keys are an error.
    pub fn from_toml(text: &str) -> Result<Self, ParamsError> {
        let p: Params = toml::from_str(text)?;
        p.validate()?;
        Ok(p)
    }

    /// Checks every parameter's range; labelling refuses a set that fails.
    pub fn validate(&self) -> Result<(), ParamsError> {
        let pos = |x: f64| x.is_finite() && x > 0.0;
        if let Some(s) = self.target_size {
            check(
                pos(s) && s <= 100.0,
                "target_size",
                "must be in (0, 100] metres",
            )?;
        }
        check(pos(self.density), "density", "must be positive")?;
        check(
            (1..=100_000).contains(&self.drops),
            "drops",
            "must be in 1..=100000",
        )?;
        check(
            self.release_gap.is_finite() && (0.0..=1.0).contains(&self.release_gap),
            "release_gap",
            "must be in [0, 1]",
        )?;
        check(
            self.release_jitter_deg.is_finite() && (0.0..=10.0).contains(&self.release_jitter_deg),
            "release_jitter_deg",
            "must be in [0, 10] degrees",
        )?;
        check(
            pos(self.dt) && self.dt <= 0.05,
            "dt",
            "must be in (0, 0.05] s",
        )?;
        check(self.window >= 2, "window", "must be at least 2 steps")?;
        check(
            self.max_steps > self.window && self.max_steps <= 1_000_000,
            "max_steps",
            "must exceed `window` and be at most 1e6",
        )?;
        check(pos(self.eps_rest), "eps_rest", "must be positive")?;
        check(pos(self.eps_tilt), "eps_tilt", "must be positive")?;
        check(
            self.friction.is_finite() && self.friction >= 0.0,
            "friction",
            "must be non-negative",
        )?;
        check(
            (1..=100).contains(&self.solver_iterations),
            "solver_iterations",
            "must be in 1..=100",
        )?;
        let angle = |x: f64| x.is_finite() && x > 0.0 && x < 90.0;
        check(
            angle(self.cluster_eps_deg),
            "cluster_eps_deg",
            "must be in (0, 90)",
        )?;
        check(
            self.cluster_min_drops >= 1,
            "cluster_min_drops",
            "must be ≥ 1",
        )?;
        check(
            angle(self.merge_angle_deg),
            "merge_angle_deg",
            "must be in (0, 90)",
        )?;
        check(
            angle(self.refine_max_angle_deg),
            "refine_max_angle_deg",
            "must be in (0, 90)",
        )?;
        check(
            self.tilt_deg.is_finite() && (0.0..90.0).contains(&self.tilt_deg),
            "tilt_deg",
            "must be in [0, 90)",
        )?;
        check(
            self.tilt_azimuths <= 64,
            "tilt_azimuths",
            "must be at most 64",
        )?;
        check(
            self.tilt_steps > self.window,
            "tilt_steps",
            "must exceed `window`",
        )?;
        check(
            angle(self.tilt_max_rotation_deg),
            "tilt_max_rotation_deg",
            "must be in (0, 90)",
        )?;
        check(
            pos(self.tilt_max_slide),
            "tilt_max_slide",
            "must be positive",
        )?;
        check(
            (1..=10_000_000).contains(&self.surface_points),
            "surface_points",
            "must be in 1..=1e7",
        )?;
        check(
            self.support_fraction > 0.0 && self.support_fraction < 1.0,
            "support_fraction",
            "must be in (0, 1)",
        )?;
        self.views.validate()?;
        Ok(())
    }

    /// SHA-256 of the canonical JSON encoding: identifies the parameter set in annotations.
    pub fn hash_hex(&self) -> String {
        let bytes = serde_json::to_vec(self).unwrap_or_default();
        hex::encode(Sha256::digest(bytes))
    }
}
