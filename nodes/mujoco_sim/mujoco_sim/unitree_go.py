"""The sim as a Unitree Go2 (``params.backend: go2``): its state goes out as ``unitree_go/LowState``
on ``rt/lowstate``, and its commands come in as ``unitree_go/LowCmd`` on ``rt/lowcmd``, checked the
way the robot checks them (head, low-level flag, motor modes, and the CRC Unitree's SDK 2
computes over the command's C layout) before they become the sim's own ``LowCmd``. The bridge's
side of the same protocol: ``nodes/motor_bridge/src/unitree_go.rs``.

- Motors: slot i is joint i of the profile's ``motor_order`` (Unitree's FR, FL, RR, RL); the 8 slots
  past the legs are not read.
- ``tick`` is the sim time in ms (the robot counts its own ms). A command's ``reserve``, which the
  robot does not read, names the ``tick`` it answers: lockstep advances on that command.
- Foot forces go out as int16 counts of the profile's ``foot_force_n_per_count``.
- The state's own CRC is left 0: the bridge, like the SDK's clients, does not check it.
"""

from __future__ import annotations

import math
import struct

import numpy as np

from abot_msgs_py import topics

GoLowState = topics.GO2_LOWSTATE.msg_type()
GoLowCmd = topics.GO2_LOWCMD.msg_type()
LowCmd = topics.TUTU_LOWCMD.msg_type()

HEAD = bytes([0xFE, 0xEF])
LOWLEVEL = 0xFF  # level_flag of a low-level frame
MOTOR_OFF, MOTOR_SERVO = 0x00, 0x01
LEG_MOTORS = 12

# LowCmd in the C layout of the SDK's LowCmd_ struct (natural alignment, little-endian), the bytes
# its CRC covers but the last 4 (the CRC itself).
_LOWCMD_C = struct.Struct(
    "<2B2B2I2IH2x"  # head[2], level_flag, frame_reserve, sn[2], version[2], bandwidth, padding
    + "B3x5f3I" * 20  # motor_cmd[20]: mode, padding, q, dq, tau, kp, kd, reserve[3]
    + "B3B"  # bms_cmd: off, reserve[3]
    + "40B12B2BBx"  # wireless_remote[40], led[12], fan[2], gpio, padding
    + "2I"  # reserve, crc
)
assert _LOWCMD_C.size == 812


def _crc_table() -> list[int]:
    table = []
    for byte in range(256):
        c = byte << 24
        for _ in range(8):
            c = ((c << 1) ^ 0x04C11DB7) if c & 0x80000000 else c << 1
        table.append(c & 0xFFFFFFFF)
    return table


_CRC_TABLE = _crc_table()


def crc32_core(data: bytes) -> int:
    """Unitree's ``crc32_core`` over ``data`` read as little-endian 32-bit words (a partial last
    word ignored): each word from its most significant bit, polynomial 0x04C11DB7 from 0xFFFFFFFF,
    no final XOR (CRC-32/MPEG-2 over each word's big-endian bytes)."""
    n = len(data) // 4 * 4
    crc = 0xFFFFFFFF
    for b in np.frombuffer(data[:n], dtype="<u4").byteswap().tobytes():
        crc = ((crc << 8) & 0xFFFFFFFF) ^ _CRC_TABLE[(crc >> 24) ^ b]
    return crc


def pack_lowcmd(cmd) -> bytes:
    """The command in the SDK's C layout (what its CRC reads)."""
    values: list = [*cmd.head, cmd.level_flag, cmd.frame_reserve, *cmd.sn, *cmd.version, cmd.bandwidth]
    for m in cmd.motor_cmd:
        values += [m.mode, m.q, m.dq, m.tau, m.kp, m.kd, *m.reserve]
    values += [cmd.bms_cmd.off, *cmd.bms_cmd.reserve, *cmd.wireless_remote, *cmd.led, *cmd.fan, cmd.gpio]
    values += [cmd.reserve, cmd.crc]
    return _LOWCMD_C.pack(*values)


def lowcmd_crc(cmd) -> int:
    """The CRC a command must carry (the SDK's ``get_crc``)."""
    return crc32_core(pack_lowcmd(cmd)[:-4])


def command(cmd):
    """The sim's ``LowCmd`` for the robot's command (``seq``: the tick it answers), or the reason
    the robot refuses it (a string)."""
    if bytes(cmd.head) != HEAD:
        return f"head {bytes(cmd.head).hex()}, not {HEAD.hex()}"
    if cmd.level_flag != LOWLEVEL:
        return f"level_flag 0x{cmd.level_flag:02X}, not 0x{LOWLEVEL:02X} (low level)"
    expected = lowcmd_crc(cmd)
    if cmd.crc != expected:
        return f"CRC 0x{cmd.crc:08X}, expected 0x{expected:08X}"
    legs = cmd.motor_cmd[:LEG_MOTORS]
    unknown = sorted({m.mode for m in legs} - {MOTOR_OFF, MOTOR_SERVO})
    if unknown:
        return f"unknown motor mode(s) {unknown}"
    out = LowCmd()
    out.seq = cmd.reserve
    out.mode = LowCmd.MODE_SERVO if any(m.mode == MOTOR_SERVO for m in legs) else LowCmd.MODE_PASSIVE
    for m, o in zip(legs, out.motor_cmd, strict=True):
        if m.mode == MOTOR_SERVO:  # off: the zero command, no torque
            o.q, o.dq, o.kp, o.kd, o.tau_ff = m.q, m.dq, m.kp, m.kd, m.tau
    return out


def state(s, tick_ms: int, foot_force_n_per_count: float):
    """The robot's ``unitree_go/LowState`` for the sim's ``LowState`` ``s`` (robot order)."""
    g = GoLowState()
    g.head, g.level_flag, g.tick = HEAD, LOWLEVEL, tick_ms & 0xFFFFFFFF
    o = s.imu_orientation
    imu = g.imu_state
    imu.quaternion = [o.w, o.x, o.y, o.z]
    gyro, acc = s.imu_angular_velocity, s.imu_linear_acceleration
    imu.gyroscope, imu.accelerometer = [gyro.x, gyro.y, gyro.z], [acc.x, acc.y, acc.z]
    imu.rpy = list(_rpy(o.w, o.x, o.y, o.z))
    for src, dst in zip(s.motor_state, g.motor_state[:LEG_MOTORS], strict=True):
        dst.mode = MOTOR_SERVO
        dst.q, dst.dq, dst.tau_est = src.q, src.dq, src.tau_est
        dst.temperature = int(round(src.temperature))
    g.foot_force = [int(np.clip(round(f / foot_force_n_per_count), -32768, 32767)) for f in s.foot_force]
    return g


def _rpy(w: float, x: float, y: float, z: float) -> tuple[float, float, float]:
    """Roll, pitch, yaw (ZYX) of a unit quaternion."""
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw
