//! The Foxglove views of a record: the labelled surface as a `foxglove.PointCloud` and the
//! candidate planes as arrows in a `foxglove.SceneUpdate`, both in the object frame.

use crate::{ObjectAnnotation, SurfaceCloud, FRAME_ID};
use uop_proto::foxglove::{
    packed_element_field::NumericType, scene_entity_deletion, ArrowPrimitive, Color, KeyValuePair,
    PackedElementField, PointCloud, Pose, Quaternion, SceneEntity, SceneEntityDeletion,
    SceneUpdate, Vector3,
};
use uop_proto::prost_types::Timestamp;

/// x, y, z (f32), instance (i32), stable (u8), padded to keep every point 4-byte aligned.
pub(crate) const POINT_STRIDE: usize = 20;

pub(crate) fn timestamp(ns: u64) -> Timestamp {
    Timestamp {
        seconds: (ns / 1_000_000_000) as i64,
        nanos: (ns % 1_000_000_000) as i32,
    }
}

fn identity_pose() -> Pose {
    Pose {
        position: Some(Vector3 {
            x: 0.0,
            y: 0.0,
            z: 0.0,
        }),
        orientation: Some(Quaternion {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        }),
    }
}

pub(crate) fn surface_cloud(s: &SurfaceCloud, time_ns: u64) -> PointCloud {
    let n = s.points.len() / 3;
    let mut data = Vec::with_capacity(n * POINT_STRIDE);
    for i in 0..n {
        for c in 0..3 {
            data.extend_from_slice(&s.points[3 * i + c].to_le_bytes());
        }
        data.extend_from_slice(&s.instance.get(i).copied().unwrap_or(-1).to_le_bytes());
        data.push(u8::from(s.stable.get(i).copied().unwrap_or(false)));
        data.extend_from_slice(&[0; 3]);
    }
    let field = |name: &str, offset: u32, t: NumericType| PackedElementField {
        name: name.into(),
        offset,
        r#type: t as i32,
    };
    PointCloud {
        timestamp: Some(timestamp(time_ns)),
        frame_id: FRAME_ID.into(),
        pose: Some(identity_pose()),
        point_stride: POINT_STRIDE as u32,
        fields: vec![
            field("x", 0, NumericType::Float32),
            field("y", 4, NumericType::Float32),
            field("z", 8, NumericType::Float32),
            field("instance", 12, NumericType::Int32),
            field("stable", 16, NumericType::Uint8),
        ],
        data,
    }
}

/// Rotation taking +x (an arrow's axis in Foxglove) onto the unit vector `n`.
fn rotation_from_x(n: [f64; 3]) -> Quaternion {
    let dot = n[0];
    if dot < -1.0 + 1e-12 {
        // Antiparallel: any half turn about an axis perpendicular to x.
        return Quaternion {
            x: 0.0,
            y: 0.0,
            z: 1.0,
            w: 0.0,
        };
    }
    // q = (1 + x·n, x × n), normalised; x × n = (0, -n_z, n_y).
    let (w, x, y, z) = (1.0 + dot, 0.0, -n[2], n[1]);
    let norm = (w * w + x * x + y * y + z * z).sqrt();
    Quaternion {
        x: x / norm,
        y: y / norm,
        z: z / norm,
        w: w / norm,
    }
}

fn unit3(v: &[f64]) -> Option<[f64; 3]> {
    let [x, y, z] = <[f64; 3]>::try_from(v).ok()?;
    let len = (x * x + y * y + z * z).sqrt();
    (len.is_finite() && len > 0.0).then(|| [x / len, y / len, z / len])
}

/// Centre of mass in the object frame (metres), the arrows' common tail.
fn com_object_frame(a: &ObjectAnnotation) -> [f64; 3] {
    let mut c = [0.0; 3];
    for (i, ci) in c.iter_mut().enumerate() {
        let com = a.center_of_mass.get(i).copied().unwrap_or(0.0);
        let bb = a.bbox_center.get(i).copied().unwrap_or(0.0);
        *ci = (com - bb) * a.scale;
    }
    c
}

pub(crate) fn plane_arrows(a: &ObjectAnnotation, time_ns: u64) -> SceneUpdate {
    let size = a
        .bbox_size
        .iter()
        .fold(0.0f64, |m, &s| m.max(s * a.scale))
        .max(1e-3);
    let [cx, cy, cz] = com_object_frame(a);
    let arrows = a
        .planes
        .iter()
        .filter_map(|p| {
            let n = unit3(&p.normal)?;
            let color = if p.stable {
                Color {
                    r: 0.1,
                    g: 0.75,
                    b: 0.2,
                    a: 1.0,
                }
            } else {
                Color {
                    r: 0.85,
                    g: 0.2,
                    b: 0.15,
                    a: 1.0,
                }
            };
            Some(ArrowPrimitive {
                pose: Some(Pose {
                    position: Some(Vector3 {
                        x: cx,
                        y: cy,
                        z: cz,
                    }),
                    orientation: Some(rotation_from_x(n)),
                }),
                shaft_length: 0.45 * size,
                shaft_diameter: 0.02 * size,
                head_length: 0.1 * size,
                head_diameter: 0.05 * size,
                color: Some(color),
            })
        })
        .collect();
    let mut metadata = vec![KeyValuePair {
        key: "object_id".into(),
        value: a.object_id.clone(),
    }];
    for (k, p) in a.planes.iter().enumerate() {
        metadata.push(KeyValuePair {
            key: format!("plane_{k}"),
            value: format!(
                "{} drops={} tilt_margin_deg={:.2}",
                if p.stable { "stable" } else { "unstable" },
                p.drops,
                p.tilt_margin_deg
            ),
        });
    }
    SceneUpdate {
        // Clears the previous object's arrows when scrubbing through a shard.
        deletions: vec![SceneEntityDeletion {
            timestamp: Some(timestamp(time_ns)),
            r#type: scene_entity_deletion::Type::All as i32,
            id: String::new(),
        }],
        entities: vec![SceneEntity {
            timestamp: Some(timestamp(time_ns)),
            frame_id: FRAME_ID.into(),
            id: a.object_id.clone(),
            lifetime: None,
            frame_locked: true,
            metadata,
            arrows,
            ..Default::default()
        }],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rotate(q: &Quaternion, v: [f64; 3]) -> [f64; 3] {
        // v' = v + 2w (u × v) + 2 u × (u × v)
        let u = [q.x, q.y, q.z];
        let cross = |a: [f64; 3], b: [f64; 3]| {
            [
                a[1] * b[2] - a[2] * b[1],
                a[2] * b[0] - a[0] * b[2],
                a[0] * b[1] - a[1] * b[0],
            ]
        };
        let t = cross(u, v);
        let t2 = cross(u, t);
        [
            v[0] + 2.0 * q.w * t[0] + 2.0 * t2[0],
            v[1] + 2.0 * q.w * t[1] + 2.0 * t2[1],
            v[2] + 2.0 * q.w * t[2] + 2.0 * t2[2],
        ]
    }

    #[test]
    fn arrow_rotation_points_x_along_the_normal() {
        for n in [
            [1.0, 0.0, 0.0],
            [-1.0, 0.0, 0.0],
            [0.0, 0.0, -1.0],
            [0.0, 1.0, 0.0],
            [0.6, 0.0, 0.8],
            [-0.48, 0.6, -0.64],
        ] {
            let r = rotate(&rotation_from_x(n), [1.0, 0.0, 0.0]);
            for i in 0..3 {
                assert!((r[i] - n[i]).abs() < 1e-12, "{n:?} -> {r:?}");
            }
        }
    }
}
