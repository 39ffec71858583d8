"""A Cyclone DDS peer for the unitree backend's interop test (run with CYCLONEDDS_URI pinned
to the loopback interface, no multicast).

argv: domain id. stdin: JSON {"commands": N, "states": [...], "period_s": s}. The peer reads N
LowCmd_ samples from rt/lowcmd (checking each CRC with its own implementation), then publishes
each state of "states" on rt/lowstate (fields given in JSON; "crc": "good" fills the right CRC,
"bad" a wrong one), and prints JSON {"commands": [...], "representation": ...} on stdout."""

import json
import sys
import time

from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic

import unitree_go_idl as u


def motor_state(fields):
    q, dq, tau = (float(fields[k]) for k in ("q", "dq", "tau_est"))
    return u.MotorState_(mode=1, q=q, dq=dq, ddq=0.0, tau_est=tau, q_raw=q, dq_raw=dq, ddq_raw=0.0,
                         temperature=30, lost=0, reserve=[0, 0])


def low_state(spec):
    motors = [motor_state(m) for m in spec["motors"]]
    motors += [motor_state({"q": 0.0, "dq": 0.0, "tau_est": 0.0})] * (20 - len(motors))
    s = u.LowState_(
        head=[0xFE, 0xEF], level_flag=0xFF, frame_reserve=0, sn=[0, 0], version=[0, 0], bandwidth=0,
        imu_state=u.IMUState_(quaternion=spec["quaternion"], gyroscope=spec["gyroscope"],
                              accelerometer=spec["accelerometer"], rpy=[0.0, 0.0, 0.0], temperature=40),
        motor_state=motors,
        bms_state=u.BmsState_(version_high=1, version_low=2, status=0, soc=80, current=-1200, cycle=3,
                              bq_ntc=[25, 26], mcu_ntc=[27, 28], cell_vol=[3700] * 15),
        foot_force=spec["foot_force"], foot_force_est=[0, 0, 0, 0], tick=spec["tick"],
        wireless_remote=spec["wireless_remote"], bit_flag=0, adc_reel=0.0, temperature_ntc1=30,
        temperature_ntc2=31, power_v=25.2, power_a=1.5, fan_frequency=[0, 0, 0, 0], reserve=0, crc=0)
    s.crc = u.lowstate_crc(s) ^ (0 if spec["crc"] == "good" else 0xFFFF)
    return s


def main():
    domain = int(sys.argv[1])
    req = json.load(sys.stdin)
    dp = DomainParticipant(domain)
    reader = DataReader(dp, Topic(dp, "rt/lowcmd", u.LowCmd_),
                        qos=Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(1)))
    writer = DataWriter(dp, Topic(dp, "rt/lowstate", u.LowState_),
                        qos=Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(1)))
    print(json.dumps({"ready": True}), flush=True)
    commands = []
    deadline = time.monotonic() + 20.0
    while len(commands) < req["commands"] and time.monotonic() < deadline:
        for m in reader.take(N=16):
            commands.append({
                "crc_ok": m.crc == u.lowcmd_crc(m),
                "crc": m.crc,
                "head": list(m.head), "level_flag": m.level_flag,
                "motors": [{"mode": c.mode, "q": c.q, "dq": c.dq, "tau": c.tau, "kp": c.kp, "kd": c.kd}
                           for c in m.motor_cmd],
            })
        time.sleep(0.001)
    for spec in req["states"]:
        writer.write(low_state(spec))
        time.sleep(req["period_s"])
    print(json.dumps({"commands": commands[-4:], "count": len(commands)}), flush=True)


main()
