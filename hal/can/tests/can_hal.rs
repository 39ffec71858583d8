//! `CanHal` against simulated MIT-mode controllers on in-memory buses, in lock-step at 500 Hz.

use dribble_hal::clock::ManualClock;
use dribble_hal::handoff::LatestWriter;
use dribble_hal::robot::GO2;
use dribble_hal::{HalError, ImuSample, JOINT_COUNT, LowCommand, RobotIo};
use dribble_hal_can::sim::{SimulatedFirmware, SimulatedMotorBench};
use dribble_hal_can::{
    CanEvent, CanHal, CanHalConfig, Direction, LatestImuSource, MemoryCanPort, MitRanges,
    MotorConfig, ReplyExtra, latest_imu,
};
use dribble_test_support::FirstOrderRobot;

const PERIOD_NS: u64 = 2_000_000;

/// One bus per leg, ids 1..3; left legs' motors reversed, knees behind a 1.55 linkage, and a
/// zero offset on every joint.
fn motors() -> [MotorConfig; JOINT_COUNT] {
    core::array::from_fn(|j| {
        let (leg, part) = (j / 3, j % 3);
        MotorConfig {
            bus: leg,
            can_id: part as u16 + 1,
            direction: if leg % 2 == 1 {
                Direction::Reversed
            } else {
                Direction::Forward
            },
            zero_offset_rad: [0.0, 0.5, -1.0][part],
            gear_ratio: if part == 2 { 1.55 } else { 1.0 },
            ranges: MitRanges::MINI_CHEETAH,
        }
    })
}

struct Rig {
    bench: SimulatedMotorBench<FirstOrderRobot>,
    hal: CanHal<MemoryCanPort, LatestImuSource, ManualClock>,
    imu: LatestWriter<Option<(ImuSample, u64)>>,
    clock: ManualClock,
    t_ns: u64,
}

impl Rig {
    fn new(firmware: SimulatedFirmware) -> Self {
        let start = GO2.crouch_position_rad;
        let (bench, ports) =
            SimulatedMotorBench::new(FirstOrderRobot::new(start), motors(), firmware);
        let (imu, source) = latest_imu();
        let clock = ManualClock::new();
        let hal = CanHal::new(
            &GO2,
            CanHalConfig::new(motors()),
            ports,
            source,
            clock.clone(),
        )
        .unwrap();
        Self {
            bench,
            hal,
            imu,
            clock,
            t_ns: 0,
        }
    }

    /// Let the bench answer and move, then advance the clock one period.
    fn advance(&mut self) {
        self.t_ns += PERIOD_NS;
        self.bench.step_to(self.t_ns);
        self.clock.set_ns(self.t_ns);
        self.imu.publish(Some((ImuSample::LEVEL, self.t_ns)));
    }
}

/// The joint-space position resolution of motor `j`: one 16-bit code over 25 rad, through the
/// gear ratio.
fn position_tolerance(j: usize) -> f64 {
    let m = motors()[j];
    m.ranges.position_rad.resolution(16) / m.gear_ratio + 1e-5
}

#[test]
fn enter_motor_mode_command_and_decode_replies_into_the_state() {
    let mut rig = Rig::new(SimulatedFirmware::BusVoltage(24.0));
    assert!(matches!(rig.hal.read_state(), Err(HalError::NoState)));
    rig.hal.enter_motor_mode().unwrap();
    rig.advance();
    for j in 0..JOINT_COUNT {
        assert!(rig.bench.in_motor_mode(j), "joint {j}");
    }
    let state = rig.hal.read_state().unwrap();
    assert_eq!(state.stamp_ns, PERIOD_NS);
    let truth = rig.bench.robot().q_rad;
    for (j, (decoded, truth)) in state.joint_position_rad.iter().zip(truth).enumerate() {
        let err = (decoded - truth).abs();
        assert!(err <= position_tolerance(j), "joint {j}: error {err}");
    }
    assert_eq!(rig.bench.replies_sent(), 12);
    let volts = match rig.hal.reply_extra(0) {
        Some(ReplyExtra::BusVoltage(v)) => v,
        other => panic!("{other:?}"),
    };
    assert!((volts - 24.0).abs() <= 40.0 / 255.0, "{volts}");

    // Hold the default pose for 1 s; the first-order joints converge to it.
    let target = GO2.default_position_rad;
    let command = LowCommand::hold(target, 20.0, 0.5);
    for _ in 0..500 {
        rig.hal.write_command(&command).unwrap();
        rig.advance();
        let state = rig.hal.read_state().unwrap();
        assert_eq!(state.stamp_ns, rig.t_ns);
    }
    let state = rig.hal.read_state().unwrap();
    let truth = rig.bench.robot().q_rad;
    for j in 0..JOINT_COUNT {
        // What the firmware decoded is the command within one code (in joint space).
        let [q, _, kp, kd, _] = motors()[j].to_joint_command(&rig.bench.setpoint(j));
        assert!(
            (q - target[j]).abs() <= position_tolerance(j),
            "joint {j}: q {q}"
        );
        let kp_res = MitRanges::MINI_CHEETAH.kp_nm_rad.resolution(12) * 1.55 * 1.55;
        assert!(
            (kp - 20.0).abs() <= kp_res && kp <= 20.0 + 1e-9,
            "joint {j}: kp {kp}"
        );
        assert!(
            (kd - 0.5).abs() <= 0.005 && kd <= 0.5 + 1e-9,
            "joint {j}: kd {kd}"
        );
        // The replies decode to the model's state within quantisation, and it reached the
        // target.
        let err = (state.joint_position_rad[j] - truth[j]).abs();
        assert!(err <= position_tolerance(j), "joint {j}: {err}");
        assert!((truth[j] - target[j]).abs() < 2.0 * position_tolerance(j) + 1e-3);
    }
    assert_eq!(rig.hal.health().unresponsive_mask, 0);
    assert_eq!(rig.hal.health().replies, 12 * 501);

    rig.hal.exit_motor_mode().unwrap();
    rig.advance();
    for j in 0..JOINT_COUNT {
        assert!(!rig.bench.in_motor_mode(j));
    }
}

#[test]
fn a_motor_that_stops_replying_is_reported_and_freezes_the_stamp() {
    let mut rig = Rig::new(SimulatedFirmware::Classic);
    rig.hal.enter_motor_mode().unwrap();
    rig.advance();
    let command = LowCommand::hold(GO2.crouch_position_rad, 20.0, 0.5);
    for _ in 0..10 {
        rig.hal.write_command(&command).unwrap();
        rig.advance();
    }
    let last_good = rig.hal.read_state().unwrap().stamp_ns;
    assert_eq!(last_good, 11 * PERIOD_NS);
    rig.bench.set_responsive(7, false);
    let mut first_reported = None;
    for i in 0..10 {
        rig.hal.write_command(&command).unwrap();
        rig.advance();
        let state = rig.hal.read_state().unwrap();
        // The state's stamp is the silent motor's last reply.
        assert_eq!(state.stamp_ns, last_good);
        if rig.hal.health().unresponsive_mask != 0 && first_reported.is_none() {
            first_reported = Some(i);
        }
    }
    assert_eq!(rig.hal.health().unresponsive_mask, 1 << 7);
    // Frames sent at 11 periods; reported once more than 5 ms passed: at 14 periods (6 ms).
    assert_eq!(first_reported, Some(2));
    rig.bench.set_responsive(7, true);
    rig.hal.write_command(&command).unwrap();
    rig.advance();
    let state = rig.hal.read_state().unwrap();
    assert_eq!(state.stamp_ns, rig.t_ns);
    assert_eq!(rig.hal.health().unresponsive_mask, 0);
}

#[test]
fn firmware_timeout_zeroes_setpoints_when_commands_stop() {
    let mut rig = Rig::new(SimulatedFirmware::Classic);
    rig.hal.enter_motor_mode().unwrap();
    rig.advance();
    rig.hal
        .write_command(&LowCommand::hold(GO2.default_position_rad, 20.0, 0.5))
        .unwrap();
    rig.advance();
    assert!(rig.bench.setpoint(0).kp_nm_rad > 19.0);
    // The command was received at 2 ms (frames are taken at the bench's previous instant).
    for _ in 0..11 {
        rig.advance(); // up to 26 ms: 24 ms without commands, still holding.
    }
    assert!(rig.bench.setpoint(0).kp_nm_rad > 19.0);
    rig.advance(); // 28 ms: 26 ms without commands, past the 25 ms firmware timeout.
    for j in 0..JOINT_COUNT {
        let s = rig.bench.setpoint(j);
        assert_eq!(
            (s.kp_nm_rad, s.kd_nm_s_rad, s.torque_ff_nm),
            (0.0, 0.0, 0.0),
            "joint {j}"
        );
    }
}

#[test]
fn bus_off_and_error_frames_are_handled() {
    let mut rig = Rig::new(SimulatedFirmware::CubeMars {
        temperature_raw: 65,
    });
    rig.hal.enter_motor_mode().unwrap();
    rig.advance();
    assert!(rig.hal.read_state().is_ok());
    assert_eq!(
        rig.hal.reply_extra(4),
        Some(ReplyExtra::TemperatureAndError {
            temperature_raw: 65,
            error_code: 0
        })
    );
    rig.bench
        .inject(2, CanEvent::ErrorFrame { class: 0x04 })
        .unwrap();
    rig.bench.inject(1, CanEvent::BusOff).unwrap();
    let err = rig.hal.read_state().unwrap_err();
    assert_eq!(
        err.to_string(),
        "robot link failed: CAN bus-off (bus mask 0x2)"
    );
    let health = rig.hal.health();
    assert_eq!((health.error_frames, health.last_error_class), (1, 0x04));
    rig.bench.inject(1, CanEvent::Restarted).unwrap();
    assert!(rig.hal.read_state().is_ok());
    assert_eq!(rig.hal.health().bus_off_mask, 0);
}

#[test]
fn bad_motor_tables_are_rejected_naming_the_joint() {
    let mut table = motors();
    table[4].can_id = table[3].can_id;
    let (_, ports) = SimulatedMotorBench::new(
        FirstOrderRobot::new([0.0; 12]),
        motors(),
        SimulatedFirmware::Classic,
    );
    let (_, source) = latest_imu();
    let err = CanHal::new(
        &GO2,
        CanHalConfig::new(table),
        ports,
        source,
        ManualClock::new(),
    )
    .err()
    .unwrap();
    assert_eq!(
        err.to_string(),
        "CAN motor config, joint 4: CAN id used twice on this bus"
    );
}

#[test]
fn non_finite_commands_are_refused_before_any_frame_is_sent() {
    let mut rig = Rig::new(SimulatedFirmware::Classic);
    rig.hal.enter_motor_mode().unwrap();
    rig.advance();
    let before = rig.bench.replies_sent();
    let mut command = LowCommand::hold(GO2.default_position_rad, 20.0, 0.5);
    command.position_rad[3] = f64::NAN;
    let err = rig.hal.write_command(&command).unwrap_err();
    assert_eq!(
        err.to_string(),
        "robot link failed: FL_hip_joint: MIT command field position_rad is not finite"
    );
    rig.advance();
    assert_eq!(rig.bench.replies_sent(), before);
}

#[test]
fn the_lcm_imu_source_delivers_state_estimator_samples_stamped_on_receipt() {
    use dribble_hal::clock::monotonic_ns;
    use dribble_hal_can::{ImuSource, LcmImuSource};
    use dribble_hal_lcm::{LcmMessage, LcmSocket, StateEstimator};
    let port = std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let url = |t: u16, b: u16| {
        format!("udp://127.0.0.1:{t}?bind=127.0.0.1:{b}")
            .parse()
            .unwrap()
    };
    // The IMU driver publishes from an ephemeral port of this host.
    let imu_url = format!("udp://127.0.0.1:1?bind=127.0.0.1:{port}&peer=127.0.0.1:0")
        .parse()
        .unwrap();
    let mut source = LcmImuSource::subscribe(&imu_url, "state_estimator_data").unwrap();
    assert_eq!(source.latest(), None);
    let mut publisher = LcmSocket::open(&url(port, 0)).unwrap();
    let m = StateEstimator {
        quat_wxyz: [0.5, 0.5, -0.5, 0.5],
        omega_body_rad_s: [0.25, -0.5, 1.0],
        a_body_m_s2: [0.0, 0.125, 9.75],
        ..StateEstimator::default()
    };
    let mut buf = [0u8; StateEstimator::ENCODED_LEN];
    m.encode(&mut buf).unwrap();
    let sent_ns = monotonic_ns();
    publisher.publish("other_channel", &buf).unwrap();
    publisher
        .publish("state_estimator_data", &buf[..100])
        .unwrap();
    publisher.publish("state_estimator_data", &buf).unwrap();
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(3);
    let (sample, stamp_ns) = loop {
        if let Some(s) = source.latest() {
            break s;
        }
        assert!(std::time::Instant::now() < deadline, "no IMU sample");
        std::thread::sleep(std::time::Duration::from_millis(1));
    };
    assert_eq!(sample.quaternion_wxyz, [0.5, 0.5, -0.5, 0.5]);
    assert_eq!(sample.gyro_rad_s, [0.25, -0.5, 1.0]);
    assert_eq!(sample.accel_m_s2, [0.0, 0.125, 9.75]);
    assert!(stamp_ns >= sent_ns && stamp_ns <= monotonic_ns());
    assert_eq!(source.malformed(), 1);
}
