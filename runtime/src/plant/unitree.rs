//! `hal = "unitree"`: the Go2's DDS topics, with the emulator on the simulator when configured,
//! and the body state estimator giving the skills and the ball filter base velocity and height.

use super::{
    Backend, BackendError, BenchSide, BodyMotion, GroundTruth, LoopView, Plant, Simulator,
    simulator_for,
};
use crate::config::{DaemonConfig, UnitreeRobot};
use dribble_estimators::BodyEstimator;
use dribble_hal::clock::MonotonicClock;
use dribble_hal::{HalError, LowCommand, LowState, RemoteSource, RobotIo, RobotSpec};
use dribble_hal_unitree::{MotionSwitch, UnitreeError, UnitreeHal};
use std::ops::ControlFlow;

impl From<UnitreeError> for BackendError {
    fn from(e: UnitreeError) -> Self {
        BackendError::Config {
            field: "unitree",
            message: e.to_string(),
        }
    }
}

/// The backend, the emulator behind it (if any), and the body estimator fed with every state
/// the IO task reads.
struct UnitreePlant {
    hal: UnitreeHal,
    emulator: Option<Box<dyn BenchSide>>,
    estimator: BodyEstimator,
    last_state: Option<LowState>,
}

pub(super) fn build_unitree<'o>(
    config: &DaemonConfig,
    simulator: Option<&mut (dyn Simulator<'o> + 'o)>,
) -> Result<Backend<'o>, BackendError> {
    let spec = config.robot.spec();
    let section = &config.unitree;
    let hal_config = section.hal_config();
    let emulator = match section.robot {
        UnitreeRobot::External => None,
        UnitreeRobot::Emulated => Some(
            simulator_for(simulator, "unitree.robot", "emulated")?.go2(config, &hal_config.dds)?,
        ),
    };
    let hal = UnitreeHal::connect(spec, &hal_config)?;
    match hal.motion_switch() {
        MotionSwitch::Released(name) => {
            eprintln!("dribble-rt: unitree: released the robot's motion service \"{name}\"");
        }
        MotionSwitch::NoSwitcher => eprintln!(
            "dribble-rt: unitree: no motion switcher answered; no rt/sportmodestate writer seen"
        ),
        MotionSwitch::NoneActive => {}
    }
    Ok(Backend {
        plant: Box::new(UnitreePlant {
            hal,
            emulator,
            estimator: BodyEstimator::new(spec, section.body_estimator),
            last_state: None,
        }),
        clock: Box::new(MonotonicClock),
        virtual_time: false,
    })
}

impl RobotIo for UnitreePlant {
    fn spec(&self) -> &RobotSpec {
        self.hal.spec()
    }
    fn read_state(&mut self) -> Result<LowState, HalError> {
        let state = self.hal.read_state();
        self.last_state = state.as_ref().ok().copied();
        state
    }
    fn write_command(&mut self, command: &LowCommand) -> Result<(), HalError> {
        self.hal.write_command(command)
    }
}

impl Plant for UnitreePlant {
    fn remote(&mut self) -> Option<&mut dyn RemoteSource> {
        Some(&mut self.hal)
    }

    fn body_motion(&mut self) -> BodyMotion {
        let Some(state) = self.last_state else {
            return BodyMotion::default();
        };
        // Without foot sensors the feet are taken as standing (the estimate then holds the
        // kinematic velocity of all four legs).
        let e = self
            .estimator
            .update(&state, state.foot_contact.unwrap_or([true; 4]));
        BodyMotion {
            velocity_base_m_s: e.velocity_base_m_s,
            velocity_heading_m_s: e.velocity_heading_m_s,
            base_height_m: Some(e.base_height_m),
        }
    }

    fn after_period(&mut self, view: &LoopView<'_>) -> ControlFlow<()> {
        if let Some(emulator) = self.emulator.as_mut() {
            emulator.after_period(view.now_ns);
        }
        ControlFlow::Continue(())
    }

    fn finish(&mut self) -> Option<GroundTruth> {
        self.emulator.as_mut()?.finish()
    }
}
