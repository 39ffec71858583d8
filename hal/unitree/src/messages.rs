//! `unitree_go::msg::dds_::LowCmd_` and `LowState_` with their sub-structs, field by field as
//! unitree_sdk2 declares them (`include/unitree/idl/go2/*.hpp`), and their encodings
//! ([`crate::wire`]).
//!
//! C-layout offsets (the CRC's input): `LowCmd_` is 812 bytes (`motor_cmd` at 24, stride 36;
//! `bms_cmd` 744; `wireless_remote` 748; `led` 788; `fan` 800; `gpio` 802; `reserve` 804; `crc`
//! 808). `LowState_` is 1180 bytes (`imu_state` 24; `motor_state` 80, stride 48; `bms_state`
//! 1040; `foot_force` 1084; `foot_force_est` 1092; `tick` 1100; `wireless_remote` 1104;
//! `bit_flag` 1144; `adc_reel` 1148; `temperature_ntc1/2` 1152/1153; `power_v` 1156; `power_a`
//! 1160; `fan_frequency` 1164; `reserve` 1172; `crc` 1176).

use crate::crc::crc32_words;
use crate::wire::{Cursor, Encoding, WireError};

/// Motors in the arrays (the Go2 uses the first 12, in SDK joint order).
pub const MOTOR_SLOTS: usize = 20;
/// Bytes of the wireless-remote block.
pub const REMOTE_LEN: usize = 40;

/// `head` of every low-level message.
pub const HEAD: [u8; 2] = [0xFE, 0xEF];
/// `level_flag` of a low-level command (0xEE would be high level).
pub const LEVEL_LOW: u8 = 0xFF;
/// `MotorCmd_::mode` that enables the motor's servo (FOC) loop.
pub const MODE_SERVO: u8 = 0x01;
/// Position target that disables the position loop (`PosStopF`).
pub const POS_STOP_F: f32 = 2.146e9;
/// Velocity target that disables the velocity loop (`VelStopF`).
pub const VEL_STOP_F: f32 = 16000.0;

/// One field walk in any layout; each message implements it once.
pub trait Message: Copy {
    /// The DDS type name.
    const TYPE_NAME: &'static str;
    /// Bytes of the C struct.
    const C_LEN: usize;
    /// A zeroed value.
    const ZERO: Self;

    /// Read or write every field in order.
    fn walk(&mut self, c: &mut Cursor<'_>) -> Result<(), WireError>;

    /// The `crc` field.
    fn crc(&self) -> u32;
    /// Set the `crc` field.
    fn set_crc(&mut self, crc: u32);

    /// Write the struct into `out` in `encoding`; the number of bytes written.
    fn encode(&self, out: &mut [u8], encoding: Encoding) -> Result<usize, WireError> {
        let mut copy = *self;
        let mut c = Cursor::writer(Self::TYPE_NAME, out, encoding);
        copy.walk(&mut c)?;
        c.finish(4)
    }

    /// Read the struct from `bytes` in `encoding`.
    fn decode(bytes: &[u8], encoding: Encoding) -> Result<Self, WireError> {
        let mut value = Self::ZERO;
        let mut c = Cursor::reader(Self::TYPE_NAME, bytes, encoding);
        value.walk(&mut c)?;
        c.finish(4)?;
        Ok(value)
    }

    /// Unitree's CRC of this message: over the C struct without its trailing `crc` word.
    fn compute_crc(&self) -> u32 {
        let mut buf = [0u8; LowState::C_LEN_MAX];
        let n = self.encode(&mut buf, Encoding::C).unwrap_or(0);
        crc32_words(&buf[..n.saturating_sub(4)])
    }

    /// Whether the `crc` field matches the content.
    fn crc_ok(&self) -> bool {
        self.crc() == self.compute_crc()
    }
}

/// `MotorCmd_`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MotorCmd {
    /// 0x01 servo, 0x00 stop.
    pub mode: u8,
    /// Position target, rad.
    pub q: f32,
    /// Velocity target, rad/s.
    pub dq: f32,
    /// Feed-forward torque, N·m.
    pub tau: f32,
    /// Position gain.
    pub kp: f32,
    /// Velocity gain.
    pub kd: f32,
    /// Reserved.
    pub reserve: [u32; 3],
}

impl MotorCmd {
    const ZERO: Self = Self {
        mode: 0,
        q: 0.0,
        dq: 0.0,
        tau: 0.0,
        kp: 0.0,
        kd: 0.0,
        reserve: [0; 3],
    };
    /// XCDR2 / C size.
    const LEN: usize = 36;

    /// A motor slot as unitree_sdk2's `InitLowCmd` leaves it: servo mode, loops disabled.
    pub const DISABLED: Self = Self {
        mode: MODE_SERVO,
        q: POS_STOP_F,
        dq: VEL_STOP_F,
        ..Self::ZERO
    };

    fn walk(&mut self, c: &mut Cursor<'_>) -> Result<(), WireError> {
        c.open("motor_cmd", 4)?;
        c.u8("motor_cmd.mode", &mut self.mode)?;
        c.f32("motor_cmd.q", &mut self.q)?;
        c.f32("motor_cmd.dq", &mut self.dq)?;
        c.f32("motor_cmd.tau", &mut self.tau)?;
        c.f32("motor_cmd.kp", &mut self.kp)?;
        c.f32("motor_cmd.kd", &mut self.kd)?;
        for r in &mut self.reserve {
            c.u32("motor_cmd.reserve", r)?;
        }
        c.close("motor_cmd", 4)
    }
}

/// `LowCmd_`: the command to every motor, on `rt/lowcmd`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LowCmd {
    /// 0xFE, 0xEF.
    pub head: [u8; 2],
    /// 0xFF low level.
    pub level_flag: u8,
    /// Reserved.
    pub frame_reserve: u8,
    /// Serial number.
    pub sn: [u32; 2],
    /// Version.
    pub version: [u32; 2],
    /// Bandwidth.
    pub bandwidth: u16,
    /// The motors, SDK order in 0..12.
    pub motor_cmd: [MotorCmd; MOTOR_SLOTS],
    /// `bms_cmd.off`.
    pub bms_off: u8,
    /// `bms_cmd.reserve`.
    pub bms_reserve: [u8; 3],
    /// Remote block (unused in commands).
    pub wireless_remote: [u8; REMOTE_LEN],
    /// LEDs.
    pub led: [u8; 12],
    /// Fans.
    pub fan: [u8; 2],
    /// GPIO.
    pub gpio: u8,
    /// Reserved.
    pub reserve: u32,
    /// CRC of the C struct before this field.
    pub crc: u32,
}

impl LowCmd {
    /// What unitree_sdk2's `InitLowCmd` sends: head, low level, every motor disabled (test
    /// vector A without its CRC).
    pub const INIT: Self = Self {
        head: HEAD,
        level_flag: LEVEL_LOW,
        motor_cmd: [MotorCmd::DISABLED; MOTOR_SLOTS],
        ..<Self as Message>::ZERO
    };
}

fn bytes<const N: usize>(
    c: &mut Cursor<'_>,
    field: &'static str,
    b: &mut [u8; N],
) -> Result<(), WireError> {
    b.iter_mut().try_for_each(|x| c.u8(field, x))
}

impl Message for LowCmd {
    const TYPE_NAME: &'static str = "unitree_go::msg::dds_::LowCmd_";
    const C_LEN: usize = 812;
    const ZERO: Self = Self {
        head: [0; 2],
        level_flag: 0,
        frame_reserve: 0,
        sn: [0; 2],
        version: [0; 2],
        bandwidth: 0,
        motor_cmd: [MotorCmd::ZERO; MOTOR_SLOTS],
        bms_off: 0,
        bms_reserve: [0; 3],
        wireless_remote: [0; REMOTE_LEN],
        led: [0; 12],
        fan: [0; 2],
        gpio: 0,
        reserve: 0,
        crc: 0,
    };

    fn walk(&mut self, c: &mut Cursor<'_>) -> Result<(), WireError> {
        bytes(c, "head", &mut self.head)?;
        c.u8("level_flag", &mut self.level_flag)?;
        c.u8("frame_reserve", &mut self.frame_reserve)?;
        self.sn.iter_mut().try_for_each(|x| c.u32("sn", x))?;
        self.version
            .iter_mut()
            .try_for_each(|x| c.u32("version", x))?;
        c.u16("bandwidth", &mut self.bandwidth)?;
        c.struct_array("motor_cmd", MOTOR_SLOTS, MotorCmd::LEN)?;
        for m in &mut self.motor_cmd {
            m.walk(c)?;
        }
        c.open("bms_cmd", 1)?;
        c.u8("bms_cmd.off", &mut self.bms_off)?;
        bytes(c, "bms_cmd.reserve", &mut self.bms_reserve)?;
        c.close("bms_cmd", 1)?;
        bytes(c, "wireless_remote", &mut self.wireless_remote)?;
        bytes(c, "led", &mut self.led)?;
        bytes(c, "fan", &mut self.fan)?;
        c.u8("gpio", &mut self.gpio)?;
        c.u32("reserve", &mut self.reserve)?;
        c.u32("crc", &mut self.crc)
    }

    fn crc(&self) -> u32 {
        self.crc
    }

    fn set_crc(&mut self, crc: u32) {
        self.crc = crc;
    }
}

/// `IMUState_`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ImuState {
    /// Orientation (w, x, y, z).
    pub quaternion: [f32; 4],
    /// Angular velocity, rad/s.
    pub gyroscope: [f32; 3],
    /// Specific force, m/s².
    pub accelerometer: [f32; 3],
    /// Roll, pitch, yaw, rad.
    pub rpy: [f32; 3],
    /// °C.
    pub temperature: u8,
}

impl ImuState {
    const ZERO: Self = Self {
        quaternion: [0.0; 4],
        gyroscope: [0.0; 3],
        accelerometer: [0.0; 3],
        rpy: [0.0; 3],
        temperature: 0,
    };

    fn walk(&mut self, c: &mut Cursor<'_>) -> Result<(), WireError> {
        c.open("imu_state", 4)?;
        for (name, v) in [
            ("imu_state.quaternion", &mut self.quaternion[..]),
            ("imu_state.gyroscope", &mut self.gyroscope[..]),
            ("imu_state.accelerometer", &mut self.accelerometer[..]),
            ("imu_state.rpy", &mut self.rpy[..]),
        ] {
            v.iter_mut().try_for_each(|x| c.f32(name, x))?;
        }
        c.u8("imu_state.temperature", &mut self.temperature)?;
        c.close("imu_state", 4)
    }
}

/// `MotorState_`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MotorState {
    /// Motor mode.
    pub mode: u8,
    /// Position, rad.
    pub q: f32,
    /// Velocity, rad/s.
    pub dq: f32,
    /// Acceleration, rad/s².
    pub ddq: f32,
    /// Estimated torque, N·m.
    pub tau_est: f32,
    /// Raw position.
    pub q_raw: f32,
    /// Raw velocity.
    pub dq_raw: f32,
    /// Raw acceleration.
    pub ddq_raw: f32,
    /// °C.
    pub temperature: u8,
    /// Lost-frame counter.
    pub lost: u32,
    /// Reserved.
    pub reserve: [u32; 2],
}

impl MotorState {
    const ZERO: Self = Self {
        mode: 0,
        q: 0.0,
        dq: 0.0,
        ddq: 0.0,
        tau_est: 0.0,
        q_raw: 0.0,
        dq_raw: 0.0,
        ddq_raw: 0.0,
        temperature: 0,
        lost: 0,
        reserve: [0; 2],
    };
    const LEN: usize = 48;

    fn walk(&mut self, c: &mut Cursor<'_>) -> Result<(), WireError> {
        c.open("motor_state", 4)?;
        c.u8("motor_state.mode", &mut self.mode)?;
        c.f32("motor_state.q", &mut self.q)?;
        c.f32("motor_state.dq", &mut self.dq)?;
        c.f32("motor_state.ddq", &mut self.ddq)?;
        c.f32("motor_state.tau_est", &mut self.tau_est)?;
        c.f32("motor_state.q_raw", &mut self.q_raw)?;
        c.f32("motor_state.dq_raw", &mut self.dq_raw)?;
        c.f32("motor_state.ddq_raw", &mut self.ddq_raw)?;
        c.u8("motor_state.temperature", &mut self.temperature)?;
        c.u32("motor_state.lost", &mut self.lost)?;
        for r in &mut self.reserve {
            c.u32("motor_state.reserve", r)?;
        }
        c.close("motor_state", 4)
    }
}

/// `BmsState_`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct BmsState {
    /// Firmware version, high byte.
    pub version_high: u8,
    /// Firmware version, low byte.
    pub version_low: u8,
    /// Status.
    pub status: u8,
    /// State of charge, %.
    pub soc: u8,
    /// Current, mA.
    pub current: i32,
    /// Charge cycles.
    pub cycle: u16,
    /// Temperatures.
    pub bq_ntc: [u8; 2],
    /// Temperatures.
    pub mcu_ntc: [u8; 2],
    /// Cell voltages, mV.
    pub cell_vol: [u16; 15],
}

impl BmsState {
    const ZERO: Self = Self {
        version_high: 0,
        version_low: 0,
        status: 0,
        soc: 0,
        current: 0,
        cycle: 0,
        bq_ntc: [0; 2],
        mcu_ntc: [0; 2],
        cell_vol: [0; 15],
    };

    fn walk(&mut self, c: &mut Cursor<'_>) -> Result<(), WireError> {
        c.open("bms_state", 4)?;
        c.u8("bms_state.version_high", &mut self.version_high)?;
        c.u8("bms_state.version_low", &mut self.version_low)?;
        c.u8("bms_state.status", &mut self.status)?;
        c.u8("bms_state.soc", &mut self.soc)?;
        c.i32("bms_state.current", &mut self.current)?;
        c.u16("bms_state.cycle", &mut self.cycle)?;
        bytes(c, "bms_state.bq_ntc", &mut self.bq_ntc)?;
        bytes(c, "bms_state.mcu_ntc", &mut self.mcu_ntc)?;
        self.cell_vol
            .iter_mut()
            .try_for_each(|x| c.u16("bms_state.cell_vol", x))?;
        c.close("bms_state", 4)
    }
}

/// `LowState_`: the robot's measured state, on `rt/lowstate`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LowState {
    /// 0xFE, 0xEF.
    pub head: [u8; 2],
    /// Level flag.
    pub level_flag: u8,
    /// Reserved.
    pub frame_reserve: u8,
    /// Serial number.
    pub sn: [u32; 2],
    /// Version.
    pub version: [u32; 2],
    /// Bandwidth.
    pub bandwidth: u16,
    /// The IMU.
    pub imu_state: ImuState,
    /// The motors, SDK order in 0..12.
    pub motor_state: [MotorState; MOTOR_SLOTS],
    /// The battery.
    pub bms_state: BmsState,
    /// Foot contact sensors, raw (FR, FL, RR, RL).
    pub foot_force: [i16; 4],
    /// Estimated foot forces.
    pub foot_force_est: [i16; 4],
    /// Millisecond tick of the motion controller.
    pub tick: u32,
    /// The wireless remote's raw block.
    pub wireless_remote: [u8; REMOTE_LEN],
    /// Flags.
    pub bit_flag: u8,
    /// ADC.
    pub adc_reel: f32,
    /// Temperature.
    pub temperature_ntc1: u8,
    /// Temperature.
    pub temperature_ntc2: u8,
    /// Battery voltage, V.
    pub power_v: f32,
    /// Battery current, A.
    pub power_a: f32,
    /// Fan speeds.
    pub fan_frequency: [u16; 4],
    /// Reserved.
    pub reserve: u32,
    /// CRC of the C struct before this field.
    pub crc: u32,
}

impl LowState {
    /// The largest C struct of the two messages (a scratch buffer for the CRC).
    pub const C_LEN_MAX: usize = 1180;
}

impl Message for LowState {
    const TYPE_NAME: &'static str = "unitree_go::msg::dds_::LowState_";
    const C_LEN: usize = 1180;
    const ZERO: Self = Self {
        head: [0; 2],
        level_flag: 0,
        frame_reserve: 0,
        sn: [0; 2],
        version: [0; 2],
        bandwidth: 0,
        imu_state: ImuState::ZERO,
        motor_state: [MotorState::ZERO; MOTOR_SLOTS],
        bms_state: BmsState::ZERO,
        foot_force: [0; 4],
        foot_force_est: [0; 4],
        tick: 0,
        wireless_remote: [0; REMOTE_LEN],
        bit_flag: 0,
        adc_reel: 0.0,
        temperature_ntc1: 0,
        temperature_ntc2: 0,
        power_v: 0.0,
        power_a: 0.0,
        fan_frequency: [0; 4],
        reserve: 0,
        crc: 0,
    };

    fn walk(&mut self, c: &mut Cursor<'_>) -> Result<(), WireError> {
        bytes(c, "head", &mut self.head)?;
        c.u8("level_flag", &mut self.level_flag)?;
        c.u8("frame_reserve", &mut self.frame_reserve)?;
        self.sn.iter_mut().try_for_each(|x| c.u32("sn", x))?;
        self.version
            .iter_mut()
            .try_for_each(|x| c.u32("version", x))?;
        c.u16("bandwidth", &mut self.bandwidth)?;
        self.imu_state.walk(c)?;
        c.struct_array("motor_state", MOTOR_SLOTS, MotorState::LEN)?;
        for m in &mut self.motor_state {
            m.walk(c)?;
        }
        self.bms_state.walk(c)?;
        self.foot_force
            .iter_mut()
            .try_for_each(|x| c.i16("foot_force", x))?;
        self.foot_force_est
            .iter_mut()
            .try_for_each(|x| c.i16("foot_force_est", x))?;
        c.u32("tick", &mut self.tick)?;
        bytes(c, "wireless_remote", &mut self.wireless_remote)?;
        c.u8("bit_flag", &mut self.bit_flag)?;
        c.f32("adc_reel", &mut self.adc_reel)?;
        c.u8("temperature_ntc1", &mut self.temperature_ntc1)?;
        c.u8("temperature_ntc2", &mut self.temperature_ntc2)?;
        c.f32("power_v", &mut self.power_v)?;
        c.f32("power_a", &mut self.power_a)?;
        self.fan_frequency
            .iter_mut()
            .try_for_each(|x| c.u16("fan_frequency", x))?;
        c.u32("reserve", &mut self.reserve)?;
        c.u32("crc", &mut self.crc)
    }

    fn crc(&self) -> u32 {
        self.crc
    }

    fn set_crc(&mut self, crc: u32) {
        self.crc = crc;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn c_layout_lengths_and_offsets() {
        let mut buf = [0u8; 1180];
        assert_eq!(LowCmd::INIT.encode(&mut buf, Encoding::C), Ok(812));
        let mut cmd = LowCmd::INIT;
        cmd.motor_cmd[1].q = 1.0;
        cmd.gpio = 0xAB;
        cmd.crc = 0x0102_0304;
        cmd.encode(&mut buf, Encoding::C).unwrap();
        assert_eq!(buf[24], MODE_SERVO);
        assert_eq!(&buf[60 + 4..60 + 8], &1.0f32.to_le_bytes());
        assert_eq!(buf[802], 0xAB);
        assert_eq!(&buf[808..812], &0x0102_0304u32.to_le_bytes());
        let mut state = LowState::ZERO;
        state.imu_state.temperature = 9;
        state.motor_state[2].lost = 7;
        state.bms_state.cell_vol[14] = 0x1122;
        state.foot_force[3] = -2;
        state.tick = 5;
        state.wireless_remote[0] = 0x55;
        state.bit_flag = 3;
        state.temperature_ntc2 = 4;
        state.fan_frequency[3] = 6;
        state.crc = 0xA1B2_C3D4;
        assert_eq!(state.encode(&mut buf, Encoding::C), Ok(1180));
        assert_eq!(buf[76], 9);
        assert_eq!(
            &buf[80 + 2 * 48 + 36..80 + 2 * 48 + 40],
            &7u32.to_le_bytes()
        );
        assert_eq!(&buf[1040 + 42..1040 + 44], &0x1122u16.to_le_bytes());
        assert_eq!(&buf[1090..1092], &(-2i16).to_le_bytes());
        assert_eq!(&buf[1100..1104], &5u32.to_le_bytes());
        assert_eq!(buf[1104], 0x55);
        assert_eq!(buf[1144], 3);
        assert_eq!(buf[1153], 4);
        assert_eq!(&buf[1170..1172], &6u16.to_le_bytes());
        assert_eq!(&buf[1176..1180], &0xA1B2_C3D4u32.to_le_bytes());
    }

    #[test]
    fn xcdr1_places_the_first_motor_after_bandwidth() {
        let mut buf = [0u8; 1180];
        let mut cmd = LowCmd::INIT;
        cmd.bandwidth = 0x1234;
        assert_eq!(cmd.encode(&mut buf, Encoding::XCDR1_LE), Ok(808));
        assert_eq!(&buf[20..22], &[0x34, 0x12]);
        assert_eq!(buf[22], MODE_SERVO);
        assert_eq!(&buf[24..28], &POS_STOP_F.to_le_bytes());
        let back = LowCmd::decode(&buf[..808], Encoding::XCDR1_LE).unwrap();
        assert_eq!(back, cmd);
    }
}
