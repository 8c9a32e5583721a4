//! The instability measure of paper Eq. 1–2.

use glam::{DMat3, DQuat, DVec3};
use std::collections::VecDeque;

/// `M_i = ‖H_i − H_{i−1}‖`: Frobenius norm of the difference of two 4×4 homogeneous poses.
/// The bottom rows are equal, so this is √(‖ΔR‖²_F + ‖Δt‖²).
pub fn pose_delta(r0: DQuat, t0: DVec3, r1: DQuat, t1: DVec3) -> f64 {
    let a = DMat3::from_quat(r0);
    let b = DMat3::from_quat(r1);
    let d = b - a;
    let fro = d.x_axis.length_squared() + d.y_axis.length_squared() + d.z_axis.length_squared();
    (fro + (t1 - t0).length_squared()).sqrt()
}

/// `U_i`: the mean of the last `L` values of `M`.
#[derive(Debug, Clone)]
pub struct InstabilityTracker {
    window: usize,
    values: VecDeque<f64>,
    sum: f64,
    last: Option<(DQuat, DVec3)>,
}

impl InstabilityTracker {
    /// A tracker averaging over `window` steps.
    pub fn new(window: usize) -> Self {
        Self {
            window,
            values: VecDeque::with_capacity(window + 1),
            sum: 0.0,
            last: None,
        }
    }

    /// Records the pose after a step.
    pub fn push(&mut self, r: DQuat, t: DVec3) {
        if let Some((r0, t0)) = self.last {
            let m = pose_delta(r0, t0, r, t);
            self.values.push_back(m);
            self.sum += m;
            if self.values.len() > self.window {
                if let Some(old) = self.values.pop_front() {
                    self.sum -= old;
                }
            }
        }
        self.last = Some((r, t));
    }

    /// `U_i`, once `L` values have been seen.
    pub fn value(&self) -> Option<f64> {
        if self.values.len() < self.window {
            return None;
        }
        // Recompute rather than trust the running sum, which drifts by rounding.
        Some(self.values.iter().sum::<f64>() / self.window as f64)
    }

    /// Cheap check on the running sum; confirm with `value`.
    pub fn maybe_below(&self, eps: f64) -> bool {
        self.values.len() >= self.window && self.sum < eps * self.window as f64 * 1.000001
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pure_translation_and_rotation() {
        let q = DQuat::IDENTITY;
        assert!((pose_delta(q, DVec3::ZERO, q, DVec3::new(3.0, 4.0, 0.0)) - 5.0).abs() < 1e-12);
        // ‖R(θ) − I‖_F = 2√2 sin(θ/2) for a rotation by θ about any axis.
        let th: f64 = 0.3;
        let d = pose_delta(q, DVec3::ZERO, DQuat::from_rotation_z(th), DVec3::ZERO);
        assert!((d - 2.0 * 2f64.sqrt() * (th / 2.0).sin()).abs() < 1e-12);
    }

    #[test]
    fn windowed_mean() {
        let mut t = InstabilityTracker::new(3);
        for i in 0..4 {
            t.push(DQuat::IDENTITY, DVec3::new(i as f64, 0.0, 0.0));
            if i < 3 {
                assert!(t.value().is_none());
            }
        }
        assert!((t.value().unwrap() - 1.0).abs() < 1e-12);
        for _ in 0..3 {
            t.push(DQuat::IDENTITY, DVec3::new(3.0, 0.0, 0.0));
        }
        assert_eq!(t.value().unwrap(), 0.0);
        assert!(t.maybe_below(1e-9));
    }
}
