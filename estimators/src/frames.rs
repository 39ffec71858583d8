//! Rotations and planar poses shared by the range models, the odometry and the output
//! transform, so every caller composes attitude the same way.
//!
//! Conventions: the base frame is x forward, y left, z up; attitude is roll, pitch, yaw in the
//! ZYX convention of [`dribble_hal::ImuSample::roll_pitch_yaw`], i.e.
//! `R_world_from_base = Rz(yaw) · Ry(pitch) · Rx(roll)`.

use nalgebra::{Matrix3, Vector3};

/// `Rz(yaw) · Ry(pitch) · Rx(roll)`: base-frame vectors to a frame rotated by that attitude
/// (the gravity-aligned "level" frame when `yaw_rad` is 0, the odometry frame otherwise).
pub fn rotation_from_roll_pitch_yaw(roll_rad: f64, pitch_rad: f64, yaw_rad: f64) -> Matrix3<f64> {
    let (sr, cr) = roll_rad.sin_cos();
    let (sp, cp) = pitch_rad.sin_cos();
    let (sy, cy) = yaw_rad.sin_cos();
    Matrix3::new(
        cy * cp,
        cy * sp * sr - sy * cr,
        cy * sp * cr + sy * sr,
        sy * cp,
        sy * sp * sr + cy * cr,
        sy * sp * cr - cy * sr,
        -sp,
        cp * sr,
        cp * cr,
    )
}

/// Height of a base-frame point above the base origin, measured along gravity, and its
/// derivatives with respect to roll and pitch (for propagating attitude noise).
pub fn level_height_m(
    point_base_m: &Vector3<f64>,
    roll_rad: f64,
    pitch_rad: f64,
) -> (f64, [f64; 2]) {
    let (sr, cr) = roll_rad.sin_cos();
    let (sp, cp) = pitch_rad.sin_cos();
    let [x, y, z] = [point_base_m.x, point_base_m.y, point_base_m.z];
    let height = -sp * x + cp * sr * y + cp * cr * z;
    let d_roll = cp * cr * y - cp * sr * z;
    let d_pitch = -cp * x - sp * sr * y - sp * cr * z;
    (height, [d_roll, d_pitch])
}

/// `a` wrapped into (−π, π].
pub fn wrap_angle_rad(a: f64) -> f64 {
    let wrapped =
        (a + core::f64::consts::PI).rem_euclid(core::f64::consts::TAU) - core::f64::consts::PI;
    if wrapped <= -core::f64::consts::PI {
        wrapped + core::f64::consts::TAU
    } else {
        wrapped
    }
}

/// The robot's planar pose in the odometry frame: where the base origin's ground projection is
/// and which way it faces. The odometry frame is gravity-aligned, its origin on the ground where
/// the estimator started, so a ball resting on flat ground has z = its radius.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PlanarPose {
    /// Position of the base origin's ground projection, m.
    pub x_m: f64,
    /// Position of the base origin's ground projection, m.
    pub y_m: f64,
    /// Heading, rad.
    pub yaw_rad: f64,
}

#[cfg(test)]
mod tests {
    use super::*;
    use dribble_hal::ImuSample;

    #[test]
    fn rotation_matches_the_hal_quaternion_convention() {
        // A quaternion built as qz(yaw) * qy(pitch) * qx(roll) must give back those angles and
        // rotate vectors like the matrix.
        let (roll, pitch, yaw) = (0.1_f64, -0.2_f64, 2.5_f64);
        let qx = [(roll / 2.0).cos(), (roll / 2.0).sin(), 0.0, 0.0];
        let qy = [(pitch / 2.0).cos(), 0.0, (pitch / 2.0).sin(), 0.0];
        let qz = [(yaw / 2.0).cos(), 0.0, 0.0, (yaw / 2.0).sin()];
        let mul = |a: [f64; 4], b: [f64; 4]| {
            [
                a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
                a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
                a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
                a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
            ]
        };
        let q = mul(qz, mul(qy, qx));
        let imu = ImuSample {
            quaternion_wxyz: q,
            ..ImuSample::LEVEL
        };
        let rpy = imu.roll_pitch_yaw();
        assert!((rpy[0] - roll).abs() < 1e-12 && (rpy[1] - pitch).abs() < 1e-12);
        assert!((rpy[2] - yaw).abs() < 1e-12);
        // Projected gravity is R^T (0, 0, -1): the negated third row of R.
        let r = rotation_from_roll_pitch_yaw(roll, pitch, yaw);
        let g = imu.projected_gravity();
        for k in 0..3 {
            assert!((g[k] + r[(2, k)]).abs() < 1e-12);
        }
        let p = Vector3::new(0.3, -0.2, 0.5);
        let (h, _) = level_height_m(&p, roll, pitch);
        assert!((h - (r * p).z).abs() < 1e-12);
    }

    #[test]
    fn level_height_derivatives_match_differences() {
        let p = Vector3::new(1.2, -0.4, -0.3);
        let (roll, pitch) = (0.05, -0.08);
        let (_, d) = level_height_m(&p, roll, pitch);
        let e = 1e-6;
        let dr = (level_height_m(&p, roll + e, pitch).0 - level_height_m(&p, roll - e, pitch).0)
            / (2.0 * e);
        let dp = (level_height_m(&p, roll, pitch + e).0 - level_height_m(&p, roll, pitch - e).0)
            / (2.0 * e);
        assert!((d[0] - dr).abs() < 1e-8 && (d[1] - dp).abs() < 1e-8);
    }

    #[test]
    fn wrap_angle_stays_in_range() {
        assert_eq!(wrap_angle_rad(0.5), 0.5);
        assert!(
            (wrap_angle_rad(3.0 * core::f64::consts::PI) - core::f64::consts::PI).abs() < 1e-12
        );
        assert!((wrap_angle_rad(-3.5) - (-3.5 + core::f64::consts::TAU)).abs() < 1e-12);
    }
}
