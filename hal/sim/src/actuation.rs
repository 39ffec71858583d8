//! How the simulated motors turn a command into joint torque: the ideal PD law of the motor
//! drivers, or an actuator network identified on the real motors (DribbleBot's and
//! walk-these-ways' Go1 network), after a configurable action delay.
//!
//! The network runs per joint on a fixed grid ([`ActuatorModel::Network::step_s`], 5 ms, the
//! training simulator's step): at every grid point it reads `[e_t, e_t−1, e_t−2, dq_t, dq_t−1,
//! dq_t−2]` with `e = q − q_target` (the training code's sign) and the joint velocity `dq`, and
//! its torque is held until the next point, as in the training simulator. The network embodies
//! the motor's own position loop at the gains its data was recorded with (kp 20, kd 0.5 for the
//! Go1); joints commanded with kp = 0 (passive, damping) use the PD law, which the network
//! cannot represent. Torques are then clamped to the actuator's peak by the caller.

use dribble_hal::types::{HalError, JOINT_COUNT, JointArray, LowCommand};
use dribble_onnx::{Model, TensorSpec};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// The most commands in flight during the action delay (200 ms of 2 ms IO periods).
const DELAY_SLOTS: usize = 128;

/// The motor model.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind", deny_unknown_fields)]
pub enum ActuatorModel {
    /// `tau = tau_ff + kp (q* − q) + kd (dq* − dq)` at every physics step.
    #[default]
    IdealPd,
    /// An ONNX actuator network, input `history` [12, 6] and output `torque` [12, 1].
    Network {
        /// The model file (e.g. `hal/sim/actuators/go1/actuator_net.onnx`).
        path: PathBuf,
        /// Its evaluation grid, s (must be a multiple of the physics step).
        step_s: f64,
    },
}

/// The simulated actuation: the motor model and the action delay.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Actuation {
    /// The motor model.
    pub model: ActuatorModel,
    /// Time from a command's arrival at the robot to the motors using it, s (DribbleBot trained
    /// with 30 ms in total from state to torque; the runtime's own LET latency comes first).
    pub action_delay_s: f64,
}

impl Actuation {
    /// DribbleBot's Go1 actuator network (the copy in `hal/sim/actuators/go1/`, located from the
    /// working directory or, for tests, this crate) at its 5 ms step, with `action_delay_s`.
    pub fn go1_network(action_delay_s: f64) -> Self {
        let relative = PathBuf::from("hal/sim/actuators/go1/actuator_net.onnx");
        let path = if relative.is_file() {
            relative
        } else {
            PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("actuators/go1/actuator_net.onnx")
        };
        Self {
            model: ActuatorModel::Network {
                path,
                step_s: 0.005,
            },
            action_delay_s,
        }
    }

    /// The physics step to use instead of `preferred_s`: the largest that divides it and the
    /// network's step, so both grids line up (1 ms for a 5 ms network and a 2 ms preference).
    pub fn physics_dt_s(&self, preferred_s: f64) -> f64 {
        match &self.model {
            ActuatorModel::IdealPd => preferred_s,
            ActuatorModel::Network { step_s, .. } => {
                let (mut a, mut b) = (
                    (preferred_s * 1e9).round() as u64,
                    (step_s * 1e9).round() as u64,
                );
                while b != 0 {
                    (a, b) = (b, a % b);
                }
                a as f64 * 1e-9
            }
        }
    }

    /// A short name for reports: `ideal_pd` or `actuator_net`, with the delay.
    pub fn label(&self) -> String {
        let model = match self.model {
            ActuatorModel::IdealPd => "ideal PD",
            ActuatorModel::Network { .. } => "actuator network",
        };
        format!("{model}, {} ms action delay", self.action_delay_s * 1e3)
    }
}

/// The network's state per joint.
struct Network {
    model: Model,
    step_ns: u64,
    /// Position errors and velocities at the last three grid points, newest first.
    error_rad: [JointArray; 3],
    velocity_rad_s: [JointArray; 3],
    torque_nm: JointArray,
}

/// The actuation as it runs in the simulator.
pub struct Actuator {
    network: Option<Network>,
    delay_ns: u64,
    /// Boxed: 60 KiB, allocated once at start, kept off the stacks the simulator lives on.
    pending: Box<heapless::Deque<(u64, LowCommand), DELAY_SLOTS>>,
    active: LowCommand,
    network_errors: u64,
}

fn invalid(message: String) -> HalError {
    HalError::Simulator(format!("actuation: {message}"))
}

impl Actuator {
    /// Build the actuation for a simulator stepping every `physics_dt_ns`.
    pub fn new(config: &Actuation, physics_dt_ns: u64) -> Result<Self, HalError> {
        let delay = config.action_delay_s;
        if !(delay.is_finite() && (0.0..=0.2).contains(&delay)) {
            return Err(invalid(format!(
                "action_delay_s = {delay} must be in [0, 0.2]"
            )));
        }
        let network = match &config.model {
            ActuatorModel::IdealPd => None,
            ActuatorModel::Network { path, step_s } => {
                let step_ns = (step_s * 1e9).round() as u64;
                if step_ns == 0 || !step_ns.is_multiple_of(physics_dt_ns) {
                    return Err(invalid(format!(
                        "the network's step_s = {step_s} must be a multiple of the physics step ({} s; 0.001 s suits a 5 ms network)",
                        physics_dt_ns as f64 * 1e-9
                    )));
                }
                let model = Model::load(
                    path,
                    &[TensorSpec {
                        name: "history".into(),
                        shape: vec![JOINT_COUNT, 6],
                    }],
                    &[TensorSpec {
                        name: "torque".into(),
                        shape: vec![JOINT_COUNT, 1],
                    }],
                )
                .map_err(|e| invalid(e.to_string()))?;
                Some(Network {
                    model,
                    step_ns,
                    error_rad: [[0.0; JOINT_COUNT]; 3],
                    velocity_rad_s: [[0.0; JOINT_COUNT]; 3],
                    torque_nm: [0.0; JOINT_COUNT],
                })
            }
        };
        Ok(Self {
            network,
            delay_ns: (delay * 1e9).round() as u64,
            pending: Box::new(heapless::Deque::new()),
            active: LowCommand::PASSIVE,
            network_errors: 0,
        })
    }

    /// A command arriving at `now_ns`: used from `now_ns + action_delay`.
    pub fn receive(&mut self, now_ns: u64, command: &LowCommand) {
        if self.pending.is_full() {
            // More in flight than the delay can hold: the oldest is due anyway.
            if let Some((_, oldest)) = self.pending.pop_front() {
                self.active = oldest;
            }
        }
        let _ = self.pending.push_back((now_ns + self.delay_ns, *command));
    }

    /// The command the motors use at `now_ns`.
    pub fn active_command(&self) -> &LowCommand {
        &self.active
    }

    /// Network evaluations that failed (the PD law stood in for them).
    pub fn network_errors(&self) -> u64 {
        self.network_errors
    }

    /// Joint torques at `now_ns` for joint positions `q` and velocities `dq` (unclamped).
    pub fn torque(&mut self, now_ns: u64, q: &JointArray, dq: &JointArray) -> JointArray {
        while self.pending.front().is_some_and(|(due, _)| *due <= now_ns) {
            if let Some((_, command)) = self.pending.pop_front() {
                self.active = command;
            }
        }
        let pd = self.active.torque_at(q, dq);
        let Some(net) = &mut self.network else {
            return pd;
        };
        if now_ns.is_multiple_of(net.step_ns) {
            net.error_rad.rotate_right(1);
            net.velocity_rad_s.rotate_right(1);
            net.error_rad[0] = core::array::from_fn(|i| q[i] - self.active.position_rad[i]);
            net.velocity_rad_s[0] = *dq;
            let input = net.model.input_mut(0);
            for j in 0..JOINT_COUNT {
                for k in 0..3 {
                    input[j * 6 + k] = net.error_rad[k][j] as f32;
                    input[j * 6 + 3 + k] = net.velocity_rad_s[k][j] as f32;
                }
            }
            if net.model.run().is_err() {
                self.network_errors += 1;
                return pd;
            }
            let out = net.model.output(0);
            net.torque_nm = core::array::from_fn(|j| f64::from(out[j]));
        }
        core::array::from_fn(|i| {
            if self.active.kp_nm_rad[i] > 0.0 {
                net.torque_nm[i] + self.active.torque_ff_nm[i]
            } else {
                pd[i]
            }
        })
    }
}
