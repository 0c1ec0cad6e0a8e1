"""Tests of the MuJoCo sim node (nodes/mujoco_sim): model, core Sim, parameters, DDS lockstep.

.venv/bin/python -m pytest tests/python/test_mujoco_sim.py -s   # -s prints the measured speeds
"""

from __future__ import annotations

import hashlib
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path[:0] = [str(ROOT / "nodes" / "mujoco_sim"), str(ROOT / "msgs" / "python")]
# Loopback-only DDS, set before cyclonedds starts (the node's package does the same for itself).
os.environ.setdefault("CYCLONEDDS_URI", (ROOT / "launch_configs" / "cyclonedds-loopback.xml").as_uri())

import mujoco
import numpy as np
import yaml
from cyclonedds.domain import DomainParticipant
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from mujoco_sim import params as sim_params
from mujoco_sim.model import build_model, joint_efforts
from mujoco_sim.sim import TICK_S, UNITREE_JOINT_ORDER, LowCmd, Sim, SimConfig

import abot_msgs_py as msgs
from abot_msgs_py import topics
from abot_msgs_py.profile import RobotProfile

PROFILE = RobotProfile.load()
NOMINAL = np.array(PROFILE.pose("nominal", UNITREE_JOINT_ORDER))  # in the sim's (the driver's) order
STAND_KP, STAND_KD = PROFILE.stand_kp, PROFILE.stand_kd
NOMINAL_HEIGHT = 0.3333  # urdf/README.md: base above flat ground at the nominal pose
URDF_EFFORT = {"hip": 23.7, "thigh": 23.7, "calf": 45.4}


# --- helpers ----------------------------------------------------------------------------------------


def servo_cmd(seq: int, q, kp: float, kd: float, tau_ff=None):
    cmd = LowCmd()
    cmd.seq, cmd.mode = seq, LowCmd.MODE_SERVO
    ff = np.zeros(12) if tau_ff is None else tau_ff
    for i, m in enumerate(cmd.motor_cmd):
        m.q, m.kp, m.kd, m.tau_ff = float(q[i]), kp, kd, float(ff[i])
    return cmd


class GravityFF:
    """Stance feedforward tau = -J_foot^T (0, 0, m g / 4) at a joint configuration, base upright:
    the torque that carries a quarter of the weight per foot (the leg masses are neglected)."""

    def __init__(self, sim: Sim) -> None:
        self.sim = sim
        self.model = build_model()
        self.data = mujoco.MjData(self.model)
        self.weight = float(self.model.body_subtreemass[self.model.body("base").id]) * 9.81

    def __call__(self, q_robot: np.ndarray) -> np.ndarray:
        m, d = self.model, self.data
        d.qpos[:] = 0.0
        d.qpos[3] = 1.0
        d.qpos[self.sim.qadr] = q_robot
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        tau = np.zeros(m.nv)
        jac = np.zeros((3, m.nv))
        for foot in self.sim.cfg.foot_names:
            mujoco.mj_jacBody(m, d, jac, None, m.body(foot).id)
            tau -= jac.T @ np.array([0.0, 0.0, self.weight / 4])
        return tau[self.sim.dadr]


def stand_up_cmds(sim: Sim, ticks: int, ramp_s: float = 2.0, kp: float = STAND_KP, kd: float = STAND_KD):
    """Yields the stand-up LowCmd of each tick: smoothstep from the boot pose to the nominal pose
    over ramp_s, gravity feedforward scaled in with the same ramp, then hold."""
    ff = GravityFF(sim)
    q0 = sim.joint_positions()
    for k in range(ticks):
        a = min(1.0, k * TICK_S / ramp_s)
        a = a * a * (3 - 2 * a)
        q = (1 - a) * q0 + a * NOMINAL
        yield servo_cmd(k, q, kp, kd, a * ff(q))


def state_hash(states) -> str:
    h = hashlib.sha256()
    for s in states:
        h.update(msgs.encode(s))
    return h.hexdigest()


# --- model ------------------------------------------------------------------------------------------


def test_model_actuators_by_name_with_urdf_efforts():
    model = build_model()
    assert model.nu == 12
    efforts = joint_efforts(model)
    assert set(efforts) == set(UNITREE_JOINT_ORDER)
    for name, effort in efforts.items():
        assert effort == pytest.approx(URDF_EFFORT[name.split("_")[1]])
        act = model.actuator(name)
        # Each actuator drives the joint of its own name, and its force is clamped to the effort.
        assert model.joint(int(model.actuator_trnid[act.id, 0])).name == name
        assert model.actuator_forcelimited[act.id]
    assert model.opt.timestep == pytest.approx(0.001)


def test_robot_order_maps_by_name():
    sim = Sim()
    for i, name in enumerate(UNITREE_JOINT_ORDER):
        assert sim.model.actuator(int(sim.act[i])).name == name
    state = sim.lowstate()
    q_by_name = {n: sim.data.joint(n).qpos[0] for n in UNITREE_JOINT_ORDER}
    assert [m.q for m in state.motor_state] == [q_by_name[n] for n in UNITREE_JOINT_ORDER]
    assert list(state.foot_names) == list(PROFILE.foot_order)


# --- core sim ---------------------------------------------------------------------------------------


def test_boot_lying_passive_stays_on_ground():
    sim = Sim()
    z0 = sim.ground_truth().pos[2]
    assert z0 < 0.1, "boots lying on the floor"
    for _ in range(200):  # 1 s, no command
        state = sim.step_tick(None)
    gt = sim.ground_truth()
    assert state.seq == 200 and state.header.stamp.sec == 1 and state.header.stamp.nanosec == 0
    assert abs(gt.pos[2] - z0) < 0.005
    assert np.all(sim.data.actuator_force == 0.0), "motors off"
    assert np.all(np.isfinite(sim.data.qpos)) and np.all(np.isfinite(sim.data.qvel))
    # Resting: the IMU reads gravity's reaction, about +g along its z.
    assert state.imu_linear_acceleration.z == pytest.approx(9.81, abs=0.2)


def test_a_robot_on_its_back_is_righted_where_it_lies_and_can_stand_up_again():
    """/sim/right (abot soak's helping hand): on its belly, legs folded, heading and place kept."""
    sim = Sim()
    d = sim.data
    d.qpos[0:2] = [0.7, -0.4]
    # On its back, heading 1 rad: yaw 1 rad, then roll 180 deg about the body's x axis.
    d.qpos[3:7] = [0.0, math.cos(0.5), math.sin(0.5), 0.0]
    mujoco.mj_forward(sim.model, d)
    assert math.degrees(sim.ground_truth().tilt_rad()) > 179.0
    sim.right()
    for _ in range(100):  # 0.5 s, motors off
        sim.step_tick(None)
    gt = sim.ground_truth()
    heading = math.atan2(2 * (gt.quat_wxyz[0] * gt.quat_wxyz[3]), 1 - 2 * gt.quat_wxyz[3] ** 2)
    assert math.degrees(gt.tilt_rad()) < 3.0 and gt.pos[2] < 0.1
    assert gt.pos[0:2] == pytest.approx([0.7, -0.4], abs=0.02)
    assert heading == pytest.approx(1.0, abs=0.05)
    for cmd in stand_up_cmds(sim, ticks=600):
        sim.step_tick(cmd)
    assert abs(sim.ground_truth().pos[2] - NOMINAL_HEIGHT) < 0.02


def test_stands_up_with_pd_and_gravity_feedforward():
    sim = Sim()
    t0 = time.perf_counter()
    for cmd in stand_up_cmds(sim, ticks=600):  # 3 s
        sim.step_tick(cmd)
    ticks_per_s = 600 / (time.perf_counter() - t0)
    gt = sim.ground_truth()
    print(f"\nstand: height {gt.pos[2]:.4f} m, tilt {math.degrees(gt.tilt_rad()):.2f} deg")
    print(f"core with stand-up controller: {ticks_per_s:.0f} ticks/s = RTF {ticks_per_s * TICK_S:.1f}")
    assert abs(gt.pos[2] - NOMINAL_HEIGHT) < 0.02
    assert math.degrees(gt.tilt_rad()) < 3.0
    assert all(f > 5.0 for f in sim.lowstate().foot_force), "all four feet carry weight"


def test_bare_core_speed():
    sim = Sim()
    cmd = servo_cmd(0, sim.joint_positions(), 20.0, 0.5)
    t0 = time.perf_counter()
    for _ in range(400):
        sim.step_tick(cmd)
    ticks_per_s = 400 / (time.perf_counter() - t0)
    print(f"\nbare core: {ticks_per_s:.0f} ticks/s = RTF {ticks_per_s * TICK_S:.1f} (200 ticks/s = RTF 1)")
    assert ticks_per_s > 200


def test_deterministic():
    def run():
        sim = Sim()
        return [sim.step_tick(cmd) for cmd in stand_up_cmds(sim, ticks=200)]

    assert state_hash(run()) == state_hash(run())


def test_nan_command_rejected_and_damped():
    sim = Sim()
    cmd = servo_cmd(0, sim.joint_positions(), STAND_KP, STAND_KD)
    cmd.motor_cmd[3].q = float("nan")
    sim.step_tick(cmd)
    assert sim.rejected_cmds == 1
    assert np.all(sim.model.actuator_biasprm[:, 1] == 0.0)  # kp = 0: damping only
    assert np.all(np.isfinite(sim.data.qpos))


def _overflow(cmd):
    """Finite values whose PD control value overflows to NaN."""
    m = cmd.motor_cmd[0]
    m.kp, m.q, m.kd, m.dq = 1e200, 1e200, 1e200, -1e200


@pytest.mark.parametrize(
    "spoil",
    [
        lambda c: setattr(c.motor_cmd[2], "kp", -5.0),  # negative stiffness pumps energy in
        lambda c: setattr(c.motor_cmd[7], "kd", -1.0),
        _overflow,
    ],
    ids=["negative_kp", "negative_kd", "overflowing_ctrl"],
)
def test_unsafe_commands_are_rejected_and_damped(spoil):
    sim = Sim()
    cmd = servo_cmd(0, sim.joint_positions(), STAND_KP, STAND_KD)
    spoil(cmd)
    sim.step_tick(cmd)
    assert sim.rejected_cmds == 1
    assert np.all(sim.model.actuator_biasprm[:, 1] == 0.0)  # damping only
    assert np.all(np.isfinite(sim.data.ctrl)) and np.all(np.isfinite(sim.data.qpos))


def test_unknown_mode_turns_motors_off_and_is_counted():
    sim = Sim()
    cmd = servo_cmd(0, sim.joint_positions(), STAND_KP, STAND_KD)
    cmd.mode = 7
    sim.step_tick(cmd)
    assert sim.rejected_cmds == 1
    assert np.all(sim.model.actuator_biasprm[:, 1:3] == 0.0)  # passive: no stiffness, no damping


def test_a_malformed_lowcmd_is_skipped_not_fatal():
    from mujoco_sim.node import SimNode

    good = msgs.encode(servo_cmd(7, np.zeros(12), STAND_KP, STAND_KD))

    class Received:
        """What the node's rclpy subscription hands over: payloads, undecoded."""

        def take(self):
            return [good, good[:40], good]

    node = object.__new__(SimNode)
    node.r_cmd, node.cmd_type, node.malformed_cmds, node.go2 = Received(), LowCmd, 0, False
    assert [c.seq for c in node._take_cmds()] == [7, 7]
    assert node.malformed_cmds == 1


def test_realtime_watchdog_damps_after_100ms():
    sim = Sim(SimConfig(watchdog_s=0.1))
    sim.step_tick(servo_cmd(0, sim.joint_positions(), STAND_KP, STAND_KD))
    for _ in range(18):
        sim.step_tick(None)
    assert not sim.watchdog_tripped  # 95 ms since the command
    sim.step_tick(None)
    sim.step_tick(None)
    assert sim.watchdog_tripped
    assert np.all(sim.model.actuator_biasprm[:, 1] == 0.0)
    assert np.all(sim.model.actuator_biasprm[:, 2] == -PROFILE.damping_kd)  # the profile's damping kd


# --- parameters -------------------------------------------------------------------------------------


def test_params_defaults_and_errors():
    p = sim_params.parse({"name": "sim", "params": {"mode": "realtime", "max_ticks": 5}})
    assert p.mode == "realtime" and p.tick_limit() == 5 and p.robot_joint_order == UNITREE_JOINT_ORDER
    assert p.robot_joint_order == list(PROFILE.motor_order) and p.foot_names == list(PROFILE.foot_order)
    assert p.damping_kd == PROFILE.damping_kd
    with pytest.raises(sim_params.ParamError, match="lockstep_timeout"):
        sim_params.parse({"params": {"lockstep_timeout": 1.0}})
    with pytest.raises(sim_params.ParamError, match="max_ticks"):
        sim_params.parse({"params": {"max_ticks": "ten"}})
    with pytest.raises(sim_params.ParamError, match="mode"):
        sim_params.parse({"params": {"mode": "fast"}})
    with pytest.raises(sim_params.ParamError, match="robot_joint_order"):
        sim_params.parse({"params": {"robot_joint_order": ["FR_hip_joint"]}})
    with pytest.raises(sim_params.ParamError, match="lowstate_dropout needs mode: realtime"):
        sim_params.parse({"params": {"lowstate_dropout": [1.0, 2.0]}})


def test_bad_param_exits_nonzero_naming_it(tmp_path):
    f = tmp_path / "p.yaml"
    f.write_text(yaml.safe_dump({"name": "sim", "params": {"robot_joint_order": ["X_joint"] * 12}}))
    r = run_node(["--params", str(f)], capture_output=True, text=True, timeout=30)
    assert r.returncode != 0
    assert "robot_joint_order" in r.stderr


def test_snapshot_png(tmp_path):
    out = tmp_path / "boot.png"
    r = run_node(["--snapshot", str(out)], capture_output=True, text=True, timeout=60)
    if r.returncode != 0 and "OpenGL" in r.stderr:
        pytest.skip("no EGL on this machine")
    assert r.returncode == 0, r.stderr
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def run_node(args, **kw):
    return subprocess.run([sys.executable, str(ROOT / "nodes" / "mujoco_sim" / "run.py"), *args], **kw)


# --- DDS lockstep -----------------------------------------------------------------------------------


class LockstepClient:
    def __init__(self, domain: int) -> None:
        self.dp = DomainParticipant(domain)

        def topic(t: topics.Topic):
            return Topic(self.dp, t.dds_name, t.msg_type())

        # Each endpoint with its topic's declared QoS preset, as the sim's own.
        self.states = DataReader(self.dp, topic(topics.TUTU_LOWSTATE), qos=topics.TUTU_LOWSTATE.dds_qos())
        self.clock = DataReader(self.dp, topic(topics.CLOCK), qos=topics.CLOCK.dds_qos())
        self.truth = DataReader(self.dp, topic(topics.GROUND_TRUTH), qos=topics.GROUND_TRUTH.dds_qos())
        self.cmds = DataWriter(self.dp, topic(topics.TUTU_LOWCMD), qos=topics.TUTU_LOWCMD.dds_qos())
        self.last_clock_ns: int | None = None

    def next_state(self, timeout_s: float):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            got = [s for s in self.states.take(N=1) if s.sample_info.valid_data]
            if got:
                return got[0]
            time.sleep(0.0002)
        return None

    def clock_ns(self, want_ns: int, timeout_s: float = 0.05) -> int | None:
        """Newest /clock, waiting briefly for want_ns (it travels on another topic)."""
        deadline = time.monotonic() + timeout_s
        while True:
            for s in self.clock.take(N=16):
                if s.sample_info.valid_data:
                    self.last_clock_ns = s.clock.sec * 1_000_000_000 + s.clock.nanosec
            if self.last_clock_ns == want_ns or time.monotonic() > deadline:
                return self.last_clock_ns
            time.sleep(0.0002)


def stamp_ns(state) -> int:
    return state.header.stamp.sec * 1_000_000_000 + state.header.stamp.nanosec


def start_sim_node(tmp_path, ros_domain: int, sim_params: dict, use_sim_time: bool) -> subprocess.Popen:
    """The sim node as the launcher runs it, on loopback and ``ros_domain``, with these parameters
    (its stderr piped, as text)."""
    params = {
        "name": "mujoco_sim",
        "namespace": "",
        "use_sim_time": use_sim_time,
        "dds": {"networks": "loopback"},
        "params": sim_params,
    }
    f = tmp_path / "sim.yaml"
    f.write_text(yaml.safe_dump(params))
    env = {**os.environ, "ROS_DOMAIN_ID": str(ros_domain)}
    return subprocess.Popen(
        [sys.executable, str(ROOT / "nodes" / "mujoco_sim" / "run.py"), "--params", str(f)],
        env=env,
        stderr=subprocess.PIPE,
        text=True,
    )


def test_dds_lockstep(tmp_path, ros_domain):
    answered, timeout_s, max_ticks = 200, 0.3, 204
    sim_params = {"mode": "lockstep", "lockstep_timeout_s": timeout_s, "max_ticks": max_ticks}
    client = LockstepClient(ros_domain)
    proc = start_sim_node(tmp_path, ros_domain, sim_params, use_sim_time=True)
    try:
        first = client.next_state(20.0)
        assert first is not None and first.seq == 0, "no LowState 0 from the sim"
        state, t0 = first, time.perf_counter()
        for k in range(answered):
            assert state.seq == k and stamp_ns(state) == k * 5_000_000
            assert client.clock_ns(stamp_ns(state)) == stamp_ns(state), "/clock before LowState"
            client.cmds.write(servo_cmd(state.seq, [m.q for m in state.motor_state], 20.0, 0.5))
            state = client.next_state(2.0)
            assert state is not None, f"sim did not advance after answering seq {k}"
        rate = answered / (time.perf_counter() - t0)
        truth = [t for t in client.truth.take(N=1) if t.sample_info.valid_data]
        assert truth and truth[0].header.frame_id == "world" and truth[0].child_frame_id == "base"
        assert 0.0 < truth[0].pose.pose.position.z < 0.1  # still lying: the client only holds the pose
        print(f"\nDDS lockstep with a Python client: {rate:.0f} ticks/s = RTF {rate * TICK_S:.1f}")

        # Unanswered: the sim waits, then advances one tick per timeout with the previous command.
        t_stop = time.monotonic()
        held = client.next_state(timeout_s * 0.6)
        assert held is None, "sim advanced without an answer before the timeout"
        late = client.next_state(timeout_s * 2)
        assert late is not None and late.seq == answered + 1
        assert time.monotonic() - t_stop >= timeout_s * 0.9
        # Answer again until max_ticks: the node exits 0 on its own.
        state = late
        while state is not None and state.seq < max_ticks:
            client.cmds.write(servo_cmd(state.seq, [m.q for m in state.motor_state], 20.0, 0.5))
            state = client.next_state(2.0)
        assert state is not None and state.seq == max_ticks
        assert proc.wait(timeout=10) == 0
        assert "no LowCmd for seq 200" in proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_in_real_time_a_command_answering_each_state_at_once_is_applied_within_a_tick(tmp_path, ros_domain):
    """The control loop's latency as the robot feels it: a client answers every LowState as soon
    as it arrives; the sim applies each answer at most a tick later (its stop line reports the
    ages). A floor, not a reproduction: the backlog that applied commands 2 to 5 ticks late in the
    demo graph (one executor turn per tick, README, Soak) did not form with a lone client."""
    ticks = 600
    client = LockstepClient(ros_domain)
    proc = start_sim_node(tmp_path, ros_domain, {"mode": "realtime", "max_ticks": ticks}, use_sim_time=False)
    try:
        state = client.next_state(20.0)
        assert state is not None, "no LowState from the sim"
        while state is not None and state.seq < ticks - 1:
            client.cmds.write(servo_cmd(state.seq, [m.q for m in state.motor_state], 20.0, 0.5))
            state = client.next_state(1.0)
        assert proc.wait(timeout=10) == 0
        log = proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    line = next(x for x in log.splitlines() if "after the state they answer" in x)
    print(f"\n{line}")
    median = int(line.split("commands applied ")[1].split(" ticks")[0])
    assert median <= 1, line
