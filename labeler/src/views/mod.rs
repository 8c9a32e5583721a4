//! Single-view (partial) point clouds from a virtual depth camera, as a robot's RGB-D camera
//! would see the object, with the support-plane labels of every point carried over.
//!
//! A view is rendered by casting one ray per pixel of a pinhole camera against the mesh (parry's
//! `TriMesh` BVH); the first hit is the visible surface, so self-occlusion needs no extra work.
//! Optional axial depth noise moves each point along its ray; the cloud is then voxel-downsampled
//! and resampled to a fixed number of points, and every point is labelled from the *noiseless*
//! surface point of its pixel, so noise changes where a point is but never what it is.
//!
//! # Frames and conventions
//!
//! Everything is in the object frame of the normalised mesh (metres at the normalised scale,
//! input axes, origin at the bounding-box centre). A camera pose is the camera-to-object
//! rotation and the camera centre in that frame. The camera frame follows OpenCV: x to the
//! right of the image, y down the image, z forward along the optical axis; pixel `(u, v)` has
//! its centre at `u` columns and `v` rows from the top-left pixel's centre, so it looks along
//! `((u − cx)/fx, (v − cy)/fy, 1)` in the camera frame.
//!
//! # Determinism
//!
//! Pixels are visited in raster order, noise is drawn from the caller's ChaCha8 stream in that
//! order, voxels are ordered by their integer key (never by hash-map iteration), and all
//! selection uses the same stream: the same mesh, parameters and seed give the same bytes.

mod orient;
mod scene;
mod voxel;

pub use scene::ViewScene;

use glam::{DMat3, DQuat, DVec3};
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Pinhole intrinsics (no distortion: the virtual camera has none).
///
/// The default is an Azure-Kinect-like field of view at a quarter of the linear resolution:
/// the Kinect's 4:3 colour mode is 2048×1536 at fx ≈ fy ≈ 973 px (≈ 93° × 77°), and 512×384 at
/// fx = fy = 973/4 = 243.25 px keeps exactly that field of view. The lower resolution costs
/// nothing after 5 mm voxel downsampling: at the 0.5–1.0 m working distance one pixel covers
/// z/fx = 2.1–4.1 mm of a fronto-parallel surface, still finer than a 5 mm voxel, so every
/// voxel the object fills still receives a sample and the downsampled cloud has the same
/// density, while full resolution would cast 16× the rays to fill the same voxels.
/// `cx`, `cy` put the principal point at the image centre in the pixel-centre convention
/// (`(512 − 1)/2`, `(384 − 1)/2`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Intrinsics {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Focal length along x, pixels.
    pub fx: f64,
    /// Focal length along y, pixels.
    pub fy: f64,
    /// Principal point x, pixels.
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
}

impl Default for Intrinsics {
    fn default() -> Self {
        Self {
            width: 512,
            height: 384,
            fx: 243.25,
            fy: 243.25,
            cx: 255.5,
            cy: 191.5,
        }
    }
}

impl Intrinsics {
    /// Horizontal and vertical field of view in degrees (edge to edge of the image).
    pub fn fov_deg(&self) -> (f64, f64) {
        let half = |n: u32, f: f64, c: f64| {
            let left = (c + 0.5).atan2(f);
            let right = (f64::from(n) - 0.5 - c).atan2(f);
            (left + right).to_degrees()
        };
        (
            half(self.width, self.fx, self.cx),
            half(self.height, self.fy, self.cy),
        )
    }
}

/// Axial depth noise: a point at depth `z` (metres along the optical axis) moves along its ray
/// until its depth is off by a Gaussian of standard deviation `σ(z) = sigma_m + sigma_per_m2 · z²`.
/// The quadratic growth is the standard model for triangulating sensors (structured light,
/// stereo) and a fair upper envelope for time-of-flight ones.
///
/// Recommended values ([`DepthNoise::default`]): `sigma_m = 1.2 mm`, `sigma_per_m2 = 1.9 mm/m²`,
/// the constants of Nguyen, Izadi & Lovell (2012) for the Kinect's axial noise
/// `σ(z) = 0.0012 + 0.0019 (z − 0.4)²`. Dropping their 0.4 m offset gives 2.1 mm at 0.7 m, slightly
/// pessimistic for a Kinect and of the order that Azure Kinect evaluations report for its
/// random depth error at tabletop range (1–2 mm); the distances are those of the normalised
/// scene, so the noise is relative to a 0.2 m object.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DepthNoise {
    /// Depth error at depth 0, metres.
    pub sigma_m: f64,
    /// Growth of the depth error with the square of the depth, metres per m².
    pub sigma_per_m2: f64,
}

impl Default for DepthNoise {
    fn default() -> Self {
        Self {
            sigma_m: 0.0012,
            sigma_per_m2: 0.0019,
        }
    }
}

impl DepthNoise {
    /// Standard deviation of the depth error at depth `z`.
    pub fn sigma(&self, z: f64) -> f64 {
        self.sigma_m + self.sigma_per_m2 * z * z
    }
}

/// How the K views of an object are taken.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ViewParams {
    /// Views per object (K). Zero is allowed and yields no views.
    pub views: usize,
    /// The camera's pinhole model.
    pub intrinsics: Intrinsics,
    /// Camera distance from the object centre, sampled uniformly in `[min, max]`: 0.5–1.0 m is
    /// the Azure Kinect's depth working range cut to what a tabletop scene uses.
    /// A distance inside the object's bounding sphere may put the camera inside the object, and
    /// such a view comes back empty (see [`ViewScene::render`]).
    pub min_distance: f64,
    /// Upper end of the camera distance, metres.
    pub max_distance: f64,
    /// Band of camera elevations (degrees above the object's xy-plane) from which directions
    /// are drawn uniformly by area. The default is the whole sphere, −90..90: the object can lie
    /// in any orientation relative to the camera, so no direction of the object frame is
    /// privileged; narrow the band to model a camera that always looks down on an object in a
    /// known resting pose.
    pub min_elevation_deg: f64,
    /// Upper end of the elevation band, degrees.
    pub max_elevation_deg: f64,
    /// Voxel edge of the downsampling grid, metres (reference: 5 mm).
    pub voxel_size: f64,
    /// Points per view: a random subset of the voxel representatives when there are more,
    /// all of them plus seeded draws with replacement when there are fewer.
    pub points: usize,
    /// Optional sensor noise; `None` renders exact surface points.
    pub depth_noise: Option<DepthNoise>,
}

impl Default for ViewParams {
    fn default() -> Self {
        Self {
            views: 8,
            intrinsics: Intrinsics::default(),
            min_distance: 0.5,
            max_distance: 1.0,
            min_elevation_deg: -90.0,
            max_elevation_deg: 90.0,
            voxel_size: 0.005,
            points: 2048,
            depth_noise: None,
        }
    }
}

/// Guards against values that are legal numbers but would exhaust memory or time.
const MAX_PIXELS: u64 = 1 << 26;
const MAX_POINTS: usize = 1 << 22;
const MAX_VIEWS: usize = 1 << 20;

/// A view parameter out of its range: `field` names it as the TOML key does (under `[views]`),
/// `reason` gives the range and what was given.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("{field} {reason}")]
pub struct InvalidViewParam {
    /// The offending field, e.g. `intrinsics.fx`.
    pub field: &'static str,
    /// Its range, and the value given.
    pub reason: String,
}

fn invalid(field: &'static str, reason: String) -> Result<(), InvalidViewParam> {
    Err(InvalidViewParam { field, reason })
}

impl ViewParams {
    /// Checks every field; the error names the offending one. [`ViewScene::render`] and
    /// [`ViewScene::render_views`] assume parameters that pass.
    pub fn validate(&self) -> Result<(), InvalidViewParam> {
        fn positive(field: &'static str, v: f64) -> Result<(), InvalidViewParam> {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                invalid(field, format!("must be a finite number > 0 (got {v})"))
            }
        }
        fn non_negative(field: &'static str, v: f64) -> Result<(), InvalidViewParam> {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                invalid(field, format!("must be a finite number >= 0 (got {v})"))
            }
        }
        if self.views > MAX_VIEWS {
            return invalid(
                "views",
                format!("must be at most {MAX_VIEWS} (got {})", self.views),
            );
        }
        let k = &self.intrinsics;
        if k.width == 0 || k.height == 0 {
            return invalid(
                if k.width == 0 {
                    "intrinsics.width"
                } else {
                    "intrinsics.height"
                },
                format!("must be > 0 (got {}×{})", k.width, k.height),
            );
        }
        if u64::from(k.width) * u64::from(k.height) > MAX_PIXELS {
            return invalid(
                "intrinsics.width",
                format!(
                    "× intrinsics.height must be at most {MAX_PIXELS} pixels (got {}×{})",
                    k.width, k.height
                ),
            );
        }
        positive("intrinsics.fx", k.fx)?;
        positive("intrinsics.fy", k.fy)?;
        for (field, v) in [("intrinsics.cx", k.cx), ("intrinsics.cy", k.cy)] {
            if !v.is_finite() {
                return invalid(field, format!("must be finite (got {v})"));
            }
        }
        positive("min_distance", self.min_distance)?;
        positive("max_distance", self.max_distance)?;
        if self.min_distance > self.max_distance {
            return invalid(
                "min_distance",
                format!(
                    "({}) must not exceed max_distance ({})",
                    self.min_distance, self.max_distance
                ),
            );
        }
        for (field, v) in [
            ("min_elevation_deg", self.min_elevation_deg),
            ("max_elevation_deg", self.max_elevation_deg),
        ] {
            if !(v.is_finite() && (-90.0..=90.0).contains(&v)) {
                return invalid(field, format!("must lie in [-90, 90] (got {v})"));
            }
        }
        if self.min_elevation_deg > self.max_elevation_deg {
            return invalid(
                "min_elevation_deg",
                format!(
                    "({}) must not exceed max_elevation_deg ({})",
                    self.min_elevation_deg, self.max_elevation_deg
                ),
            );
        }
        positive("voxel_size", self.voxel_size)?;
        if self.points == 0 || self.points > MAX_POINTS {
            return invalid(
                "points",
                format!("must be in 1..={MAX_POINTS} (got {})", self.points),
            );
        }
        if let Some(n) = &self.depth_noise {
            non_negative("depth_noise.sigma_m", n.sigma_m)?;
            non_negative("depth_noise.sigma_per_m2", n.sigma_per_m2)?;
        }
        Ok(())
    }
}

/// One candidate plane's support region: the surface points within the bottom band of the
/// object when it rests on this plane.
#[derive(Debug, Clone, PartialEq)]
pub struct SupportPlane {
    /// Outward unit normal (object → table when resting on the plane).
    pub normal: DVec3,
    /// `p` is in the support region when `normal · p >= threshold`.
    pub threshold: f64,
    /// Verdict of the tilt check.
    pub stable: bool,
}

impl SupportPlane {
    /// The region "bottom `fraction` of the extent along `normal`", given the object's extent
    /// `[lo, hi]` along the normal (as [`crate::support::support_mask`] defines it).
    pub fn from_extent(normal: DVec3, lo: f64, hi: f64, fraction: f64, stable: bool) -> Self {
        Self {
            normal,
            threshold: hi - fraction * (hi - lo),
            stable,
        }
    }

    fn holds(&self, p: DVec3) -> bool {
        self.normal.dot(p) >= self.threshold
    }
}

/// Per-point labels: which candidate plane's support region a surface point is in.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SupportLabels {
    /// The candidate planes, in the annotation's order.
    pub planes: Vec<SupportPlane>,
}

impl SupportLabels {
    /// `(stable, instance)`: `instance` is the index in `planes` of the first *stable* plane
    /// whose region holds `p`, or −1; `stable` is `instance >= 0`. Indexing `planes` (rather
    /// than counting stable planes only) keeps instance ids equal to the mask bits and to the
    /// annotation's plane list.
    pub fn label(&self, p: DVec3) -> (bool, i32) {
        match self.planes.iter().position(|pl| pl.stable && pl.holds(p)) {
            Some(i) => (true, i32::try_from(i).unwrap_or(i32::MAX)),
            None => (false, -1),
        }
    }

    /// Bit `i` is set when plane `i` (stable or not) holds `p`; planes from index 64 on have no
    /// bit.
    pub fn mask(&self, p: DVec3) -> u64 {
        self.planes
            .iter()
            .take(64)
            .enumerate()
            .filter(|(_, pl)| pl.holds(p))
            .fold(0, |m, (i, _)| m | (1u64 << i))
    }
}

/// One rendered view.
#[derive(Debug, Clone, PartialEq)]
pub struct PartialView {
    /// The camera's pinhole model.
    pub intrinsics: Intrinsics,
    /// Camera pose in the object frame: the camera-to-object rotation (OpenCV camera axes: x
    /// right, y down, z forward) and the camera centre.
    pub rotation: DQuat,
    /// The camera centre in the object frame.
    pub position: DVec3,
    /// Points in the object frame (normalised metres): exactly `params.points` of them, in a
    /// seeded random order (so any prefix is itself a uniform subset), or none at all when no
    /// pixel hit the object (`hits == 0`), since no count can be reached from nothing.
    pub points: Vec<[f32; 3]>,
    /// Per point, from the noiseless surface point of its pixel: see [`SupportLabels::label`].
    pub stable: Vec<bool>,
    /// Per point: the plane index of [`SupportLabels::label`], −1 for none.
    pub instance: Vec<i32>,
    /// Per point: see [`SupportLabels::mask`].
    pub plane_mask: Vec<u64>,
    /// Distinct points after voxel downsampling, before resampling to the fixed count.
    pub unique_points: usize,
    /// Pixels whose ray hit the object's outside.
    pub hits: usize,
}

/// Why views of a mesh could not be rendered.
#[derive(Debug, Error, PartialEq)]
pub enum ViewError {
    /// The mesh has no triangle to hit.
    #[error("mesh has no triangles")]
    NoTriangles,
    /// A vertex coordinate is NaN or infinite.
    #[error("mesh vertex {vertex} is not finite: {value:?}")]
    NonFinite {
        /// Index of the vertex.
        vertex: usize,
        /// Its coordinates.
        value: [f64; 3],
    },
    #[error(
        "mesh triangle {triangle} refers to vertex {index}, but there are {vertices} vertices"
    )]
    /// A triangle refers to a vertex that does not exist.
    IndexOutOfRange {
        /// Index of the triangle.
        triangle: usize,
        /// The vertex index it names.
        index: u32,
        /// Vertices the mesh has.
        vertices: usize,
    },
    /// A support plane's normal or threshold is not usable.
    #[error("support plane {plane} is not usable: {reason}")]
    InvalidPlane {
        /// Index of the plane.
        plane: usize,
        /// What is wrong with it.
        reason: String,
    },
    /// parry could not build its ray-casting structure from the triangles.
    #[error("cannot build the ray-casting mesh: {0}")]
    TriMesh(String),
}

/// Camera-to-object rotation of a camera at `position` looking at `target`, with the image's
/// "up" (−y in OpenCV axes) as close to `up_hint` as the viewing direction allows.
///
/// Degenerate input still gives a proper rotation: `position == target` looks along +z, and an
/// `up_hint` parallel to the viewing direction (or zero) is replaced by an arbitrary
/// perpendicular.
pub fn look_at(position: DVec3, target: DVec3, up_hint: DVec3) -> DQuat {
    let forward = (target - position).normalize_or(DVec3::Z);
    // Below ~0.06° between hint and view direction the cross product is mostly rounding.
    let right = forward.cross(up_hint.normalize_or_zero());
    let right = if right.length_squared() > 1e-12 {
        right.normalize()
    } else {
        forward.any_orthonormal_vector()
    };
    let down = forward.cross(right);
    DQuat::from_mat3(&DMat3::from_cols(right, down, forward)).normalize()
}
