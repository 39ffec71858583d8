//! The body state estimator of the hardware backends: base linear velocity and base height from
//! leg kinematics and the IMU, in a linear Kalman filter as the MIT Cheetah and legged_control
//! estimators do (Bledt et al. 2018; legged_control's `LinearKalmanFilter`).
//!
//! # Model
//!
//! State (world frame, 18): base position `p`, base velocity `v`, the four foot positions `f_i`.
//! Orientation is not estimated: the IMU's quaternion is trusted, as in both references.
//!
//! * Prediction: `p += v dt`, `v += a dt` with `a = R a_imu − g` (the accelerometer's specific
//!   force rotated to the world, gravity removed); feet stay where they are. Process noise on
//!   a swinging foot is inflated so it follows the kinematics instead.
//! * Measurements (28), per foot: the base-to-foot vector `p − f_i = −R r_i` (`r_i` the foot in
//!   the base frame from forward kinematics), the foot-relative base velocity
//!   `v = −R (ω × r_i + J_i q̇_i)` (a stance foot does not move), and the foot height
//!   `f_i,z = foot radius` (the ground the foot stands on). A swinging foot's measurement noise
//!   is inflated so only stance feet inform `p` and `v`.
//!
//! Contact comes from the caller: the robot's foot-force contacts, or a gait's phase.
//!
//! # Outputs
//!
//! Base velocity in the world, base and heading frames, and the base height above the stance
//! feet (`p_z` minus the mean stance-foot height, plus the foot radius): on flat ground the height
//! above the terrain, on rough ground the height above where the feet stand.
//!
//! Fixed-size nalgebra matrices throughout: no allocation per update.

use dribble_hal::{ImuSample, LowState, RobotSpec};
use nalgebra::{Matrix3, SMatrix, SVector, Vector3};

const N: usize = 18;
const M: usize = 28;
/// Standard gravity, m/s².
const GRAVITY_M_S2: f64 = 9.81;

/// Noise levels (standard deviations; process noise per √s).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BodyEstimatorConfig {
    /// Base position process noise, m/√s.
    pub process_position_m: f64,
    /// Base velocity process noise (accelerometer), m/s/√s.
    pub process_velocity_m_s: f64,
    /// Stance-foot position process noise (slip), m/√s.
    pub process_foot_m: f64,
    /// Kinematic base-to-foot vector noise, m.
    pub kinematic_position_m: f64,
    /// Kinematic base velocity noise, m/s.
    pub kinematic_velocity_m_s: f64,
    /// Stance-foot height noise, m.
    pub foot_height_m: f64,
    /// Factor on the noise of a swinging foot (its states and measurements).
    pub swing_inflation: f64,
    /// A stance foot whose velocity innovation exceeds this chi-square quantile (3 dof) is
    /// treated as slipping for that update: its velocity measurement is not used.
    pub slip_gate_probability: f64,
}

impl Default for BodyEstimatorConfig {
    fn default() -> Self {
        Self {
            process_position_m: 0.02,
            process_velocity_m_s: 0.02,
            process_foot_m: 0.01,
            kinematic_position_m: 0.005,
            kinematic_velocity_m_s: 0.2,
            foot_height_m: 0.01,
            swing_inflation: 1e3,
            slip_gate_probability: 0.999,
        }
    }
}

/// What the estimator gives the skills and the ball filter.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct BodyEstimate {
    /// Base linear velocity, world frame, m/s.
    pub velocity_world_m_s: [f64; 3],
    /// Base linear velocity, base frame, m/s.
    pub velocity_base_m_s: [f64; 3],
    /// Planar velocity in the heading frame (x forward, y left), m/s.
    pub velocity_heading_m_s: [f64; 2],
    /// Base height above the stance feet's ground, m.
    pub base_height_m: f64,
    /// Base position in the estimator's world frame (origin under the start pose), m.
    pub position_m: [f64; 3],
}

/// The filter (see the module docs).
pub struct BodyEstimator {
    spec: &'static RobotSpec,
    config: BodyEstimatorConfig,
    x: SVector<f64, N>,
    p: SMatrix<f64, N, N>,
    last_stamp_ns: Option<u64>,
    estimate: BodyEstimate,
    slip_gate: f64,
    slips: u64,
}

/// Rotation matrix of a unit quaternion (w, x, y, z).
fn rotation(q: [f64; 4]) -> Matrix3<f64> {
    let [w, x, y, z] = q;
    Matrix3::new(
        1.0 - 2.0 * (y * y + z * z),
        2.0 * (x * y - w * z),
        2.0 * (x * z + w * y),
        2.0 * (x * y + w * z),
        1.0 - 2.0 * (x * x + z * z),
        2.0 * (y * z - w * x),
        2.0 * (x * z - w * y),
        2.0 * (y * z + w * x),
        1.0 - 2.0 * (x * x + y * y),
    )
}

/// Foot centre of `leg` (SDK order FR, FL, RR, RL) in the base frame at joint angles `q`
/// (hip, thigh, calf): hip about x at the hip origin, thigh about y after the hip offset, calf
/// about y, both links along −z at zero angles.
pub fn foot_position_base(spec: &RobotSpec, leg: usize, q: [f64; 3]) -> [f64; 3] {
    // Legs in SDK order alternate right, left.
    let side = if leg.is_multiple_of(2) { -1.0 } else { 1.0 };
    let (l1, l2) = (spec.thigh_length_m, spec.calf_length_m);
    let x = -l1 * q[1].sin() - l2 * (q[1] + q[2]).sin();
    let z = -l1 * q[1].cos() - l2 * (q[1] + q[2]).cos();
    let y = side * spec.thigh_offset_y_m;
    let (s, c) = q[0].sin_cos();
    let h = spec.hip_origin_m[leg];
    [h[0] + x, h[1] + y * c - z * s, h[2] + y * s + z * c]
}

/// The foot's velocity in the base frame from the joint velocities (central differences of
/// [`foot_position_base`]).
fn foot_velocity_base(spec: &RobotSpec, leg: usize, q: [f64; 3], dq: [f64; 3]) -> Vector3<f64> {
    const H: f64 = 1e-6;
    let mut v = Vector3::zeros();
    for k in 0..3 {
        let (mut a, mut b) = (q, q);
        a[k] += H;
        b[k] -= H;
        let (pa, pb) = (
            foot_position_base(spec, leg, a),
            foot_position_base(spec, leg, b),
        );
        v += Vector3::new(pa[0] - pb[0], pa[1] - pb[1], pa[2] - pb[2]) * (dq[k] / (2.0 * H));
    }
    v
}

fn leg_joints(values: &[f64; 12], leg: usize) -> [f64; 3] {
    [values[3 * leg], values[3 * leg + 1], values[3 * leg + 2]]
}

impl BodyEstimator {
    /// A filter for `spec`'s legs.
    pub fn new(spec: &'static RobotSpec, config: BodyEstimatorConfig) -> Self {
        Self {
            spec,
            config,
            x: SVector::zeros(),
            p: SMatrix::identity(),
            last_stamp_ns: None,
            estimate: BodyEstimate::default(),
            slip_gate: crate::chi_square::chi_square_quantile(3, config.slip_gate_probability)
                .unwrap_or(f64::INFINITY),
            slips: 0,
        }
    }

    /// Stance-foot velocity measurements rejected as slips so far.
    pub fn slips(&self) -> u64 {
        self.slips
    }

    /// The latest estimate.
    pub fn estimate(&self) -> BodyEstimate {
        self.estimate
    }

    /// Feet in the base frame (rows) at `state`.
    fn feet_base(&self, state: &LowState) -> [Vector3<f64>; 4] {
        core::array::from_fn(|leg| {
            Vector3::from(foot_position_base(
                self.spec,
                leg,
                leg_joints(&state.joint_position_rad, leg),
            ))
        })
    }

    /// Start at rest with the base above the feet as the kinematics place it.
    fn initialise(&mut self, state: &LowState, r: &Matrix3<f64>) {
        let feet = self.feet_base(state);
        let height = -feet.iter().map(|f| (r * f).z).sum::<f64>() / 4.0 + self.spec.foot_radius_m;
        self.x = SVector::zeros();
        self.x[2] = height;
        for (leg, f) in feet.iter().enumerate() {
            let world = Vector3::new(0.0, 0.0, height) + r * f;
            self.x.fixed_rows_mut::<3>(6 + 3 * leg).copy_from(&world);
        }
        self.p = SMatrix::identity() * 1e-2;
    }

    /// Fuse one state; `contacts` says which feet stand (FR, FL, RR, RL). A state with the
    /// stamp of the previous one changes nothing.
    pub fn update(&mut self, state: &LowState, contacts: [bool; 4]) -> BodyEstimate {
        let r = rotation(state.imu.quaternion_wxyz);
        let Some(last) = self.last_stamp_ns else {
            self.initialise(state, &r);
            self.last_stamp_ns = Some(state.stamp_ns);
            self.estimate = self.output(&state.imu, &r, contacts);
            return self.estimate;
        };
        if state.stamp_ns <= last {
            return self.estimate;
        }
        let dt = ((state.stamp_ns - last) as f64 * 1e-9).min(0.02);
        self.last_stamp_ns = Some(state.stamp_ns);
        self.predict(state, &r, dt, contacts);
        self.correct(state, &r, contacts);
        self.estimate = self.output(&state.imu, &r, contacts);
        self.estimate
    }

    fn predict(&mut self, state: &LowState, r: &Matrix3<f64>, dt: f64, contacts: [bool; 4]) {
        let a = r * Vector3::from(state.imu.accel_m_s2) - Vector3::new(0.0, 0.0, GRAVITY_M_S2);
        let mut f = SMatrix::<f64, N, N>::identity();
        f.fixed_view_mut::<3, 3>(0, 3)
            .copy_from(&(Matrix3::identity() * dt));
        self.x = f * self.x;
        for k in 0..3 {
            self.x[3 + k] += a[k] * dt;
        }
        let c = &self.config;
        let mut q = SMatrix::<f64, N, N>::zeros();
        for k in 0..3 {
            q[(k, k)] = c.process_position_m.powi(2) * dt;
            q[(3 + k, 3 + k)] = c.process_velocity_m_s.powi(2) * dt;
        }
        for (leg, &stance) in contacts.iter().enumerate() {
            let inflate = if stance { 1.0 } else { c.swing_inflation };
            for k in 0..3 {
                let i = 6 + 3 * leg + k;
                q[(i, i)] = c.process_foot_m.powi(2) * dt * inflate;
            }
        }
        self.p = f * self.p * f.transpose() + q;
    }

    fn correct(&mut self, state: &LowState, r: &Matrix3<f64>, contacts: [bool; 4]) {
        let c = self.config;
        let omega = Vector3::from(state.imu.gyro_rad_s);
        let feet = self.feet_base(state);
        let mut y = SVector::<f64, M>::zeros();
        let mut h = SMatrix::<f64, M, N>::zeros();
        let mut noise = SVector::<f64, M>::zeros();
        let v = self.x.fixed_rows::<3>(3).into_owned();
        let p_vv = self.p.fixed_view::<3, 3>(3, 3).into_owned();
        for leg in 0..4 {
            let inflate = if contacts[leg] {
                1.0
            } else {
                c.swing_inflation
            };
            let rel = feet[leg];
            let foot_v = foot_velocity_base(
                self.spec,
                leg,
                leg_joints(&state.joint_position_rad, leg),
                leg_joints(&state.joint_velocity_rad_s, leg),
            );
            let v_leg = -(r * (omega.cross(&rel) + foot_v));
            let nu = v_leg - v;
            let s_leg = p_vv + Matrix3::identity() * c.kinematic_velocity_m_s.powi(2);
            let slipping = contacts[leg]
                && s_leg
                    .try_inverse()
                    .is_some_and(|s_inv| (nu.transpose() * s_inv * nu)[0] > self.slip_gate);
            if slipping {
                self.slips += 1;
            }
            let inflate_v = if slipping { c.swing_inflation } else { inflate };
            y.fixed_rows_mut::<3>(3 * leg).copy_from(&(-(r * rel)));
            y.fixed_rows_mut::<3>(12 + 3 * leg).copy_from(&v_leg);
            y[24 + leg] = self.spec.foot_radius_m;
            for k in 0..3 {
                h[(3 * leg + k, k)] = 1.0;
                h[(3 * leg + k, 6 + 3 * leg + k)] = -1.0;
                h[(12 + 3 * leg + k, 3 + k)] = 1.0;
                noise[3 * leg + k] = c.kinematic_position_m.powi(2) * inflate;
                noise[12 + 3 * leg + k] = c.kinematic_velocity_m_s.powi(2) * inflate_v;
            }
            h[(24 + leg, 6 + 3 * leg + 2)] = 1.0;
            noise[24 + leg] = c.foot_height_m.powi(2) * inflate;
        }
        let s = h * self.p * h.transpose() + SMatrix::<f64, M, M>::from_diagonal(&noise);
        let Some(chol) = s.cholesky() else { return };
        let innovation = y - h * self.x;
        // K = P Hᵀ S⁻¹ = (S⁻¹ H P)ᵀ, both P and S symmetric.
        let k = chol.solve(&(h * self.p)).transpose();
        self.x += k * innovation;
        let i_kh = SMatrix::<f64, N, N>::identity() - k * h;
        self.p = i_kh * self.p;
        self.p = (self.p + self.p.transpose()) * 0.5;
    }

    fn output(&self, imu: &ImuSample, r: &Matrix3<f64>, contacts: [bool; 4]) -> BodyEstimate {
        let v = self.x.fixed_rows::<3>(3).into_owned();
        let vb = r.transpose() * v;
        let [_, _, yaw] = imu.roll_pitch_yaw();
        let (s, cy) = yaw.sin_cos();
        let (mut sum, mut n) = (0.0, 0);
        for (leg, &stance) in contacts.iter().enumerate() {
            if stance {
                sum += self.x[6 + 3 * leg + 2];
                n += 1;
            }
        }
        let ground = if n > 0 {
            sum / f64::from(n)
        } else {
            self.spec.foot_radius_m
        };
        BodyEstimate {
            velocity_world_m_s: [v.x, v.y, v.z],
            velocity_base_m_s: [vb.x, vb.y, vb.z],
            velocity_heading_m_s: [cy * v.x + s * v.y, -s * v.x + cy * v.y],
            base_height_m: self.x[2] - ground + self.spec.foot_radius_m,
            position_m: [self.x[0], self.x[1], self.x[2]],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dribble_hal::robot::GO2;

    #[test]
    fn straight_legs_hang_below_the_hips() {
        let f = foot_position_base(&GO2, 1, [0.0; 3]);
        let h = GO2.hip_origin_m[1];
        let expect = [h[0], h[1] + GO2.thigh_offset_y_m, h[2] - 0.426];
        for k in 0..3 {
            assert!((f[k] - expect[k]).abs() < 1e-12, "{f:?} vs {expect:?}");
        }
        // Right legs mirror: FR's thigh offset is to the right.
        assert!(foot_position_base(&GO2, 0, [0.0; 3])[1] < GO2.hip_origin_m[0][1]);
        // A positive thigh angle swings the foot backwards.
        assert!(foot_position_base(&GO2, 0, [0.0, 0.8, -0.5])[0] < GO2.hip_origin_m[0][0]);
    }

    #[test]
    fn a_still_robot_stays_still() {
        let mut state = LowState::zeroed(0);
        state.joint_position_rad = GO2.default_position_rad;
        let mut est = BodyEstimator::new(&GO2, BodyEstimatorConfig::default());
        let first = est.update(&state, [true; 4]);
        for k in 1..500 {
            state.stamp_ns = k * 2_000_000;
            est.update(&state, [true; 4]);
        }
        let e = est.estimate();
        assert!(e.velocity_world_m_s.iter().all(|v| v.abs() < 1e-3), "{e:?}");
        assert!(
            (e.base_height_m - first.base_height_m).abs() < 1e-3,
            "{e:?}"
        );
        assert!(e.base_height_m > 0.25 && e.base_height_m < 0.4, "{e:?}");
    }
}
