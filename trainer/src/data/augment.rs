//! Augmentation of normalised clouds. Labels are per point, so every transform keeps them.

use glam::{DMat3, DQuat, DVec3};
use rand::Rng;
use serde::{Deserialize, Serialize};

use super::cloud::Cloud;

/// How training clouds are perturbed; the defaults are PointNet/DGCNN-style augmentation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AugmentConfig {
    /// Rotate by a uniformly random rotation (the network must not rely on the object frame).
    pub rotate: bool,
    /// Off-diagonal shear terms uniform in ±this.
    pub shear: f64,
    /// Per-point jitter: N(0, σ) clipped at ±`jitter_clip` (PointNet's jitter).
    pub jitter_sigma: f64,
    /// Jitter beyond ±this is clipped.
    pub jitter_clip: f64,
    /// Gaussian noise along one random direction per cloud (depth-like noise), σ.
    pub noise_sigma: f64,
    /// Up to this fraction of points is dropped and replaced by copies of kept points.
    pub max_dropout: f64,
}

impl Default for AugmentConfig {
    fn default() -> Self {
        AugmentConfig {
            rotate: true,
            shear: 0.1,
            jitter_sigma: 0.01,
            jitter_clip: 0.05,
            noise_sigma: 0.01,
            max_dropout: 0.2,
        }
    }
}

impl AugmentConfig {
    /// No augmentation at all (validation, benchmarks).
    pub fn none() -> Self {
        AugmentConfig {
            rotate: false,
            shear: 0.0,
            jitter_sigma: 0.0,
            jitter_clip: 0.0,
            noise_sigma: 0.0,
            max_dropout: 0.0,
        }
    }
}

fn random_rotation(rng: &mut impl Rng) -> DQuat {
    // Shoemake's uniform quaternion.
    let (u1, u2, u3): (f64, f64, f64) = (rng.gen(), rng.gen(), rng.gen());
    let tau = std::f64::consts::TAU;
    let (a, b) = ((1.0 - u1).sqrt(), u1.sqrt());
    DQuat::from_xyzw(
        a * (tau * u2).sin(),
        a * (tau * u2).cos(),
        b * (tau * u3).sin(),
        b * (tau * u3).cos(),
    )
    .normalize()
}

/// A standard normal sample (Box–Muller).
pub fn gaussian(rng: &mut impl Rng) -> f64 {
    let u1: f64 = 1.0 - rng.gen::<f64>();
    let u2: f64 = rng.gen();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// Applies the configured transforms, in place. `cloud` is already normalised. Returns the
/// linear part (rotation and shear) applied to every point, for what moves with the cloud.
pub fn augment(cloud: &mut Cloud, cfg: &AugmentConfig, rng: &mut impl Rng) -> DMat3 {
    let n = cloud.len();
    if n == 0 {
        return DMat3::IDENTITY;
    }
    let mut m = DMat3::IDENTITY;
    if cfg.shear > 0.0 {
        let mut s = DMat3::IDENTITY.to_cols_array();
        for (i, v) in s.iter_mut().enumerate() {
            if i % 4 != 0 {
                *v = rng.gen_range(-cfg.shear..=cfg.shear);
            }
        }
        m = DMat3::from_cols_array(&s);
    }
    if cfg.rotate {
        m = DMat3::from_quat(random_rotation(rng)) * m;
    }
    let noise_dir = if cfg.noise_sigma > 0.0 {
        super::synth_view::random_direction(rng)
    } else {
        DVec3::ZERO
    };
    for p in cloud.points.iter_mut() {
        let mut v = m * DVec3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
        if cfg.jitter_sigma > 0.0 {
            for a in 0..3 {
                v[a] += (cfg.jitter_sigma * gaussian(rng)).clamp(-cfg.jitter_clip, cfg.jitter_clip);
            }
        }
        if cfg.noise_sigma > 0.0 {
            v += noise_dir * (cfg.noise_sigma * gaussian(rng));
        }
        *p = [v.x as f32, v.y as f32, v.z as f32];
    }
    if cfg.max_dropout > 0.0 {
        let ratio = rng.gen_range(0.0..cfg.max_dropout);
        let dropped: Vec<usize> = (0..n).filter(|_| rng.gen::<f64>() < ratio).collect();
        if dropped.len() < n {
            let kept: Vec<usize> = {
                let mut is_dropped = vec![false; n];
                for &i in &dropped {
                    is_dropped[i] = true;
                }
                (0..n).filter(|&i| !is_dropped[i]).collect()
            };
            for &i in &dropped {
                let j = kept[rng.gen_range(0..kept.len())];
                cloud.points[i] = cloud.points[j];
                cloud.stable[i] = cloud.stable[j];
                cloud.instance[i] = cloud.instance[j];
            }
        }
    }
    m
}
