//! The PD stage run every IO period, the gain ramp and the native skills.
//!
//! Whatever a skill asks, the command written to the motors respects, at the measured state:
//! - joint position targets inside the robot's limits ([`RobotSpec::position_min_rad`] /
//!   [`RobotSpec::position_max_rad`]);
//! - the per-joint torque bound `|kp·(q_des − q) + kd·(dq_des − dq)| ≤ torque_limit_nm`, met by
//!   moving `q_des` toward `q` (and, only when the position limits leave no room, by a velocity
//!   target that cancels the excess damping torque).
//!
//! Gains change by ramping ([`GainRamp`]), never by a step, so a skill switch (kp 20 / kd 0.5
//! to kp 40 / kd 1.0) cannot kick the legs. Native skills ([`damping_command`],
//! [`StandUp`]) need no model file.

use dribble_hal::{JOINT_COUNT, JointArray, LowCommand, LowState, RobotSpec};
use serde::{Deserialize, Serialize};

/// PD gains shared by every joint, as skills declare them.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Gains {
    /// Position gain, N·m/rad.
    pub kp_nm_rad: f64,
    /// Velocity gain, N·m·s/rad.
    pub kd_nm_s_rad: f64,
}

impl Gains {
    /// Zero gains: no torque.
    pub const ZERO: Self = Self {
        kp_nm_rad: 0.0,
        kd_nm_s_rad: 0.0,
    };
    /// Damping mode: no position gain, 2 N·m·s/rad of damping. At 2 rad/s of joint speed (a
    /// Go2 sagging to the ground) that is 4 N·m per joint, enough to slow the fall, far from
    /// the 23.7 N·m bound; faster motion saturates at the torque bound.
    pub const DAMPING: Self = Self {
        kp_nm_rad: 0.0,
        kd_nm_s_rad: 2.0,
    };
    /// Stand-up: kp 40 N·m/rad, kd 1 N·m·s/rad (the rough-terrain locomotion gains).
    pub const STAND_UP: Self = Self {
        kp_nm_rad: 40.0,
        kd_nm_s_rad: 1.0,
    };
}

/// Build the motor command for `target_rad` with `gains` at the measured `state`, clamped to
/// the position limits and bounded in torque (see the module docs). A non-finite target holds
/// the measured position (clamped); a joint with a non-finite measurement gets zero gains.
/// Allocation-free.
pub fn bounded_command(
    spec: &RobotSpec,
    state: &LowState,
    target_rad: &JointArray,
    gains: Gains,
) -> LowCommand {
    let joints: [(f64, f64, f64, f64, f64); JOINT_COUNT] = core::array::from_fn(|i| {
        bound_joint(
            state.joint_position_rad[i],
            state.joint_velocity_rad_s[i],
            target_rad[i],
            gains,
            JointBounds {
                min_rad: spec.position_min_rad[i],
                max_rad: spec.position_max_rad[i],
                torque_nm: spec.torque_limit_nm[i],
                fallback_rad: spec.default_position_rad[i],
            },
        )
    });
    LowCommand {
        position_rad: core::array::from_fn(|i| joints[i].0),
        velocity_rad_s: core::array::from_fn(|i| joints[i].1),
        torque_ff_nm: core::array::from_fn(|i| joints[i].2),
        kp_nm_rad: core::array::from_fn(|i| joints[i].3),
        kd_nm_s_rad: core::array::from_fn(|i| joints[i].4),
    }
}

/// One joint's limits for [`bound_joint`].
#[derive(Clone, Copy)]
struct JointBounds {
    min_rad: f64,
    max_rad: f64,
    torque_nm: f64,
    /// The position target sent when neither the measurement nor the target is finite (the
    /// default pose: inside the limits, and irrelevant under the zero gains sent with it).
    fallback_rad: f64,
}

/// One joint of [`bounded_command`]: (q_des, dq_des, tau_ff, kp, kd), every one finite.
fn bound_joint(
    q: f64,
    dq: f64,
    target: f64,
    gains: Gains,
    bounds: JointBounds,
) -> (f64, f64, f64, f64, f64) {
    let JointBounds {
        min_rad: min,
        max_rad: max,
        torque_nm: limit,
        fallback_rad,
    } = bounds;
    let (kp, kd) = (gains.kp_nm_rad.max(0.0), gains.kd_nm_s_rad.max(0.0));
    if !(q.is_finite() && dq.is_finite() && kp.is_finite() && kd.is_finite()) {
        // Limp joint: no gains, and a finite target inside the limits (NaN never reaches the
        // wire, whatever was measured).
        let q_des = [q, target, fallback_rad]
            .into_iter()
            .find(|v| v.is_finite())
            .unwrap_or(fallback_rad);
        return (q_des.clamp(min, max), 0.0, 0.0, 0.0, 0.0);
    }
    let target = if target.is_finite() {
        target
    } else {
        q.clamp(min, max)
    };
    // Admissible q_des: the position limits, intersected with the torque interval
    // kp·(q_des − q) − kd·dq ∈ [−limit, limit] when they overlap.
    let (mut lo, mut hi) = (min, max);
    if kp > 0.0 {
        let torque_lo = q + (kd * dq - limit) / kp;
        let torque_hi = q + (kd * dq + limit) / kp;
        if torque_lo <= hi && torque_hi >= lo {
            lo = lo.max(torque_lo);
            hi = hi.min(torque_hi);
        } else {
            // No overlap: stay at the position limit nearest the torque interval; the
            // velocity target below removes the remaining excess.
            let edge = if torque_hi < lo { lo } else { hi };
            lo = edge;
            hi = edge;
        }
    }
    let q_des = target.clamp(lo, hi);
    let torque = kp * (q_des - q) - kd * dq;
    let bounded = torque.clamp(-limit, limit);
    if bounded == torque {
        (q_des, 0.0, 0.0, kp, kd)
    } else if kd > 0.0 {
        // kp (q_des − q) + kd (dq_des − dq) = bounded.
        (q_des, dq + (bounded - kp * (q_des - q)) / kd, 0.0, kp, kd)
    } else {
        (q_des, 0.0, bounded - torque, kp, kd)
    }
}

/// The damping command: kp 0, kd [`Gains::DAMPING`], torque-bounded at `state`.
pub fn damping_command(spec: &RobotSpec, state: &LowState) -> LowCommand {
    bounded_command(spec, state, &state.joint_position_rad, Gains::DAMPING)
}

/// Linear gain ramp: on a change of gains the commanded gains move from where they are to the
/// new ones over a fixed time, so the torque changes by at most
/// `(|Δkp|·|q_des − q| + |Δkd|·|dq|) · period / ramp_time` per period.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GainRamp {
    from: Gains,
    to: Gains,
    start_ns: u64,
    duration_ns: u64,
}

impl GainRamp {
    /// A ramp settled at `gains`, ramping over `duration_ns` on each later change.
    pub const fn new(gains: Gains, duration_ns: u64) -> Self {
        Self {
            from: gains,
            to: gains,
            start_ns: 0,
            duration_ns,
        }
    }

    /// Start ramping toward `gains` at `now_ns` (from the gains at `now_ns`). Asking for the
    /// gains already targeted changes nothing.
    pub fn retarget(&mut self, now_ns: u64, gains: Gains) {
        if gains != self.to {
            self.from = self.at(now_ns);
            self.to = gains;
            self.start_ns = now_ns;
        }
    }

    /// Jump to `gains` at once (entering damping or passive: safety does not wait).
    pub fn set(&mut self, gains: Gains) {
        self.from = gains;
        self.to = gains;
    }

    /// The gains to command at `now_ns`.
    pub fn at(&self, now_ns: u64) -> Gains {
        let elapsed_ns = now_ns.saturating_sub(self.start_ns);
        if self.duration_ns == 0 || elapsed_ns >= self.duration_ns {
            return self.to;
        }
        let s = elapsed_ns as f64 / self.duration_ns as f64;
        Gains {
            kp_nm_rad: self.from.kp_nm_rad + (self.to.kp_nm_rad - self.from.kp_nm_rad) * s,
            kd_nm_s_rad: self.from.kd_nm_s_rad + (self.to.kd_nm_s_rad - self.from.kd_nm_s_rad) * s,
        }
    }

    /// The gains the ramp is heading to.
    pub fn target(&self) -> Gains {
        self.to
    }
}

/// The native stand-up skill: interpolate linearly from the pose at start to the default pose.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StandUp {
    start_rad: JointArray,
    goal_rad: JointArray,
    start_ns: u64,
    duration_ns: u64,
}

impl StandUp {
    /// Start standing up at `now_ns` from `state` to the robot's default pose over
    /// `duration_ns`. Non-finite measured joints start at the default pose.
    pub fn start(spec: &RobotSpec, state: &LowState, now_ns: u64, duration_ns: u64) -> Self {
        let start_rad = core::array::from_fn(|i| {
            let q = state.joint_position_rad[i];
            if q.is_finite() {
                q
            } else {
                spec.default_position_rad[i]
            }
        });
        Self {
            start_rad,
            goal_rad: spec.default_position_rad,
            start_ns: now_ns,
            duration_ns,
        }
    }

    /// Fraction done at `now_ns`, in [0, 1].
    pub fn progress(&self, now_ns: u64) -> f64 {
        if self.duration_ns == 0 {
            return 1.0;
        }
        (now_ns.saturating_sub(self.start_ns) as f64 / self.duration_ns as f64).min(1.0)
    }

    /// The joint targets at `now_ns`, rad.
    pub fn target_rad(&self, now_ns: u64) -> JointArray {
        let s = self.progress(now_ns);
        core::array::from_fn(|i| self.start_rad[i] + (self.goal_rad[i] - self.start_rad[i]) * s)
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use dribble_hal::robot::GO2;

    fn state_at(q: JointArray, dq: JointArray) -> LowState {
        LowState {
            joint_position_rad: q,
            joint_velocity_rad_s: dq,
            ..LowState::zeroed(0)
        }
    }

    /// Assert `cmd` keeps every joint target inside the limits and every torque at `state`
    /// within the bound (shared with the supervisor's tests).
    pub(crate) fn assert_within_bounds(spec: &RobotSpec, state: &LowState, cmd: &LowCommand) {
        let tau = cmd.torque_at(&state.joint_position_rad, &state.joint_velocity_rad_s);
        for (i, (&q_des, &t)) in cmd.position_rad.iter().zip(&tau).enumerate() {
            assert!(q_des.is_finite() && t.is_finite(), "joint {i}: {cmd:?}");
            assert!(
                q_des >= spec.position_min_rad[i] && q_des <= spec.position_max_rad[i],
                "joint {i}: q_des {q_des} outside limits"
            );
            assert!(
                t.abs() <= spec.torque_limit_nm[i] + 1e-9,
                "joint {i}: torque {t} beyond {}",
                spec.torque_limit_nm[i]
            );
        }
    }

    #[test]
    fn wild_actions_never_leave_the_limits_or_the_torque_bound() {
        let spec = &GO2;
        let wild = [
            1e6,
            -1e6,
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            3.0,
            -3.0,
            100.0,
            -100.0,
            0.0,
            f64::MAX,
            f64::MIN,
        ];
        let speeds = [0.0, 30.0, -30.0, 5.0];
        for &dq in &speeds {
            for shift in 0..JOINT_COUNT {
                let target: JointArray = core::array::from_fn(|i| wild[(i + shift) % JOINT_COUNT]);
                let state = state_at(spec.default_position_rad, [dq; JOINT_COUNT]);
                for gains in [
                    Gains {
                        kp_nm_rad: 20.0,
                        kd_nm_s_rad: 0.5,
                    },
                    Gains::STAND_UP,
                    Gains::DAMPING,
                    Gains {
                        kp_nm_rad: 1e4,
                        kd_nm_s_rad: 0.0,
                    },
                ] {
                    let cmd = bounded_command(spec, &state, &target, gains);
                    assert_within_bounds(spec, &state, &cmd);
                }
            }
        }
        // A huge target at rest: q_des moves only as far as the torque bound allows.
        let state = state_at(spec.default_position_rad, [0.0; JOINT_COUNT]);
        let cmd = bounded_command(spec, &state, &[1e6; JOINT_COUNT], Gains::STAND_UP);
        // FR hip: limit 1.0472, default −0.1; 23.7 N·m / 40 = 0.5925 rad → −0.1 + 0.5925.
        assert!(
            (cmd.position_rad[0] - 0.4925).abs() < 1e-12,
            "{}",
            cmd.position_rad[0]
        );
        // FR calf: max −0.83776 is nearer than −1.5 + 35.55/40.
        assert_eq!(cmd.position_rad[2], -0.83776);
        // NaN holds the measured position.
        let cmd = bounded_command(spec, &state, &[f64::NAN; JOINT_COUNT], Gains::STAND_UP);
        assert_eq!(cmd.position_rad, spec.default_position_rad);
    }

    #[test]
    fn damping_beyond_the_bound_is_limited_by_a_velocity_target() {
        let spec = &GO2;
        let state = state_at(spec.default_position_rad, [20.0; JOINT_COUNT]);
        let cmd = damping_command(spec, &state);
        let tau = cmd.torque_at(&state.joint_position_rad, &state.joint_velocity_rad_s);
        // Hip: −2·20 = −40 N·m, bounded to −23.7; calf: bounded to −35.55.
        assert!((tau[0] + 23.7).abs() < 1e-12, "{}", tau[0]);
        assert!((tau[2] + 35.55).abs() < 1e-12, "{}", tau[2]);
        assert_eq!(cmd.kp_nm_rad, [0.0; JOINT_COUNT]);
        assert_eq!(cmd.kd_nm_s_rad, [2.0; JOINT_COUNT]);
    }

    #[test]
    fn gain_ramp_bounds_the_torque_step() {
        // 20/0.5 → 40/1.0 over 100 ms at 2 ms: 50 periods, Δkp 0.4, Δkd 0.01 per period.
        let spec = &GO2;
        let ramp_ns = 100_000_000;
        let mut ramp = GainRamp::new(
            Gains {
                kp_nm_rad: 20.0,
                kd_nm_s_rad: 0.5,
            },
            ramp_ns,
        );
        let q = spec.default_position_rad;
        let target: JointArray = core::array::from_fn(|i| q[i] + 0.1);
        let dq = [1.0; JOINT_COUNT];
        let state = state_at(q, dq);
        let t0 = 1_000_000_000;
        let torque = |ramp: &GainRamp, now| {
            let cmd = bounded_command(spec, &state, &target, ramp.at(now));
            cmd.torque_at(&state.joint_position_rad, &state.joint_velocity_rad_s)[0]
        };
        let before = torque(&ramp, t0);
        assert!((before - (20.0 * 0.1 - 0.5)).abs() < 1e-12);
        ramp.retarget(
            t0,
            Gains {
                kp_nm_rad: 40.0,
                kd_nm_s_rad: 1.0,
            },
        );
        let mut last = before;
        let mut max_step: f64 = 0.0;
        for k in 0..=60u64 {
            let now = t0 + k * 2_000_000;
            let tau = torque(&ramp, now);
            max_step = max_step.max((tau - last).abs());
            last = tau;
        }
        // Per-period step: 0.4·0.1 − 0.01·1 = 0.03 N·m; the full 1.5 N·m change spread over 50.
        assert!((max_step - 0.03).abs() < 1e-9, "{max_step}");
        assert_eq!(
            ramp.at(t0 + 50 * 2_000_000),
            Gains {
                kp_nm_rad: 40.0,
                kd_nm_s_rad: 1.0
            }
        );
        assert!((last - (40.0 * 0.1 - 1.0)).abs() < 1e-12);
        let half = ramp.at(t0 + 25 * 2_000_000);
        assert!((half.kp_nm_rad - 30.0).abs() < 1e-12 && (half.kd_nm_s_rad - 0.75).abs() < 1e-12);
    }

    #[test]
    fn stand_up_interpolates_to_the_default_pose() {
        let spec = &GO2;
        let state = state_at(spec.crouch_position_rad, [0.0; JOINT_COUNT]);
        let stand = StandUp::start(spec, &state, 1_000, 1_000_000_000);
        assert_eq!(stand.target_rad(1_000), spec.crouch_position_rad);
        let mid = stand.target_rad(1_000 + 500_000_000);
        // FR calf: −2.65 → −1.5, half way −2.075.
        assert!((mid[2] + 2.075).abs() < 1e-12, "{}", mid[2]);
        assert_eq!(stand.target_rad(2_000_000_000), spec.default_position_rad);
        assert_eq!(stand.progress(5_000_000_000), 1.0);
    }
}
