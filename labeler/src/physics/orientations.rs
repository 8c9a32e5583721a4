//! Drop orientations, and the yaw symmetry that lets identical drops be simulated once.

use crate::params::{OrientationSampling, Params};
use glam::{DQuat, DVec3, EulerRot};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// `R = Rz(yaw) · Ry(pitch) · Rx(roll)` (PyBullet's convention), each angle at k · 45°:
/// 512 distinct angle triples, unlike `linspace(0, 2π, 8)`, which repeats 0 and 2π. (As
/// rotations they are 208, and as drops on a level table only 26 differ.)
pub fn euler_grid() -> Vec<DQuat> {
    let step = std::f64::consts::FRAC_PI_4;
    let mut out = Vec::with_capacity(512);
    for r in 0..8 {
        for p in 0..8 {
            for y in 0..8 {
                out.push(DQuat::from_euler(
                    EulerRot::ZYX,
                    y as f64 * step,
                    p as f64 * step,
                    r as f64 * step,
                ));
            }
        }
    }
    out
}

/// `n` orientations whose down directions form a Fibonacci lattice on the sphere (uniform
/// coverage, no pole oversampling), each with a seeded random yaw.
pub fn sphere(n: usize, seed: u64) -> Vec<DQuat> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5EED_D0D0_0000_0001);
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    (0..n)
        .map(|i| {
            let z = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
            let r = (1.0 - z * z).max(0.0).sqrt();
            let phi = golden * i as f64;
            let down = DVec3::new(r * phi.cos(), r * phi.sin(), z);
            let yaw: f64 = rng.gen_range(0.0..std::f64::consts::TAU);
            DQuat::from_rotation_z(yaw) * DQuat::from_rotation_arc(down, -DVec3::Z)
        })
        .collect()
}

/// The drop orientations `params` ask for: the 512 Euler-grid rotations, or `drops` sphere
/// samples.
pub fn sample(params: &Params) -> Vec<DQuat> {
    match params.orientation_sampling {
        OrientationSampling::EulerGrid => euler_grid(),
        OrientationSampling::Sphere => sphere(params.drops, params.seed),
    }
}

/// Gravity's direction in the object frame for an object at orientation `r`.
pub fn down_in_object(r: DQuat) -> DVec3 {
    (r.inverse() * -DVec3::Z).normalize()
}

/// Groups orientations that differ only by a rotation about the vertical: on a level table
/// they are the same drop (R₂ = Q·R₁ with Q about z exactly when R₁ᵀe = R₂ᵀe for e = down).
/// Returns (representative orientation, indices of all members), in first-seen order.
pub fn dedupe_by_down(orients: &[DQuat]) -> Vec<(DQuat, Vec<usize>)> {
    let mut groups: Vec<(DVec3, DQuat, Vec<usize>)> = Vec::new();
    for (i, q) in orients.iter().enumerate() {
        let d = down_in_object(*q);
        match groups.iter_mut().find(|g| (g.0 - d).length() < 1e-9) {
            Some(g) => g.2.push(i),
            None => groups.push((d, *q, vec![i])),
        }
    }
    groups.into_iter().map(|(_, q, m)| (q, m)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_is_512_triples_of_208_rotations() {
        // (r, p, y) and (r+π, π−p, y+π) are one rotation, and at p = ±90° only y − r matters:
        // 6 pitches × 64 / 2 + 2 × 8 = 208 distinct rotations among the 512 triples.
        let g = euler_grid();
        assert_eq!(g.len(), 512);
        let mut distinct: Vec<DQuat> = Vec::new();
        for q in &g {
            if !distinct.iter().any(|d| d.dot(*q).abs() > 1.0 - 1e-9) {
                distinct.push(*q);
            }
        }
        assert_eq!(distinct.len(), 208);
    }

    #[test]
    fn yaw_groups_are_physically_equal() {
        let g = euler_grid();
        let groups = dedupe_by_down(&g);
        assert_eq!(groups.iter().map(|g| g.1.len()).sum::<usize>(), 512);
        // Every member differs from its representative by a rotation about z only.
        for (rep, members) in &groups {
            for &m in members {
                let q = g[m] * rep.inverse();
                let axis_z = (q * DVec3::Z - DVec3::Z).length();
                assert!(axis_z < 1e-9);
            }
        }
        // 26 down directions: the 6 faces, 12 edges and 8 corners of a cube.
        assert_eq!(groups.len(), 26, "{} groups", groups.len());
        let s = sphere(100, 7);
        assert_eq!(dedupe_by_down(&s).len(), 100);
    }
}
