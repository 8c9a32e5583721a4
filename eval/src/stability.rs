//! Object stability: how far a placed object turned and moved, summed step by step.

use glam::{DQuat, DVec3};

/// Sums the motion of one trial from its pose sequence and samples the running totals.
#[derive(Debug, Clone)]
pub struct Accumulator {
    last: Option<(DQuat, DVec3)>,
    /// Sum of the angles between consecutive orientations, radians.
    rotation: f64,
    /// Sum of the distances between consecutive positions, metres.
    translation: f64,
    steps: usize,
    sample_every: usize,
    /// Accumulated rotation in degrees after steps 0, `sample_every`, 2 `sample_every`, …
    curve: Vec<f32>,
}

/// Angle between two orientations, radians, in [0, π]. Written with atan2 rather than acos of
/// the quaternion dot product, which loses all precision for the tiny per-step angles.
pub fn angle_between(a: DQuat, b: DQuat) -> f64 {
    let d = b * a.inverse();
    let v = DVec3::new(d.x, d.y, d.z).length();
    2.0 * v.atan2(d.w.abs())
}

impl Accumulator {
    /// `sample_every`: steps between curve samples (at least 1).
    pub fn new(sample_every: usize) -> Self {
        Accumulator {
            last: None,
            rotation: 0.0,
            translation: 0.0,
            steps: 0,
            sample_every: sample_every.max(1),
            curve: Vec::new(),
        }
    }

    /// Records the pose of the next step (the first call gives the start).
    pub fn push(&mut self, rotation: DQuat, position: DVec3) {
        if let Some((r0, p0)) = self.last {
            self.rotation += angle_between(r0, rotation);
            self.translation += (position - p0).length();
            self.steps += 1;
        }
        self.last = Some((rotation, position));
        if self.steps.is_multiple_of(self.sample_every) {
            self.curve.push(self.rotation_deg() as f32);
        }
    }

    /// Rotation accumulated so far, degrees.
    pub fn rotation_deg(&self) -> f64 {
        self.rotation.to_degrees()
    }

    /// Translation accumulated so far, centimetres.
    pub fn translation_cm(&self) -> f64 {
        self.translation * 100.0
    }

    /// Steps pushed after the start.
    pub fn steps(&self) -> usize {
        self.steps
    }

    /// The rotation curve with `samples` points; a trial that stopped early at rest keeps its
    /// final value.
    pub fn curve(&self, samples: usize) -> Vec<f32> {
        let mut c = self.curve.clone();
        c.truncate(samples);
        let last = c.last().copied().unwrap_or(0.0);
        c.resize(samples, last);
        c
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn known_rotation_and_translation_sums() {
        let mut a = Accumulator::new(1);
        // Ten steps of 3° about z, then five of 2° back, with 1 cm moves along x then y.
        let mut q = DQuat::IDENTITY;
        let mut p = DVec3::ZERO;
        a.push(q, p);
        for _ in 0..10 {
            q = DQuat::from_rotation_z(3f64.to_radians()) * q;
            p += DVec3::new(0.01, 0.0, 0.0);
            a.push(q, p);
        }
        for _ in 0..5 {
            q = DQuat::from_rotation_z((-2f64).to_radians()) * q;
            p += DVec3::new(0.0, 0.01, 0.0);
            a.push(q, p);
        }
        // Back-and-forth motion adds up: 30° + 10°, 15 cm, though the net turn is 20°.
        assert!(
            (a.rotation_deg() - 40.0).abs() < 1e-9,
            "{}",
            a.rotation_deg()
        );
        assert!((a.translation_cm() - 15.0).abs() < 1e-9);
        assert_eq!(a.steps(), 15);
        let c = a.curve(20);
        assert_eq!(c.len(), 20);
        assert!((c[10] - 30.0).abs() < 1e-4);
        assert!((c[19] - 40.0).abs() < 1e-4, "padded with the final value");
    }

    #[test]
    fn tiny_steps_and_axis_changes_are_exact() {
        let mut a = Accumulator::new(100);
        let mut q = DQuat::IDENTITY;
        a.push(q, DVec3::ZERO);
        // 10,000 steps of 1e-4 rad about alternating axes: the sum is exactly 1 rad.
        for i in 0..10_000 {
            let axis = [DVec3::X, DVec3::Y, DVec3::Z][i % 3];
            q = DQuat::from_axis_angle(axis, 1e-4) * q;
            a.push(q, DVec3::ZERO);
        }
        assert!((a.rotation_deg() - 1f64.to_degrees()).abs() < 1e-6);
        assert_eq!(a.translation_cm(), 0.0);
        assert_eq!(a.curve(101).len(), 101);
        assert!((a.curve(101)[50] as f64 - 0.5f64.to_degrees()).abs() < 1e-3);
    }

    #[test]
    fn angle_of_opposite_quaternions_is_zero() {
        let q = DQuat::from_rotation_x(0.7);
        assert!(angle_between(q, -q) < 1e-12);
        assert!(
            (angle_between(DQuat::IDENTITY, DQuat::from_rotation_y(PI_2)) - PI_2).abs() < 1e-12
        );
    }

    const PI_2: f64 = std::f64::consts::FRAC_PI_2;
}
