"""The unitree_go Go2 low-level messages declared for Cyclone DDS's Python binding, from the
field layouts of unitree_sdk2's `include/unitree/idl/go2/*.hpp` (all @final, keyless), and an
independent implementation of their C layout and Unitree's CRC32 (Python `struct`, bitwise
`crc32_core`), used by the interop tests as the reference side."""

from dataclasses import dataclass
import struct

import cyclonedds.idl as idl
import cyclonedds.idl.annotations as annotate
import cyclonedds.idl.types as types


@dataclass
@annotate.final
class MotorCmd_(idl.IdlStruct, typename="unitree_go.msg.dds_.MotorCmd_"):
    mode: types.uint8
    q: types.float32
    dq: types.float32
    tau: types.float32
    kp: types.float32
    kd: types.float32
    reserve: types.array[types.uint32, 3]


@dataclass
@annotate.final
class BmsCmd_(idl.IdlStruct, typename="unitree_go.msg.dds_.BmsCmd_"):
    off: types.uint8
    reserve: types.array[types.uint8, 3]


@dataclass
@annotate.final
class LowCmd_(idl.IdlStruct, typename="unitree_go.msg.dds_.LowCmd_"):
    head: types.array[types.uint8, 2]
    level_flag: types.uint8
    frame_reserve: types.uint8
    sn: types.array[types.uint32, 2]
    version: types.array[types.uint32, 2]
    bandwidth: types.uint16
    motor_cmd: types.array[MotorCmd_, 20]
    bms_cmd: BmsCmd_
    wireless_remote: types.array[types.uint8, 40]
    led: types.array[types.uint8, 12]
    fan: types.array[types.uint8, 2]
    gpio: types.uint8
    reserve: types.uint32
    crc: types.uint32


@dataclass
@annotate.final
class IMUState_(idl.IdlStruct, typename="unitree_go.msg.dds_.IMUState_"):
    quaternion: types.array[types.float32, 4]
    gyroscope: types.array[types.float32, 3]
    accelerometer: types.array[types.float32, 3]
    rpy: types.array[types.float32, 3]
    temperature: types.uint8


@dataclass
@annotate.final
class MotorState_(idl.IdlStruct, typename="unitree_go.msg.dds_.MotorState_"):
    mode: types.uint8
    q: types.float32
    dq: types.float32
    ddq: types.float32
    tau_est: types.float32
    q_raw: types.float32
    dq_raw: types.float32
    ddq_raw: types.float32
    temperature: types.uint8
    lost: types.uint32
    reserve: types.array[types.uint32, 2]


@dataclass
@annotate.final
class BmsState_(idl.IdlStruct, typename="unitree_go.msg.dds_.BmsState_"):
    version_high: types.uint8
    version_low: types.uint8
    status: types.uint8
    soc: types.uint8
    current: types.int32
    cycle: types.uint16
    bq_ntc: types.array[types.uint8, 2]
    mcu_ntc: types.array[types.uint8, 2]
    cell_vol: types.array[types.uint16, 15]


@dataclass
@annotate.final
class LowState_(idl.IdlStruct, typename="unitree_go.msg.dds_.LowState_"):
    head: types.array[types.uint8, 2]
    level_flag: types.uint8
    frame_reserve: types.uint8
    sn: types.array[types.uint32, 2]
    version: types.array[types.uint32, 2]
    bandwidth: types.uint16
    imu_state: IMUState_
    motor_state: types.array[MotorState_, 20]
    bms_state: BmsState_
    foot_force: types.array[types.int16, 4]
    foot_force_est: types.array[types.int16, 4]
    tick: types.uint32
    wireless_remote: types.array[types.uint8, 40]
    bit_flag: types.uint8
    adc_reel: types.float32
    temperature_ntc1: types.uint8
    temperature_ntc2: types.uint8
    power_v: types.float32
    power_a: types.float32
    fan_frequency: types.array[types.uint16, 4]
    reserve: types.uint32
    crc: types.uint32


LOWCMD_C = "<4B4IH2x" + "B3x5f3I" * 20 + "4B" + "55Bx2I"
LOWSTATE_C = "<4B4IH2x" + "13fB3x" + "B3x7fB3xI2I" * 20 + "4BiH4B15H" + "8hI" + "40BB3xfBB2xff4HII"
assert struct.calcsize(LOWCMD_C) == 812 and struct.calcsize(LOWSTATE_C) == 1180


def lowcmd_c(m):
    v = list(m.head) + [m.level_flag, m.frame_reserve] + list(m.sn) + list(m.version) + [m.bandwidth]
    for c in m.motor_cmd:
        v += [c.mode, c.q, c.dq, c.tau, c.kp, c.kd] + list(c.reserve)
    v += [m.bms_cmd.off] + list(m.bms_cmd.reserve) + list(m.wireless_remote) + list(m.led)
    v += list(m.fan) + [m.gpio, m.reserve, m.crc]
    return struct.pack(LOWCMD_C, *v)


def lowstate_c(s):
    i = s.imu_state
    v = list(s.head) + [s.level_flag, s.frame_reserve] + list(s.sn) + list(s.version) + [s.bandwidth]
    v += list(i.quaternion) + list(i.gyroscope) + list(i.accelerometer) + list(i.rpy) + [i.temperature]
    for m in s.motor_state:
        v += [m.mode, m.q, m.dq, m.ddq, m.tau_est, m.q_raw, m.dq_raw, m.ddq_raw, m.temperature, m.lost]
        v += list(m.reserve)
    b = s.bms_state
    v += [b.version_high, b.version_low, b.status, b.soc, b.current, b.cycle] + list(b.bq_ntc)
    v += list(b.mcu_ntc) + list(b.cell_vol) + list(s.foot_force) + list(s.foot_force_est) + [s.tick]
    v += list(s.wireless_remote) + [s.bit_flag, s.adc_reel, s.temperature_ntc1, s.temperature_ntc2]
    v += [s.power_v, s.power_a] + list(s.fan_frequency) + [s.reserve, s.crc]
    return struct.pack(LOWSTATE_C, *v)


def crc32_core(data):
    """unitree_sdk2's crc32_core over the little-endian words of `data`, bit by bit."""
    crc = 0xFFFFFFFF
    for (word,) in struct.iter_unpack("<I", data):
        xbit = 1 << 31
        for _ in range(32):
            crc = ((crc << 1) ^ 0x04C11DB7) & 0xFFFFFFFF if crc & 0x80000000 else (crc << 1) & 0xFFFFFFFF
            if word & xbit:
                crc ^= 0x04C11DB7
            xbit >>= 1
    return crc


def lowcmd_crc(m):
    return crc32_core(lowcmd_c(m)[:808])


def lowstate_crc(s):
    return crc32_core(lowstate_c(s)[:1176])
