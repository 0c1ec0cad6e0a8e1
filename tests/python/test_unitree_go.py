"""The sim's side of the bridge's go2 backend (nodes/mujoco_sim/mujoco_sim/unitree_go.py): Unitree's
command CRC over the command's C layout, the refusals a Go2 makes, and the state it reports.

.venv/bin/python -m pytest tests/python/test_unitree_go.py
"""

from __future__ import annotations

import math
import struct
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path[:0] = [str(ROOT / "nodes" / "mujoco_sim"), str(ROOT / "msgs" / "python")]

from mujoco_sim import params as sim_params
from mujoco_sim import unitree_go as go
from mujoco_sim.__main__ import make_sim

import abot_msgs_py as msgs


def sdk_crc32_core(words: list[int]) -> int:
    """``crc32_core`` as Unitree's SDK 2 documents it, bit by bit over 32-bit words: the oracle."""
    crc = 0xFFFFFFFF
    for data in words:
        for bit in range(31, -1, -1):
            crc = ((crc << 1) ^ 0x04C11DB7) if crc & 0x80000000 else crc << 1
            crc &= 0xFFFFFFFF
            if (data >> bit) & 1:
                crc ^= 0x04C11DB7
    return crc


def sample_command():
    """Every field set to something distinct: the same command as
    nodes/motor_bridge/tests/unitree_go.rs's ``sample_command`` (float32 arithmetic as there)."""
    c = go.GoLowCmd()
    c.head, c.level_flag, c.frame_reserve, c.bandwidth, c.gpio = go.HEAD, go.LOWLEVEL, 3, 0x3AC0, 1
    c.sn, c.version = [0x01020304, 7], [11, 12]
    for k, m in enumerate(c.motor_cmd):
        f = np.float32(k)
        m.mode = go.MOTOR_SERVO if k < 12 else go.MOTOR_OFF
        m.q, m.dq = float(np.float32(0.1) * f), float(np.float32(-0.2) * f)
        m.tau, m.kp, m.kd = 0.5, float(np.float32(40.0) + f), 1.0
        m.reserve = [k, 0, 9]
    c.bms_cmd.off, c.bms_cmd.reserve = 0, bytes([1, 2, 3])
    c.wireless_remote, c.led, c.fan = bytes(range(40)), bytes(100 + i for i in range(12)), bytes([5, 6])
    c.reserve = 4242
    return c


def test_the_crc_is_unitrees_crc32_core_over_the_commands_c_layout():
    c = sample_command()
    data = go.pack_lowcmd(c)
    assert len(data) == 812
    words = list(struct.unpack("<203I", data))
    assert go.lowcmd_crc(c) == sdk_crc32_core(words[:-1])
    # The bridge's implementation (the crc crate's CRC-32/MPEG-2) gives the same for this command.
    assert go.lowcmd_crc(c) == 0x5A0C8EFD
    rng = np.random.default_rng(3)
    for _ in range(5):
        raw = rng.integers(0, 2**32, size=7, dtype=np.uint64).tolist()
        assert go.crc32_core(struct.pack("<7I", *raw)) == sdk_crc32_core(raw)


def test_the_c_layout_puts_each_field_where_the_sdks_struct_has_it():
    b = go.pack_lowcmd(sample_command())
    assert b[0:4] == bytes([0xFE, 0xEF, 0xFF, 3])
    assert struct.unpack_from("<4IH", b, 4) == (0x01020304, 7, 11, 12, 0x3AC0)
    for k in (0, 5, 19):
        at = 24 + 36 * k
        mode, q, dq, tau, kp, kd, r0, r1, r2 = struct.unpack_from("<B3x5f3I", b, at)
        assert (mode, kp, r0, r2) == (1 if k < 12 else 0, np.float32(40.0) + np.float32(k), k, 9)
    assert b[744:748] == bytes([0, 1, 2, 3])
    assert (b[748], b[787], b[788], b[799], b[800:802], b[802]) == (0, 39, 100, 111, bytes([5, 6]), 1)
    assert struct.unpack_from("<2I", b, 804) == (4242, 0)


def signed(c):
    c.crc = go.lowcmd_crc(c)
    return c


def test_a_good_command_becomes_the_sims_low_cmd_motor_by_motor():
    c = sample_command()
    c.motor_cmd[4].mode = go.MOTOR_OFF
    out = go.command(signed(c))
    assert not isinstance(out, str), out
    assert (out.seq, out.mode) == (4242, out.MODE_SERVO)
    m = out.motor_cmd[3]
    assert (m.q, m.kp, m.kd, m.tau_ff) == pytest.approx((0.3, 43.0, 1.0, 0.5))
    off = out.motor_cmd[4]
    assert (off.kp, off.kd, off.tau_ff) == (0.0, 0.0, 0.0)  # off: no torque
    for m in c.motor_cmd[:12]:
        m.mode = go.MOTOR_OFF
    assert go.command(signed(c)).mode == out.MODE_PASSIVE


@pytest.mark.parametrize(
    "spoil, reason",
    [
        (lambda c: setattr(c, "crc", c.crc ^ 1), "CRC"),
        (lambda c: setattr(c.motor_cmd[2], "kp", 41.5), "CRC"),  # changed after signing
        (lambda c: signed_after(c, "head", b"\x00\x00"), "head"),
        (lambda c: signed_after(c, "level_flag", 0xEE), "level_flag"),
        (lambda c: signed_after(c.motor_cmd[0], "mode", 0x0A, c), "motor mode"),
    ],
)
def test_a_command_the_robot_would_refuse_is_refused_with_the_reason(spoil, reason):
    c = signed(sample_command())
    spoil(c)
    out = go.command(c)
    assert isinstance(out, str) and reason in out, out


def signed_after(obj, field, value, cmd=None):
    setattr(obj, field, value)
    signed(cmd if cmd is not None else obj)


def test_the_state_is_the_sims_state_in_unitrees_layout():
    sim = make_sim(sim_params.parse({"params": {"backend": "go2"}}))
    s = sim.step_tick()
    g = go.state(s, 5, 1.0)
    assert (bytes(g.head), g.level_flag, g.tick) == (go.HEAD, go.LOWLEVEL, 5)
    o = s.imu_orientation
    assert g.imu_state.quaternion == [o.w, o.x, o.y, o.z]
    for src, dst in zip(s.motor_state, g.motor_state[:12], strict=True):
        assert (dst.q, dst.dq, dst.mode) == (src.q, src.dq, go.MOTOR_SERVO)
    assert g.foot_force == [round(f) for f in s.foot_force]
    roll, pitch, _ = g.imu_state.rpy
    w, x, y, z = g.imu_state.quaternion
    assert math.isclose(roll, math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y)))
    # It encodes as the DDS type the robot publishes (float32 fields: stable after one round trip).
    data = msgs.encode(g)
    assert msgs.encode(msgs.decode("unitree_go/LowState", data)) == data


def test_the_go2_backend_is_a_parameter_of_the_sim():
    assert sim_params.parse({"params": {"backend": "go2"}}).backend == "go2"
    with pytest.raises(sim_params.ParamError, match="backend"):
        sim_params.parse({"params": {"backend": "spot"}})
