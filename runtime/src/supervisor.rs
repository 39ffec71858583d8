//! The supervisor: modes, operator transitions, fault detection, and the command every IO
//! period (ARCHITECTURE.md §5).
//!
//! Modes run `Passive → StandUp → Running → Damping → Passive`. The operator moves between
//! them with [`Supervisor::request`] (giving where the request came from); faults force
//! `Damping` in the same IO period they are detected in, so the very command returned by that
//! [`Supervisor::step`] is already the damping command. Faults are checked in `StandUp` and
//! `Running` (in `Passive` the motors are limp and a robot lying on its side is normal):
//! - the state is older than [`SupervisorConfig::max_state_age_ns`] (or missing);
//! - a NaN or infinite value in any field of the state (named: `joint_velocity_rad_s[3]`);
//! - |roll| or |pitch| beyond [`SupervisorConfig::tilt_limit_rad`];
//! - a skill output that is NaN or infinite (`Running`; the last finite target is held);
//! - [`SupervisorConfig::miss_limit`] consecutive deadline misses;
//! - a measured joint position outside the limits widened by
//!   [`SupervisorConfig::position_margin_rad`];
//! - an estimated joint torque beyond [`SupervisorConfig::torque_fault_ratio`] × the
//!   actuator's peak torque (not the command bound: an impact legitimately drives a Go2 calf
//!   to its 45.43 N·m peak, above 1.25 × its 35.55 N·m bound).
//!
//! Every transition goes into a fixed-size [`TransitionLog`] with its cause; nothing in
//! [`Supervisor::step`] allocates, and every command it returns is finite in every field
//! (checked last, whatever the mode: a non-finite command is replaced by the limp one).

use crate::pd::{GainRamp, Gains, StandUp, bounded_command, damping_command};
use dribble_hal::{JointArray, LowCommand, LowState, RobotSpec, StateField};
use serde::{Deserialize, Serialize};

/// The supervisor's modes (serialised by name: `"Passive"`, `"Running"`, ...).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
#[repr(u8)]
pub enum Mode {
    /// Zero torque.
    Passive = 0,
    /// Native stand-up to the default pose.
    StandUp = 1,
    /// The active skill drives the robot.
    Running = 2,
    /// kp 0, small kd: the robot sinks down slowly.
    Damping = 3,
}

/// Where an operator request came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
#[repr(u8)]
pub enum OperatorSource {
    /// The remote controller (LCM `rc_command` or the robot's wireless remote).
    RemoteController = 0,
    /// The local control socket.
    ControlSocket = 1,
    /// A POSIX signal (SIGINT/SIGTERM → damping).
    Signal = 2,
    /// The runtime itself (start-up, tests, benches).
    Runtime = 3,
    /// The configured run duration elapsed (the stop sequence: damping, then passive).
    Duration = 4,
}

/// A fault that forces damping (serialised with its kind in `fault`, its values beside it).
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error, Serialize)]
#[serde(tag = "fault", rename_all = "snake_case")]
pub enum Fault {
    /// No state, or a state older than allowed.
    #[error("robot state is {age_ns} ns old")]
    StaleState {
        /// Age of the newest state, ns (`u64::MAX` when none ever arrived).
        age_ns: u64,
    },
    /// A NaN or infinite value in the robot state.
    #[error("robot state field {field} is not finite")]
    NonFiniteState {
        /// The first such field.
        field: StateField,
    },
    /// The body tilted beyond the limit.
    #[error("body tilt roll {roll_rad:.3} rad, pitch {pitch_rad:.3} rad beyond limit")]
    Tilt {
        /// Roll, rad.
        roll_rad: f64,
        /// Pitch, rad.
        pitch_rad: f64,
    },
    /// A skill produced a NaN or infinite target.
    #[error("skill output for joint {joint} is not finite")]
    NonFiniteOutput {
        /// First offending joint (SDK order).
        joint: u8,
    },
    /// Too many deadline misses in a row.
    #[error("{consecutive} consecutive deadline misses of the {task} task")]
    DeadlineMisses {
        /// The task that missed.
        task: &'static str,
        /// Misses in a row.
        consecutive: u32,
    },
    /// A measured joint position beyond its limit (or not finite).
    #[error("joint {joint} at {position_rad} rad is beyond its limits")]
    JointPosition {
        /// Joint (SDK order).
        joint: u8,
        /// Measured position, rad.
        position_rad: f64,
    },
    /// An estimated joint torque beyond the bound (or not finite).
    #[error("joint {joint} torque estimate {torque_nm} N·m is beyond its bound")]
    JointTorque {
        /// Joint (SDK order).
        joint: u8,
        /// Estimated torque, N·m.
        torque_nm: f64,
    },
}

impl Fault {
    /// A stable one-byte code for telemetry (0 is reserved for "no fault").
    pub fn code(&self) -> u8 {
        match self {
            Fault::StaleState { .. } => 1,
            Fault::Tilt { .. } => 2,
            Fault::NonFiniteOutput { .. } => 3,
            Fault::DeadlineMisses { .. } => 4,
            Fault::JointPosition { .. } => 5,
            Fault::JointTorque { .. } => 6,
            Fault::NonFiniteState { .. } => 7,
        }
    }
}

/// Why a transition happened (serialised `{"operator": "signal"}`, `{"fault": {...}}`; shown
/// as `operator (Signal)`, `duration elapsed`, `fault: <what>`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Cause {
    /// An operator asked.
    Operator(OperatorSource),
    /// A fault forced it.
    Fault(Fault),
}

impl std::fmt::Display for Cause {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Cause::Operator(OperatorSource::Duration) => f.write_str("duration elapsed"),
            Cause::Operator(source) => write!(f, "operator ({source:?})"),
            Cause::Fault(fault) => write!(f, "fault: {fault}"),
        }
    }
}

/// One logged transition.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Transition {
    /// When, in the IO clock, ns.
    pub stamp_ns: u64,
    /// Mode left.
    pub from: Mode,
    /// Mode entered.
    pub to: Mode,
    /// Why.
    pub cause: Cause,
}

/// Transitions kept by [`TransitionLog`]; older ones are overwritten (the total still counts).
pub const TRANSITION_LOG_LEN: usize = 32;

/// A fixed-size ring of the latest transitions plus a total count.
#[derive(Clone, Debug, PartialEq)]
pub struct TransitionLog {
    entries: [Option<Transition>; TRANSITION_LOG_LEN],
    total: u64,
}

impl TransitionLog {
    const fn new() -> Self {
        Self {
            entries: [None; TRANSITION_LOG_LEN],
            total: 0,
        }
    }

    fn push(&mut self, transition: Transition) {
        self.entries[(self.total % TRANSITION_LOG_LEN as u64) as usize] = Some(transition);
        self.total += 1;
    }

    /// Transitions since start (including those overwritten).
    pub fn total(&self) -> u64 {
        self.total
    }

    /// The kept transitions, oldest first.
    pub fn iter(&self) -> impl Iterator<Item = &Transition> {
        let start = if self.total > TRANSITION_LOG_LEN as u64 {
            (self.total % TRANSITION_LOG_LEN as u64) as usize
        } else {
            0
        };
        (0..TRANSITION_LOG_LEN)
            .filter_map(move |k| self.entries[(start + k) % TRANSITION_LOG_LEN].as_ref())
    }

    /// The newest transition.
    pub fn last(&self) -> Option<&Transition> {
        self.total
            .checked_sub(1)
            .and_then(|i| self.entries[(i % TRANSITION_LOG_LEN as u64) as usize].as_ref())
    }
}

/// Supervisor thresholds and timings.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SupervisorConfig {
    /// Oldest acceptable state, ns (20 ms: ten IO periods).
    pub max_state_age_ns: u64,
    /// Largest |roll| or |pitch|, rad (0.8 rad ≈ 46°: beyond this no gait recovers).
    pub tilt_limit_rad: f64,
    /// Consecutive deadline misses that force damping (5).
    pub miss_limit: u32,
    /// Tolerance on measured joint positions beyond the limits, rad (0.1: encoder offsets and
    /// hard-stop compliance, not a target margin — targets are clamped exactly).
    pub position_margin_rad: f64,
    /// Estimated torque beyond this multiple of the actuator's peak torque is a fault (1.25:
    /// the drivers' estimate overshoots on impacts; beyond it the estimate is a sensor fault).
    pub torque_fault_ratio: f64,
    /// Stand-up duration, ns (2 s).
    pub stand_up_duration_ns: u64,
    /// Stand-up gains (kp 40 / kd 1).
    pub stand_up_gains: Gains,
    /// Gain ramp between skills' gains, ns (200 ms).
    pub gain_ramp_ns: u64,
}

impl Default for SupervisorConfig {
    fn default() -> Self {
        Self {
            max_state_age_ns: 20_000_000,
            tilt_limit_rad: 0.8,
            miss_limit: 5,
            position_margin_rad: 0.1,
            torque_fault_ratio: 1.25,
            stand_up_duration_ns: 2_000_000_000,
            stand_up_gains: Gains::STAND_UP,
            gain_ramp_ns: 200_000_000,
        }
    }
}

/// What the active skill asks for (decoded: `q_des = default + scale·action`), as visible to
/// the IO task under LET.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SkillOutput {
    /// Joint targets, rad, SDK order.
    pub position_rad: JointArray,
    /// The skill's gains.
    pub gains: Gains,
}

/// One IO period's inputs.
#[derive(Clone, Copy, Debug)]
pub struct CycleInput<'a> {
    /// Now, in the HAL clock, ns.
    pub now_ns: u64,
    /// The state just read, `None` when the read failed.
    pub state: Option<&'a LowState>,
    /// The skill output visible now.
    pub skill: &'a SkillOutput,
    /// The longest current run of deadline misses among the tasks the command depends on.
    pub misses: MissStreak,
}

/// A task's current run of consecutive deadline misses.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MissStreak {
    /// The task (`io`, `estimator`, `skill`).
    pub task: &'static str,
    /// Misses in a row.
    pub consecutive: u32,
}

impl MissStreak {
    /// No misses.
    pub const NONE: Self = Self {
        task: "",
        consecutive: 0,
    };

    /// `consecutive` misses in a row of `task`.
    pub const fn of(task: &'static str, consecutive: u32) -> Self {
        Self { task, consecutive }
    }
}

/// An operator request the current mode does not allow.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error("cannot go from {from:?} to {to:?}{reason}")]
pub struct TransitionRefused {
    /// Current mode.
    pub from: Mode,
    /// Requested mode.
    pub to: Mode,
    /// Why, for the operator (starts with ": " or is empty).
    pub reason: &'static str,
}

/// The mode machine, fault detection and PD stage of the IO task.
#[derive(Clone, Debug)]
pub struct Supervisor {
    spec: RobotSpec,
    config: SupervisorConfig,
    mode: Mode,
    log: TransitionLog,
    ramp: GainRamp,
    stand_up: Option<StandUp>,
    last_state: Option<LowState>,
    held_target_rad: JointArray,
    last_fault: Option<Fault>,
}

impl Supervisor {
    /// A supervisor in `Passive` for the robot `spec`.
    pub fn new(spec: &RobotSpec, config: SupervisorConfig) -> Self {
        Self {
            spec: spec.clone(),
            config,
            mode: Mode::Passive,
            log: TransitionLog::new(),
            ramp: GainRamp::new(Gains::ZERO, config.gain_ramp_ns),
            stand_up: None,
            last_state: None,
            held_target_rad: spec.default_position_rad,
            last_fault: None,
        }
    }

    /// The current mode.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// The transition log.
    pub fn transitions(&self) -> &TransitionLog {
        &self.log
    }

    /// The most recent fault, if any.
    pub fn last_fault(&self) -> Option<Fault> {
        self.last_fault
    }

    /// Whether the stand-up has reached the default pose (so `Running` may be requested).
    pub fn stand_up_complete(&self, now_ns: u64) -> bool {
        self.mode == Mode::StandUp && self.stand_up.is_some_and(|s| s.progress(now_ns) >= 1.0)
    }

    /// An operator request. Allowed: Passive → StandUp; StandUp → Running once standing;
    /// anything → Damping; Damping → Passive. Requesting the current mode changes nothing.
    pub fn request(
        &mut self,
        now_ns: u64,
        to: Mode,
        source: OperatorSource,
    ) -> Result<(), TransitionRefused> {
        let from = self.mode;
        let refuse = |reason| Err(TransitionRefused { from, to, reason });
        match (from, to) {
            _ if from == to => return Ok(()),
            (Mode::Passive, Mode::StandUp) if self.last_state.is_none() => {
                return refuse(": no robot state yet");
            }
            (Mode::Passive, Mode::StandUp)
                if self
                    .last_state
                    .is_some_and(|s| s.first_non_finite().is_some()) =>
            {
                return refuse(": the robot state is not finite");
            }
            (Mode::StandUp, Mode::Running) if !self.stand_up_complete(now_ns) => {
                return refuse(": stand-up not complete");
            }
            (Mode::Passive, Mode::StandUp)
            | (Mode::StandUp, Mode::Running)
            | (_, Mode::Damping)
            | (Mode::Damping, Mode::Passive) => {}
            _ => return refuse(""),
        }
        self.enter(now_ns, to, Cause::Operator(source));
        Ok(())
    }

    fn enter(&mut self, now_ns: u64, to: Mode, cause: Cause) {
        self.log.push(Transition {
            stamp_ns: now_ns,
            from: self.mode,
            to,
            cause,
        });
        match to {
            Mode::Passive => self.ramp.set(Gains::ZERO),
            Mode::Damping => self.ramp.set(Gains::DAMPING),
            // The pose interpolation starts at the next step, from that step's state.
            Mode::StandUp => {
                self.ramp.set(self.config.stand_up_gains);
                self.stand_up = None;
            }
            // Gains ramp from the stand-up gains to the skill's from the first Running step.
            Mode::Running => {}
        }
        self.mode = to;
    }

    /// The first fault in `input`, checked in the order of the module docs.
    fn detect(&self, input: &CycleInput) -> Option<Fault> {
        let state = match input.state {
            Some(s) => s,
            None => {
                let age_ns = self
                    .last_state
                    .map_or(u64::MAX, |s| input.now_ns.saturating_sub(s.stamp_ns));
                return Some(Fault::StaleState { age_ns });
            }
        };
        let age_ns = input.now_ns.saturating_sub(state.stamp_ns);
        if age_ns > self.config.max_state_age_ns {
            return Some(Fault::StaleState { age_ns });
        }
        if let Some(field) = state.first_non_finite() {
            return Some(Fault::NonFiniteState { field });
        }
        let [roll_rad, pitch_rad, _] = state.imu.roll_pitch_yaw();
        let limit = self.config.tilt_limit_rad;
        if roll_rad.is_nan()
            || pitch_rad.is_nan()
            || roll_rad.abs() > limit
            || pitch_rad.abs() > limit
        {
            return Some(Fault::Tilt {
                roll_rad,
                pitch_rad,
            });
        }
        if self.mode == Mode::Running
            && let Some(joint) = input.skill.position_rad.iter().position(|q| !q.is_finite())
        {
            return Some(Fault::NonFiniteOutput { joint: joint as u8 });
        }
        if input.misses.consecutive >= self.config.miss_limit {
            return Some(Fault::DeadlineMisses {
                task: input.misses.task,
                consecutive: input.misses.consecutive,
            });
        }
        let margin = self.config.position_margin_rad;
        for (j, &q) in state.joint_position_rad.iter().enumerate() {
            if q.is_nan()
                || q < self.spec.position_min_rad[j] - margin
                || q > self.spec.position_max_rad[j] + margin
            {
                return Some(Fault::JointPosition {
                    joint: j as u8,
                    position_rad: q,
                });
            }
        }
        for (j, &tau) in state.joint_torque_estimate_nm.iter().enumerate() {
            if tau.is_nan()
                || tau.abs() > self.config.torque_fault_ratio * self.spec.actuator_peak_torque_nm[j]
            {
                return Some(Fault::JointTorque {
                    joint: j as u8,
                    torque_nm: tau,
                });
            }
        }
        None
    }

    /// Run one IO period: check faults (a fault switches to `Damping` now), then build the
    /// bounded command for the mode. Allocation-free; the command is finite in every field.
    pub fn step(&mut self, input: &CycleInput) -> LowCommand {
        let command = self.command(input);
        if command.is_finite() {
            command
        } else {
            // Unreachable through the PD stage (it never emits a non-finite field); kept so
            // the guarantee does not rest on every path below.
            LowCommand::hold(self.spec.default_position_rad, 0.0, 0.0)
        }
    }

    fn command(&mut self, input: &CycleInput) -> LowCommand {
        if matches!(self.mode, Mode::StandUp | Mode::Running)
            && let Some(fault) = self.detect(input)
        {
            self.last_fault = Some(fault);
            self.enter(input.now_ns, Mode::Damping, Cause::Fault(fault));
        }
        if let Some(state) = input.state {
            self.last_state = Some(*state);
        }
        let now_ns = input.now_ns;
        // Passive: zero gains and feed-forward (no torque), and position targets at the default
        // pose rather than 0, so even a limp command's targets lie within the joint limits.
        let passive = LowCommand::hold(self.spec.default_position_rad, 0.0, 0.0);
        let Some(state) = self.last_state else {
            return passive;
        };
        match self.mode {
            Mode::Passive => passive,
            Mode::Damping => damping_command(&self.spec, &state),
            Mode::StandUp => {
                let stand = *self.stand_up.get_or_insert_with(|| {
                    StandUp::start(&self.spec, &state, now_ns, self.config.stand_up_duration_ns)
                });
                let target = stand.target_rad(now_ns);
                self.held_target_rad = target;
                bounded_command(&self.spec, &state, &target, self.ramp.at(now_ns))
            }
            Mode::Running => {
                // A non-finite output was caught above (and we are damping); this keeps the
                // held target if a caller feeds one while the check is disabled by mode.
                if input.skill.position_rad.iter().all(|q| q.is_finite()) {
                    self.held_target_rad = input.skill.position_rad;
                }
                self.ramp.retarget(now_ns, input.skill.gains);
                bounded_command(
                    &self.spec,
                    &state,
                    &self.held_target_rad,
                    self.ramp.at(now_ns),
                )
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pd::tests::assert_within_bounds;
    use dribble_hal::JOINT_COUNT;
    use dribble_hal::robot::GO2;
    use dribble_test_support::allocations_during;

    const IO_NS: u64 = 2_000_000;
    const SKILL: SkillOutput = SkillOutput {
        position_rad: GO2.default_position_rad,
        gains: Gains {
            kp_nm_rad: 20.0,
            kd_nm_s_rad: 0.5,
        },
    };

    fn standing(stamp_ns: u64) -> LowState {
        LowState {
            joint_position_rad: GO2.default_position_rad,
            ..LowState::zeroed(stamp_ns)
        }
    }

    /// A supervisor brought to Running at t = 2.1 s by the operator.
    fn running() -> (Supervisor, u64) {
        let mut sup = Supervisor::new(&GO2, SupervisorConfig::default());
        let mut now = 0;
        let step = |sup: &mut Supervisor, now: u64| {
            let state = standing(now);
            sup.step(&CycleInput {
                now_ns: now,
                state: Some(&state),
                skill: &SKILL,
                misses: MissStreak::NONE,
            })
        };
        step(&mut sup, now);
        assert!(
            sup.request(now, Mode::Running, OperatorSource::Runtime)
                .is_err()
        );
        sup.request(now, Mode::StandUp, OperatorSource::RemoteController)
            .unwrap();
        while now < 2_100_000_000 {
            now += IO_NS;
            step(&mut sup, now);
        }
        assert!(sup.stand_up_complete(now));
        sup.request(now, Mode::Running, OperatorSource::ControlSocket)
            .unwrap();
        now += IO_NS;
        step(&mut sup, now);
        assert_eq!(sup.mode(), Mode::Running);
        (sup, now)
    }

    /// Feed one faulty period after Running and check damping with `expected` in that period.
    fn assert_fault(state: Option<&LowState>, skill: &SkillOutput, misses: u32, expected: Fault) {
        let (mut sup, now) = running();
        let now = now + IO_NS;
        let cmd = sup.step(&CycleInput {
            now_ns: now,
            state,
            skill,
            misses: MissStreak::of("skill", misses),
        });
        assert_eq!(sup.mode(), Mode::Damping);
        assert_eq!(
            sup.transitions().last(),
            Some(&Transition {
                stamp_ns: now,
                from: Mode::Running,
                to: Mode::Damping,
                cause: Cause::Fault(expected),
            })
        );
        assert_eq!(sup.last_fault(), Some(expected));
        // The command of the detecting period is already damping.
        assert_eq!(cmd.kp_nm_rad, [0.0; JOINT_COUNT]);
        assert_eq!(cmd.kd_nm_s_rad, [Gains::DAMPING.kd_nm_s_rad; JOINT_COUNT]);
    }

    #[test]
    fn operator_path_is_logged_with_causes() {
        let (mut sup, now) = running();
        sup.request(now, Mode::Damping, OperatorSource::Signal)
            .unwrap();
        assert_eq!(
            sup.request(now, Mode::Running, OperatorSource::Signal),
            Err(TransitionRefused {
                from: Mode::Damping,
                to: Mode::Running,
                reason: ""
            })
        );
        sup.request(now, Mode::Passive, OperatorSource::ControlSocket)
            .unwrap();
        let path: Vec<(Mode, Mode, Cause)> = sup
            .transitions()
            .iter()
            .map(|t| (t.from, t.to, t.cause))
            .collect();
        assert_eq!(
            path,
            [
                (
                    Mode::Passive,
                    Mode::StandUp,
                    Cause::Operator(OperatorSource::RemoteController)
                ),
                (
                    Mode::StandUp,
                    Mode::Running,
                    Cause::Operator(OperatorSource::ControlSocket)
                ),
                (
                    Mode::Running,
                    Mode::Damping,
                    Cause::Operator(OperatorSource::Signal)
                ),
                (
                    Mode::Damping,
                    Mode::Passive,
                    Cause::Operator(OperatorSource::ControlSocket)
                ),
            ]
        );
        assert_eq!(sup.transitions().total(), 4);
    }

    #[test]
    fn stale_state_forces_damping() {
        let (_, now) = running();
        let old = standing(now + IO_NS - 20_000_001);
        assert_fault(
            Some(&old),
            &SKILL,
            0,
            Fault::StaleState { age_ns: 20_000_001 },
        );
        assert_fault(None, &SKILL, 0, Fault::StaleState { age_ns: IO_NS });
    }

    #[test]
    fn tilt_forces_damping() {
        let (_, now) = running();
        let mut s = standing(now + IO_NS);
        // Roll of 0.9 rad about x.
        s.imu.quaternion_wxyz = [(0.45f64).cos(), (0.45f64).sin(), 0.0, 0.0];
        let [roll, pitch, _] = s.imu.roll_pitch_yaw();
        assert!((roll - 0.9).abs() < 1e-12);
        assert_fault(
            Some(&s),
            &SKILL,
            0,
            Fault::Tilt {
                roll_rad: roll,
                pitch_rad: pitch,
            },
        );
    }

    #[test]
    fn non_finite_output_forces_damping_and_is_held() {
        let (_, now) = running();
        let s = standing(now + IO_NS);
        let mut bad = SKILL;
        bad.position_rad[4] = f64::NAN;
        bad.position_rad[7] = f64::INFINITY;
        assert_fault(Some(&s), &bad, 0, Fault::NonFiniteOutput { joint: 4 });
    }

    #[test]
    fn repeated_deadline_misses_force_damping() {
        let (mut sup, now) = running();
        let s = standing(now + IO_NS);
        // Four in a row are tolerated, the fifth is not.
        sup.step(&CycleInput {
            now_ns: now + IO_NS,
            state: Some(&s),
            skill: &SKILL,
            misses: MissStreak::of("skill", 4),
        });
        assert_eq!(sup.mode(), Mode::Running);
        assert_fault(
            Some(&s),
            &SKILL,
            5,
            Fault::DeadlineMisses {
                task: "skill",
                consecutive: 5,
            },
        );
    }

    #[test]
    fn joint_position_beyond_limits_forces_damping() {
        let (_, now) = running();
        let mut s = standing(now + IO_NS);
        s.joint_position_rad[5] = GO2.position_max_rad[5] + 0.1001;
        assert_fault(
            Some(&s),
            &SKILL,
            0,
            Fault::JointPosition {
                joint: 5,
                position_rad: s.joint_position_rad[5],
            },
        );
    }

    #[test]
    fn torque_estimate_beyond_bound_forces_damping() {
        let (_, now) = running();
        let mut s = standing(now + IO_NS);
        s.joint_torque_estimate_nm[10] = -45.0;
        assert_fault(
            Some(&s),
            &SKILL,
            0,
            Fault::JointTorque {
                joint: 10,
                torque_nm: -45.0,
            },
        );
        // The calf at its actuator peak (an impact) is no fault; beyond 1.25 × the peak is.
        let (mut sup, now) = running();
        let mut s = standing(now + IO_NS);
        s.joint_torque_estimate_nm[11] = -GO2.actuator_peak_torque_nm[11];
        sup.step(&CycleInput {
            now_ns: now + IO_NS,
            state: Some(&s),
            skill: &SKILL,
            misses: MissStreak::NONE,
        });
        assert_eq!(sup.mode(), Mode::Running, "{:?}", sup.last_fault());
        let mut s = standing(now + IO_NS);
        s.joint_torque_estimate_nm[11] = -57.0;
        assert_fault(
            Some(&s),
            &SKILL,
            0,
            Fault::JointTorque {
                joint: 11,
                torque_nm: -57.0,
            },
        );
    }

    #[test]
    fn wild_skill_output_stays_within_limits_and_torque_bound() {
        let (mut sup, mut now) = running();
        let mut wild = SKILL;
        wild.position_rad = [
            50.0, -50.0, 9.0, -9.0, 1e9, -1e9, 3.0, -3.0, 2.0, -2.0, 7.0, -7.0,
        ];
        wild.gains = Gains {
            kp_nm_rad: 500.0,
            kd_nm_s_rad: 0.5,
        };
        for _ in 0..200 {
            now += IO_NS;
            let s = standing(now);
            let cmd = sup.step(&CycleInput {
                now_ns: now,
                state: Some(&s),
                skill: &wild,
                misses: MissStreak::NONE,
            });
            assert_within_bounds(&GO2, &s, &cmd);
        }
        assert_eq!(sup.mode(), Mode::Running);
    }

    /// A state field by flat index (46 numbers: q, dq, tau, quaternion, gyro, accel).
    fn field_mut(state: &mut LowState, k: usize) -> (&mut f64, StateField) {
        let i = (k % JOINT_COUNT) as u8;
        match k {
            0..12 => (
                &mut state.joint_position_rad[k],
                StateField::JointPosition(i),
            ),
            12..24 => (
                &mut state.joint_velocity_rad_s[k - 12],
                StateField::JointVelocity(i),
            ),
            24..36 => (
                &mut state.joint_torque_estimate_nm[k - 24],
                StateField::JointTorque(i),
            ),
            36..40 => {
                let i = k - 36;
                (
                    &mut state.imu.quaternion_wxyz[i],
                    StateField::ImuQuaternion(i as u8),
                )
            }
            40..43 => (
                &mut state.imu.gyro_rad_s[k - 40],
                StateField::ImuGyro((k - 40) as u8),
            ),
            _ => (
                &mut state.imu.accel_m_s2[k - 43],
                StateField::ImuAccel((k - 43) as u8),
            ),
        }
    }

    #[test]
    fn a_non_finite_state_faults_by_name_and_no_command_carries_one() {
        let (running, start) = running();
        let mut seed = 0x9e37_79b9_7f4a_7c15_u64;
        let mut next = move || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            seed
        };
        let mut unit = move || (next() >> 11) as f64 / (1u64 << 53) as f64;
        let bad = [f64::NAN, f64::INFINITY, f64::NEG_INFINITY];
        for trial in 0..100_000u64 {
            let now = start + IO_NS;
            let mut state = standing(now);
            for j in 0..JOINT_COUNT {
                state.joint_position_rad[j] += 0.2 * (unit() - 0.5);
                state.joint_velocity_rad_s[j] = 10.0 * (unit() - 0.5);
                state.joint_torque_estimate_nm[j] = 20.0 * (unit() - 0.5);
            }
            state.imu.gyro_rad_s = [unit() - 0.5, unit() - 0.5, unit() - 0.5];
            let k = (unit() * 46.0) as usize;
            let (value, field) = field_mut(&mut state, k);
            *value = bad[(trial % 3) as usize];
            let mut sup = running.clone();
            for period in 0..3u64 {
                let cmd = sup.step(&CycleInput {
                    now_ns: now + period * IO_NS,
                    state: Some(&state),
                    skill: &SKILL,
                    misses: MissStreak::NONE,
                });
                assert!(cmd.is_finite(), "trial {trial}, {field}: {cmd:?}");
            }
            assert_eq!(sup.mode(), Mode::Damping, "trial {trial}, {field}");
            assert_eq!(sup.last_fault(), Some(Fault::NonFiniteState { field }));
            // Passive: the limp command stays finite, and no stand-up on such a state.
            let mut passive = Supervisor::new(&GO2, SupervisorConfig::default());
            let cmd = passive.step(&CycleInput {
                now_ns: now,
                state: Some(&state),
                skill: &SKILL,
                misses: MissStreak::NONE,
            });
            assert!(cmd.is_finite(), "passive, {field}: {cmd:?}");
            assert!(
                passive
                    .request(now, Mode::StandUp, OperatorSource::ControlSocket)
                    .is_err()
            );
        }
    }

    #[test]
    fn a_cycle_allocates_nothing() {
        let (mut sup, mut now) = running();
        let mut switched = SKILL;
        switched.gains = Gains {
            kp_nm_rad: 40.0,
            kd_nm_s_rad: 1.0,
        };
        let (allocations, ()) = allocations_during(|| {
            for k in 0..500u64 {
                now += IO_NS;
                let s = standing(now);
                let skill = if k < 250 { &SKILL } else { &switched };
                let misses = if k == 400 { 5 } else { 0 };
                std::hint::black_box(sup.step(&CycleInput {
                    now_ns: now,
                    state: Some(&s),
                    skill,
                    misses: MissStreak::of("skill", misses),
                }));
            }
        });
        assert_eq!(sup.mode(), Mode::Damping);
        assert_eq!(allocations, 0);
    }
}
