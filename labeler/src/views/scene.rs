//! The ray-casting scene and the renderer.

use super::{look_at, orient, voxel, PartialView, SupportLabels, ViewError, ViewParams};
use crate::mesh::Mesh;
use glam::{DMat3, DQuat, DVec3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rapier3d::parry::math::Vector;
use rapier3d::parry::query::Ray;
use rapier3d::parry::shape::{CompositeShapeRef, TriMesh};

/// Keeps the view streams apart from other stages that seed a ChaCha8 with the same seed.
const VIEW_SEED: u64 = 0x7669_6577_735F_0001;

/// A mesh ready for rendering: its BVH, per-triangle orientation, bounding sphere and the
/// support labels its points get.
pub struct ViewScene {
    mesh: TriMesh,
    /// Per triangle: first vertex and winding normal `(b − a) × (c − a)`, in f64, to put each
    /// hit exactly on its triangle's plane and to tell which side was hit.
    anchors: Vec<DVec3>,
    normals: Vec<DVec3>,
    /// See `orient::outward_signs`.
    outward: Vec<i8>,
    labels: SupportLabels,
    centre: DVec3,
    radius: f64,
}

impl std::fmt::Debug for ViewScene {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ViewScene")
            .field("triangles", &self.anchors.len())
            .field("planes", &self.labels.planes.len())
            .field("centre", &self.centre)
            .field("radius", &self.radius)
            .finish_non_exhaustive()
    }
}

impl ViewScene {
    /// Builds the BVH and checks the mesh and labels, so that rendering cannot fail.
    pub fn new(mesh: &Mesh, labels: SupportLabels) -> Result<ViewScene, ViewError> {
        if mesh.triangles.is_empty() {
            return Err(ViewError::NoTriangles);
        }
        if let Some((vertex, v)) = mesh
            .vertices
            .iter()
            .enumerate()
            .find(|(_, v)| v.iter().any(|c| !c.is_finite()))
        {
            return Err(ViewError::NonFinite { vertex, value: *v });
        }
        for (triangle, t) in mesh.triangles.iter().enumerate() {
            if let Some(&index) = t.iter().find(|&&i| i as usize >= mesh.vertices.len()) {
                return Err(ViewError::IndexOutOfRange {
                    triangle,
                    index,
                    vertices: mesh.vertices.len(),
                });
            }
        }
        for (plane, p) in labels.planes.iter().enumerate() {
            if !p.normal.is_finite() || p.normal.length_squared() == 0.0 {
                return Err(ViewError::InvalidPlane {
                    plane,
                    reason: format!("normal {:?} is zero or not finite", p.normal),
                });
            }
            if p.threshold.is_nan() {
                return Err(ViewError::InvalidPlane {
                    plane,
                    reason: "threshold is NaN".into(),
                });
            }
        }

        let (lo, hi) = mesh.bounds().ok_or(ViewError::NoTriangles)?;
        let centre = (DVec3::from_array(lo) + DVec3::from_array(hi)) * 0.5;
        let radius = mesh
            .vertices
            .iter()
            .map(|v| DVec3::from_array(*v).distance(centre))
            .fold(0.0, f64::max);

        let verts: Vec<Vector> = mesh
            .vertices
            .iter()
            .map(|v| Vector::new(v[0] as f32, v[1] as f32, v[2] as f32))
            .collect();
        let trimesh = TriMesh::new(verts, mesh.triangles.clone())
            .map_err(|e| ViewError::TriMesh(format!("{e:?}")))?;

        let (anchors, normals) = mesh
            .triangles
            .iter()
            .map(|t| {
                let [a, b, c] = mesh.tri(t).map(DVec3::from_array);
                (a, (b - a).cross(c - a))
            })
            .unzip();
        Ok(ViewScene {
            mesh: trimesh,
            anchors,
            normals,
            outward: orient::outward_signs(mesh, centre),
            labels,
            centre,
            radius,
        })
    }

    /// The support labels the scene gives each rendered point.
    pub fn labels(&self) -> &SupportLabels {
        &self.labels
    }

    /// Bounding-box centre of the mesh: the point cameras look at.
    pub fn centre(&self) -> DVec3 {
        self.centre
    }

    /// Radius of the bounding sphere about [`Self::centre`].
    pub fn radius(&self) -> f64 {
        self.radius
    }

    /// The camera poses `(rotation, position)` that [`Self::render_views`] renders: directions
    /// uniform by area over the elevation band, distance uniform in the distance range, looking
    /// at the centre with a uniform roll about the viewing axis. Exposed so callers can render
    /// the views of one object on several threads and still get the same result.
    pub fn camera_poses(&self, params: &ViewParams, seed: u64) -> Vec<(DQuat, DVec3)> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ VIEW_SEED);
        let lerp = |lo: f64, hi: f64, t: f64| lo + (hi - lo) * t;
        (0..params.views)
            .map(|_| {
                let sin_lo = params.min_elevation_deg.to_radians().sin();
                let sin_hi = params.max_elevation_deg.to_radians().sin();
                // Uniform sin(elevation) is uniform area on the sphere (Archimedes).
                let z = lerp(sin_lo, sin_hi, rng.gen::<f64>()).clamp(-1.0, 1.0);
                let azimuth = rng.gen::<f64>() * std::f64::consts::TAU;
                let distance = lerp(params.min_distance, params.max_distance, rng.gen::<f64>());
                let roll = rng.gen::<f64>() * std::f64::consts::TAU;
                let ring = (1.0 - z * z).max(0.0).sqrt();
                let dir = DVec3::new(ring * azimuth.cos(), ring * azimuth.sin(), z);
                let position = self.centre + dir * distance;
                // The roll is random, so the hint only has to avoid the degenerate pole case.
                let up = if z.abs() < 0.999 { DVec3::Z } else { DVec3::X };
                let rotation = look_at(position, self.centre, up) * DQuat::from_rotation_z(roll);
                (rotation, position)
            })
            .collect()
    }

    /// The K views of `params` from [`Self::camera_poses`]; view `k` draws its noise and
    /// resampling from its own stream of `seed`, so it does not depend on the other views.
    pub fn render_views(&self, params: &ViewParams, seed: u64) -> Vec<PartialView> {
        self.camera_poses(params, seed)
            .into_iter()
            .enumerate()
            .map(|(k, (rotation, position))| {
                let mut rng = ChaCha8Rng::seed_from_u64(seed ^ VIEW_SEED);
                rng.set_stream(k as u64 + 1);
                self.render(rotation, position, params, &mut rng)
            })
            .collect()
    }

    /// One view from a camera pose in the object frame (camera-to-object `rotation`, camera
    /// centre `position`, OpenCV axes), deterministic for the rng. `params` should have passed
    /// [`ViewParams::validate`]; other values do not panic but give meaningless views.
    ///
    /// A view in which no ray meets the object's outside (the object behind or beside the
    /// camera, or the camera inside a closed object) has `hits == 0` and no points.
    pub fn render(
        &self,
        rotation: DQuat,
        position: DVec3,
        params: &ViewParams,
        rng: &mut ChaCha8Rng,
    ) -> PartialView {
        let k = params.intrinsics;
        let rotation = rotation.normalize();
        let rot = DMat3::from_quat(rotation);
        let (ex, ey, ez) = (rot.x_axis, rot.y_axis, rot.z_axis);
        let origin = Vector::new(position.x as f32, position.y as f32, position.z as f32);
        let shape = CompositeShapeRef(&self.mesh);

        // Bounding sphere in the camera frame; the tiny inflation covers f32 rounding of the
        // BVH so that no pixel that could hit is culled.
        let sc = rot.transpose() * (self.centre - position);
        let r = self.radius * (1.0 + 1e-6) + 1e-9;
        let cone_k = sc.length_squared() - r * r;
        // With d = (a, b, 1) unnormalised the time of impact is the depth, bounded by the far
        // side of the sphere.
        let max_toi = ((sc.length() + r) * 1.001) as f32;

        let mut surface: Vec<DVec3> = Vec::new();
        let mut noisy: Vec<DVec3> = Vec::new();
        let mut gauss = Gauss::default();
        for v in 0..k.height {
            let b = (f64::from(v) - k.cy) / k.fy;
            let Some((u0, u1, exact)) = row_span(k.width, k.cx, k.fx, b, sc, cone_k) else {
                continue;
            };
            let row = ey * b + ez;
            for u in u0..=u1 {
                let a = (f64::from(u) - k.cx) / k.fx;
                if !exact && !in_cone(a, b, sc, cone_k) {
                    continue;
                }
                let d = ex * a + row;
                let ray = Ray::new(origin, Vector::new(d.x as f32, d.y as f32, d.z as f32));
                let Some((tri, toi)) = shape.cast_local_ray(&ray, max_toi, true) else {
                    continue;
                };
                let tri = tri as usize;
                let n = self.normals[tri];
                let nd = n.dot(d);
                if f64::from(self.outward[tri]) * nd > 0.0 {
                    continue;
                }
                // Re-solving the ray–plane intersection in f64 puts the point on the triangle
                // to ~1e-16 m instead of the f32 cast's ~1e-8 m, which label thresholds feel.
                // At grazing incidence the f64 and f32 rays may meet the plane far apart; the
                // cast's own answer is the safer one there.
                let cast = f64::from(toi);
                let plane = n.dot(self.anchors[tri] - position) / nd;
                let t = if (plane - cast).abs() <= 1e-5 * cast + 1e-7 {
                    plane
                } else {
                    cast
                };
                surface.push(position + d * t);
                if let Some(noise) = &params.depth_noise {
                    let z = t + noise.sigma(t) * gauss.sample(rng);
                    noisy.push(position + d * z);
                }
            }
        }

        let hits = surface.len();
        let measured = if params.depth_noise.is_some() {
            &noisy
        } else {
            &surface
        };
        let reps = voxel::downsample(measured, params.voxel_size);
        let chosen = voxel::resample(reps.len(), params.points, rng);
        let mut view = PartialView {
            intrinsics: k,
            rotation,
            position,
            points: Vec::with_capacity(chosen.len()),
            stable: Vec::with_capacity(chosen.len()),
            instance: Vec::with_capacity(chosen.len()),
            plane_mask: Vec::with_capacity(chosen.len()),
            unique_points: reps.len(),
            hits,
        };
        for c in chosen {
            let i = reps[c as usize] as usize;
            let p = measured[i];
            let (stable, instance) = self.labels.label(surface[i]);
            view.points.push([p.x as f32, p.y as f32, p.z as f32]);
            view.stable.push(stable);
            view.instance.push(instance);
            view.plane_mask.push(self.labels.mask(surface[i]));
        }
        view
    }
}

/// Whether the camera-frame direction `(a, b, 1)` points into the cone the bounding sphere
/// (centre `sc`, `cone_k = |sc|² − r²`) subtends.
fn in_cone(a: f64, b: f64, sc: DVec3, cone_k: f64) -> bool {
    let dc = a * sc.x + b * sc.y + sc.z;
    dc > 0.0 && dc * dc >= cone_k * (a * a + b * b + 1.0)
}

/// Columns `u0..=u1` of row `b` whose rays can meet the bounding sphere, and whether that span
/// is exact (true) or must be tested pixel by pixel; `None` when no pixel of the row can.
fn row_span(
    width: u32,
    cx: f64,
    fx: f64,
    b: f64,
    sc: DVec3,
    cone_k: f64,
) -> Option<(u32, u32, bool)> {
    let last = width.checked_sub(1)?;
    if cone_k <= 0.0 {
        // The camera is inside the bounding sphere: every direction may hit.
        return Some((0, last, true));
    }
    // (a·sc.x + s)² ≥ K (a² + b² + 1) with s = b·sc.y + sc.z, as a quadratic in a.
    let s = b * sc.y + sc.z;
    let qa = sc.x * sc.x - cone_k;
    let qb = 2.0 * sc.x * s;
    let qc = s * s - cone_k * (b * b + 1.0);
    if qa >= 0.0 {
        // The sphere reaches 90° off the axis in this row: an unbounded section.
        return Some((0, last, false));
    }
    let disc = qb * qb - 4.0 * qa * qc;
    if disc < 0.0 {
        return None;
    }
    let root = disc.sqrt();
    let (a1, a2) = ((-qb + root) / (2.0 * qa), (-qb - root) / (2.0 * qa));
    let (lo, hi) = (a1.min(a2), a1.max(a2));
    // The quadratic also holds on the cone behind the camera.
    if (0.5 * (lo + hi)) * sc.x + s <= 0.0 {
        return None;
    }
    // One pixel of margin on each side absorbs rounding of the roots.
    let w = f64::from(width);
    let u0 = (cx + fx * lo).floor() - 1.0;
    let u1 = (cx + fx * hi).ceil() + 1.0;
    if u1 < 0.0 || u0 > w - 1.0 {
        return None;
    }
    Some((u0.max(0.0) as u32, u1.min(w - 1.0) as u32, true))
}

/// Standard normal deviates by the Box–Muller transform, both of each pair used: rand_distr is
/// not a dependency, and this stream is fixed by this code alone.
#[derive(Default)]
struct Gauss {
    spare: Option<f64>,
}

impl Gauss {
    fn sample(&mut self, rng: &mut ChaCha8Rng) -> f64 {
        if let Some(z) = self.spare.take() {
            return z;
        }
        // 1 − U lies in (0, 1], so the logarithm is finite.
        let u1 = 1.0 - rng.gen::<f64>();
        let u2 = rng.gen::<f64>();
        let r = (-2.0 * u1.ln()).sqrt();
        let (s, c) = (std::f64::consts::TAU * u2).sin_cos();
        self.spare = Some(r * s);
        r * c
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use uop_synth::{l_block, uv_sphere};

    /// Hits of every pixel, without the bounding-sphere cull.
    fn brute_force_hits(s: &ViewScene, rot: DQuat, pos: DVec3, params: &ViewParams) -> usize {
        let k = params.intrinsics;
        let m = DMat3::from_quat(rot);
        let origin = Vector::new(pos.x as f32, pos.y as f32, pos.z as f32);
        let mut hits = 0;
        for v in 0..k.height {
            for u in 0..k.width {
                let a = (f64::from(u) - k.cx) / k.fx;
                let b = (f64::from(v) - k.cy) / k.fy;
                let d = m * DVec3::new(a, b, 1.0);
                let ray = Ray::new(origin, Vector::new(d.x as f32, d.y as f32, d.z as f32));
                if let Some((tri, _)) = CompositeShapeRef(&s.mesh).cast_local_ray(&ray, 1e3, true) {
                    let tri = tri as usize;
                    if f64::from(s.outward[tri]) * s.normals[tri].dot(d) <= 0.0 {
                        hits += 1;
                    }
                }
            }
        }
        hits
    }

    #[test]
    fn culling_loses_no_hit() {
        let params = ViewParams::default();
        for mesh in [uv_sphere(0.1, 24, 12), l_block(0.2, 0.1, 0.2, 0.05, 0.05)] {
            let s = ViewScene::new(&mesh, SupportLabels::default()).unwrap();
            let mut poses = s.camera_poses(
                &ViewParams {
                    views: 6,
                    ..params.clone()
                },
                4,
            );
            // Close enough that the sphere reaches past 90° off the axis in some rows, and
            // with the object off-centre in the image.
            let near = DVec3::new(0.19, 0.0, 0.02);
            poses.push((look_at(near, DVec3::new(0.0, 0.3, 0.0), DVec3::Z), near));
            let off = DVec3::new(0.5, 0.3, 0.2);
            poses.push((look_at(off, DVec3::new(0.0, -0.2, 0.0), DVec3::Z), off));
            for (rot, pos) in poses {
                let view = s.render(rot, pos, &params, &mut ChaCha8Rng::seed_from_u64(0));
                assert!(view.hits > 0);
                assert_eq!(
                    view.hits,
                    brute_force_hits(&s, rot, pos, &params),
                    "pose {pos}"
                );
            }
        }
    }
}
