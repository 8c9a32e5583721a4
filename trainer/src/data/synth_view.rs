//! Partial views synthesised from the labelled surface cloud, for on-the-fly views without the
//! mesh: the points a camera in a random direction would see, by back-face culling on the
//! surface normals and a coarse z-buffer (a point is hidden when another point in its image
//! cell is nearer the camera by more than the cell size).

use glam::{DQuat, DVec3};
use rand::Rng;
use std::collections::HashMap;

use super::cloud::{Cloud, ObjectData};

/// Image cells across the object's diameter: ~ the sampling density of a 2048-point view.
const CELLS_ACROSS: f64 = 64.0;

/// A random direction, uniform on the sphere.
pub fn random_direction(rng: &mut impl Rng) -> DVec3 {
    loop {
        let v = DVec3::new(
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
        );
        let l2 = v.length_squared();
        if l2 > 1e-6 && l2 <= 1.0 {
            return v / l2.sqrt();
        }
    }
}

/// The surface points visible from direction `view` (camera looking along `view`).
pub fn visible_points(obj: &ObjectData, view: DVec3) -> Cloud {
    let s = &obj.surface;
    if s.is_empty() {
        return s.clone();
    }
    let rot = DQuat::from_rotation_arc(view, DVec3::Z);
    let local: Vec<DVec3> = s
        .points
        .iter()
        .map(|p| rot * DVec3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2])))
        .collect();
    let (mut lo, mut hi) = (DVec3::splat(f64::MAX), DVec3::splat(f64::MIN));
    for p in &local {
        lo = lo.min(*p);
        hi = hi.max(*p);
    }
    let cell = ((hi - lo).max_element() / CELLS_ACROSS).max(1e-9);
    let key = |p: &DVec3| (((p.x - lo.x) / cell) as i64, ((p.y - lo.y) / cell) as i64);
    let mut nearest: HashMap<(i64, i64), f64> = HashMap::new();
    for p in &local {
        let d = nearest.entry(key(p)).or_insert(f64::MAX);
        *d = d.min(p.z);
    }
    let keep: Vec<usize> = (0..local.len())
        .filter(|&i| {
            let facing = obj.surface_normals.get(i).is_none_or(|n| {
                DVec3::new(f64::from(n[0]), f64::from(n[1]), f64::from(n[2])).dot(view) < 0.0
            });
            facing && local[i].z <= nearest[&key(&local[i])] + cell
        })
        .collect();
    s.pick(&keep)
}
