//! Annotations encoded as dataset records (the protobuf messages of `uop-proto`).

use crate::annotate::{Annotation, Plane};
use crate::mass::MassSource;
use uop_proto::dataset::v1 as pb;
pub use uop_proto::ObjectRecord;

/// The version written into every record.
pub const GENERATOR_VERSION: &str = concat!("uop-labeler ", env!("CARGO_PKG_VERSION"));

fn flat3(v: &[[f32; 3]]) -> Vec<f32> {
    v.iter().flat_map(|p| p.iter().copied()).collect()
}

/// A plane as its dataset record.
pub fn plane_record(p: &Plane) -> pb::Plane {
    pb::Plane {
        normal: p.normal.to_vec(),
        drops: p.drops as u32,
        stable: p.stable,
        tilt_margin_deg: p.tilt_margin_deg,
        analytic_stable: p.analytic_stable,
        rocking_margin_deg: p.rocking_margin_deg,
        rocking_stable: p.rocking_stable,
        rocking_azimuth_deg: p.rocking_azimuth_deg,
        rocking_rotation_deg: p.rocking_rotation_deg,
        rocking_rest_normal: p
            .rocking_rest_normal
            .map(|n| n.to_vec())
            .unwrap_or_default(),
        support_points: p.support_points as u32,
        refined: p.refined,
        weakest_direction: p.weakest_direction.to_vec(),
        tilt_trials: p
            .tilt_trials
            .iter()
            .map(|t| pb::TiltTrial {
                azimuth_deg: t.azimuth_deg,
                rotation_deg: t.rotation_deg,
                slide_m: t.slide_m,
                instability: t.instability,
                stable: t.stable,
            })
            .collect(),
    }
}

/// The object's dataset record (annotation, surface cloud, views) from its annotation;
/// `object_id` and `source` come from the catalog.
pub fn to_records(a: &Annotation, object_id: &str, source: &str) -> ObjectRecord {
    let annotation = pb::ObjectAnnotation {
        object_id: object_id.to_string(),
        source: source.to_string(),
        source_path: a.mesh.clone(),
        mesh_sha256: a.mesh_sha256.clone(),
        scale: a.scale,
        bbox_center: a.bbox_center.to_vec(),
        bbox_size: a.bbox_size.to_vec(),
        mass_source: match a.mass_source {
            MassSource::Volume => pb::MassSource::Volume,
            MassSource::UnionVoxels => pb::MassSource::UnionVoxels,
            MassSource::Hull => pb::MassSource::Hull,
        } as i32,
        mass_kg: a.mass.mass_kg,
        volume_m3: a.mass.volume_m3,
        center_of_mass: a.center_of_mass.to_vec(),
        inertia: a.mass.inertia.iter().flatten().copied().collect(),
        params_sha256: a.params_sha256.clone(),
        params_json: serde_json::to_string(&a.params).unwrap_or_default(),
        drops: Some(pb::DropStats {
            total: a.drops.total as u32,
            settled: a.drops.settled as u32,
            unsettled: a.drops.unsettled as u32,
            simulated: a.drops.simulated as u32,
            mean_steps: a.drops.mean_steps,
        }),
        planes: a.planes.iter().map(plane_record).collect(),
        num_views: a.views.len() as u32,
        num_surface_points: a.surface.points.len() as u32,
        generator_version: GENERATOR_VERSION.to_string(),
        mesh_stats: Some(pb::MeshStats {
            vertices: a.vertices as u32,
            triangles: a.triangles as u32,
            parts: a.parts as u32,
            hull_vertices: a.hull_vertices as u32,
            hull_facets: a.hull_facets as u32,
            shells: a.mass.shells as u32,
            closed_shells: a.mass.closed_shells as u32,
            flipped_triangles: a.mass.flipped_triangles as u32,
        }),
        seed: a.params.seed,
        uncovered_face_normals: a.uncovered_faces.iter().flatten().copied().collect(),
    };
    let surface = pb::SurfaceCloud {
        object_id: object_id.to_string(),
        points: flat3(&a.surface.points),
        normals: flat3(&a.surface.normals),
        instance: a.surface.instance.clone(),
        stable: a.surface.stable.clone(),
        plane_mask: a.surface.plane_mask.clone(),
    };
    let noise = a.params.views.depth_noise;
    let views = a
        .views
        .iter()
        .enumerate()
        .map(|(i, v)| {
            let (q, p) = (v.rotation, v.position);
            let distance = p.length();
            pb::PartialView {
                object_id: object_id.to_string(),
                view_index: i as u32,
                intrinsics: Some(pb::CameraIntrinsics {
                    width: v.intrinsics.width,
                    height: v.intrinsics.height,
                    fx: v.intrinsics.fx,
                    fy: v.intrinsics.fy,
                    cx: v.intrinsics.cx,
                    cy: v.intrinsics.cy,
                }),
                camera_pose: Some(pb::CameraPose {
                    position: p.to_array().to_vec(),
                    orientation: vec![q.x, q.y, q.z, q.w],
                }),
                points: flat3(&v.points),
                instance: v.instance.clone(),
                stable: v.stable.clone(),
                plane_mask: v.plane_mask.clone(),
                unique_points: v.unique_points as u32,
                hits: v.hits as u32,
                noise_std_m: noise.map(|n| n.sigma(distance)).unwrap_or(0.0),
            }
        })
        .collect();
    ObjectRecord {
        annotation,
        surface,
        views,
        audit: Some(crate::audit::audit_counts(a)),
    }
}
