"""Training rollouts of the locomotion student: the sim node's physics, and the graph's own cores.

One rollout is the demo graph's control path without DDS: ``Sim`` (the sim node's core) at the
motor rate, the motor bridge's core (its clamps, ramp and joint reordering), and two locomotion
runner cores fed the same robot states, commands and arbiter state: the teacher (the ``gait``
backend) and the student (the ``onnx`` backend on the student's current network). Both cores come
from ``abot_py`` (nodes/py), configured from the launch config by the nodes' own parameter
reading, so the student's observation here is, byte for byte, what the node computes on the robot
(tests/python/test_bindings.py checks it against a recorded graph run).

What reaches the bridge is the teacher's targets or the student's (DAgger's mixture, ``beta``);
what is recorded is the student's observation and the teacher's action, as the student's action
would have to be to give the teacher's joint torques under the student's PD (``label_action``).
Nothing of the simulator's ground truth reaches a core; it only ends a rollout (a fall) and
measures it.
"""

from __future__ import annotations

import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

REPO = Path(__file__).resolve().parents[2]
sys.path[:0] = [str(REPO / "nodes" / "mujoco_sim"), str(REPO / "msgs" / "python")]

import abot_py  # noqa: E402  (the bindings: tools/build-bindings.sh)
import mujoco  # noqa: E402
from mujoco_sim.model import ModelConfig  # noqa: E402
from mujoco_sim.sim import PROFILE, TICK_S, Sim, SimConfig  # noqa: E402
from mujoco_sim.terrain import com_offset_step, friction_step, payload_step  # noqa: E402

import abot_msgs_py as msgs  # noqa: E402

from .student import BRIDGE, TEACHER_STEPPING  # noqa: E402  (the bridge the student runs behind)

LowCmd = msgs.get("abot_msgs/LowCmd")
LowState = msgs.get("abot_msgs/LowState")
JointTargets = msgs.get("abot_msgs/JointTargets")
BehaviorState = msgs.get("abot_msgs/BehaviorState")

LAUNCH = "launch_configs/sim.yaml"
TICKS_PER_DECISION = round(PROFILE.motor_hz / PROFILE.decision_hz)
TICK_NS = round(TICK_S * 1e9)
# The velocity region the runner accepts (the robot profile's; the runner itself reads it in Rust).
ENVELOPE = yaml.safe_load(PROFILE.path.read_text())["command_envelope"]
# A fall, as the evaluations grade it (abot_metrics::is_fall): tilt over 45° or the base low.
# The teacher takes over for this long when the robot tilts past INTERVENE_TILT_RAD while the
# student drives (training only: the tilt is the sim's truth), so a rollout goes on and what the
# student gets wrong is labelled with the way back, not cut short by a fall.
INTERVENE_TILT_RAD = math.radians(25.0)  # the arbiter's tilt guard trips at 30°
INTERVENE_S = 1.0
FALL_TILT_RAD = math.radians(45.0)
FALL_HEIGHT_M = 0.15


@dataclass(frozen=True)
class Randomization:
    """Domain randomisation ranges, drawn once per rollout (report §3.2.1's list, in part)."""

    # The evaluation's shifts (abot eval locomotion, Table 5: payload 0-4 kg, CoM ±5 cm).
    friction: tuple[float, float] = (0.6, 1.25)
    payload_kg: tuple[float, float] = (0.0, 4.0)
    # Per axis (x, y, z) of the base frame.
    com_offset_m: tuple[float, float, float] = (0.03, 0.05, 0.01)
    motor_strength: tuple[float, float] = (0.9, 1.1)
    # Extra command latency in motor ticks (latency_min_ticks .. this).
    latency_ticks: int = 1
    # Shoves on the base: one every push_every_s (uniform), of up to push_n for push_s.
    push_every_s: tuple[float, float] = (3.0, 6.0)
    # (abot eval locomotion shoves with 40 N for 0.2 s.)
    push_n: float = 60.0
    push_s: float = 0.2
    # The probability that the lateral CoM shift sits at one end of its range (the evaluation's
    # corners: Table 5 runs ±5 cm), else uniform.
    com_edge: float = 0.0
    # Shoves along ±y only, at full force (as Table 5's), instead of any direction and strength.
    push_lateral: bool = False
    # The least extra latency drawn, in motor ticks (`table5` fixes it by setting both ends).
    latency_min_ticks: int = 0

    @staticmethod
    def none() -> Randomization:
        return Randomization((1.0, 1.0), (0.0, 0.0), (0.0, 0.0, 0.0), (1.0, 1.0), 0, (1e9, 1e9), 0.0, 0.0)


@dataclass
class Episode:
    obs: list[np.ndarray] = field(default_factory=list)
    actions: list[np.ndarray] = field(default_factory=list)
    fell: bool = False
    seconds: float = 0.0
    max_tilt_rad: float = 0.0
    # Per decision tick while a command was executed: commanded and true planar velocity (body).
    commanded: list[np.ndarray] = field(default_factory=list)
    measured: list[np.ndarray] = field(default_factory=list)


def sample_commands(
    rng: np.random.Generator, seconds: float, start_s: float
) -> list[tuple[float, np.ndarray]]:
    """Piecewise-constant (v_x, v_y, ω_z) requests from `start_s`: stands, straight walks forward
    and back, pure lateral walks, turns on the spot and combined walks, a third of the moving ones
    at the envelope's edge (where the evaluations drive); the runner projects them into the
    robot's envelope and limits their rate, as on the robot."""
    env = ENVELOPE
    limits = np.array([env["max_forward"], env["max_lateral"], env["max_yaw_rate"]])
    t, out = start_s, []
    while t < seconds:
        kind = rng.random()
        c = rng.uniform(-1.0, 1.0, 3)
        if kind < 0.2:
            c[:] = 0.0
        elif kind < 0.45:
            c[1:] = 0.0  # straight
        elif kind < 0.55:
            c[[0, 2]] = 0.0  # lateral
        elif kind < 0.65:
            c[:2] = 0.0  # turning on the spot
        if kind >= 0.2 and rng.random() < 1.0 / 3.0:
            c /= np.max(np.abs(c))  # to the edge along its largest axis
        c = c * limits
        if c[0] < 0.0:
            c[0] *= env["max_backward"] / env["max_forward"]
        out.append((t, c))
        t += rng.uniform(2.0, 5.0)
    return out


def straight_commands(
    rng: np.random.Generator, seconds: float, start_s: float
) -> list[tuple[float, np.ndarray]]:
    """Straight walks forward, as Table 5's runs walk (0.2-0.8 m/s, a new speed every 2-5 s),
    with a stand now and then."""
    t, out = start_s, []
    while t < seconds:
        v = 0.0 if rng.random() < 0.15 else rng.uniform(0.2, 0.8)
        out.append((t, np.array([v, 0.0, 0.0])))
        t += rng.uniform(2.0, 5.0)
    return out


def label_action(
    targets, q: np.ndarray, dq: np.ndarray, contract: dict, policy_index: np.ndarray
) -> np.ndarray:
    """The teacher's command as a student action: the position target whose PD under the student's
    gains gives the teacher's torque at this state, τ = kp_t (q_t − q) + kd_t (dq_t − dq) + τ_ff =
    kp_s (q* − q) − kd_s dq, then a = (q* − q0) / α in the policy's joint order."""
    qt, dqt = np.asarray(targets.q), np.asarray(targets.dq)
    kpt, kdt, ff = np.asarray(targets.kp), np.asarray(targets.kd), np.asarray(targets.tau_ff)
    tau = kpt * (qt - q) + kdt * (dqt - dq) + ff
    kps, kds = np.asarray(contract["kp"]), np.asarray(contract["kd"])
    q_star = q[policy_index] + (tau[policy_index] + kds * dq[policy_index]) / kps
    return ((q_star - np.asarray(contract["default_pose"])) / contract["action_scale"]).astype(np.float32)


def teacher_gains(contract: dict) -> dict:
    """The gait teacher's parameters for training: the student's PD on stance and swing legs alike
    (student.KD), so every command it gives is one the student's targets can give, and its
    foothold feedback (student.TEACHER_STEPPING)."""
    kp, kd = contract["kp"][0], contract["kd"][0]
    if len(set(contract["kp"])) != 1 or len(set(contract["kd"])) != 1:
        raise ValueError("the student's gains differ by joint; the gait's are per stance and swing")
    return {"stance_kp": kp, "stance_kd": kd, "swing_kp": kp, "swing_kd": kd, **TEACHER_STEPPING}


def behavior_state(time_in_state: float) -> bytes:
    return BehaviorState(
        state="walk", active_runner="locomotion", time_in_state=time_in_state, blend_s=0.0
    ).serialize()


def randomized_model(r: Randomization, rng: np.random.Generator) -> ModelConfig:
    """The sim's model with this rollout's payload, CoM shift and friction (the sim node's own
    model steps, as `abot eval locomotion` sets them)."""
    com = rng.uniform(-1.0, 1.0, 3) * np.asarray(r.com_offset_m)
    if r.com_edge > 0.0 and rng.random() < r.com_edge:
        com[1] = math.copysign(r.com_offset_m[1], com[1])
    steps = (
        payload_step(float(rng.uniform(*r.payload_kg))),
        com_offset_step(tuple(float(c) for c in com)),
        friction_step(float(rng.uniform(*r.friction))),
    )
    return ModelConfig(extra_steps=steps)


def weaken(lowcmd: bytes, strength: np.ndarray):
    """The robot's command as motors of this strength (per motor slot) execute it: the torque
    kp (q* − q) + kd (dq* − dq) + τ_ff scaled, by scaling its gains and feed-forward."""
    cmd = LowCmd.deserialize(lowcmd)
    for m, k in zip(cmd.motor_cmd, strength, strict=True):
        m.kp, m.kd, m.tau_ff = m.kp * k, m.kd * k, m.tau_ff * k
    return cmd


def rollout(
    policy: Path,
    contract: dict,
    seed: int,
    seconds: float,
    beta: float,
    randomization: Randomization = Randomization(),
    commands: list[tuple[float, np.ndarray]] | None = None,
    intervene: bool = True,
    *,
    sim_config: SimConfig | None = None,
    teacher_overrides: dict | None = None,
    bridge_overrides: dict | None = None,
) -> Episode:
    """One rollout from standing: for each stretch of
    `MIX_DECISIONS` decision ticks, the teacher's targets reach the
    bridge with probability `beta`, the student's (`policy`) otherwise (not tick by tick: the two
    PDs differ, and switching every tick shakes the robot). Commands from `commands`, else drawn
    from `seed`. `sim_config` replaces the drawn model (its own model and scripted pushes: a fixed
    scenario, as `table5` runs), `teacher_overrides` and `bridge_overrides` the teacher's gains and
    the bridge's parameters for training (`teacher_gains`, `BRIDGE`)."""
    rng = np.random.default_rng(seed)
    sim = Sim(sim_config or SimConfig(model=randomized_model(randomization, rng)))
    sim.place("nominal")
    mujoco.mj_forward(sim.model, sim.data)
    bridge_parameters = BRIDGE if bridge_overrides is None else bridge_overrides
    bridge = abot_py.Bridge(LAUNCH, overrides=json.dumps(bridge_parameters))
    gains = teacher_gains(contract) if teacher_overrides is None else teacher_overrides
    teacher = abot_py.Runner(LAUNCH, overrides=json.dumps(gains))
    student = abot_py.Runner(LAUNCH, overrides=json.dumps({"backend": "onnx", "policy": str(policy)}))
    urdf_names = bridge.joint_names
    policy_index = np.array([urdf_names.index(n) for n in contract["joint_names"]])
    activate_s, commands_s = 0.5, 1.5
    plan = commands if commands is not None else sample_commands(rng, seconds, commands_s)
    latency = int(rng.integers(randomization.latency_min_ticks, randomization.latency_ticks + 1))
    strength = rng.uniform(*randomization.motor_strength, 12)
    next_push = rng.uniform(*randomization.push_every_s)
    push_end = -1.0
    base = sim.model.body("base").id
    pending: list[tuple[int, bytes]] = []
    ep = Episode()
    state = sim.lowstate()
    relay = None
    command = np.zeros(3)
    teacher_until = 0.0
    for tick in range(round(seconds / TICK_S)):
        now = tick * TICK_NS
        t = tick * TICK_S
        lowcmd, fresh = bridge.tick(now, state.serialize())
        relay = fresh or relay
        if fresh is not None:
            teacher.lowstate(fresh, now)
            student.lowstate(fresh, now)
        if tick % TICKS_PER_DECISION == 0:
            if t >= activate_s:
                for runner in (teacher, student):
                    runner.behavior(behavior_state(t - activate_s))
            while plan and plan[0][0] <= t:
                command = plan.pop(0)[1]
            if t >= commands_s:
                for runner in (teacher, student):
                    runner.cmd_vel(*command, now)
            taught, learned = teacher.step(now), student.step(now)
            if taught is None or learned is None:
                raise RuntimeError(
                    f"a runner produced no targets at {t:.3f} s: {teacher.last_error or student.last_error}"
                )
            use_student = t >= activate_s and rng.random() >= beta and t >= teacher_until
            pending.append((tick + latency, learned if use_student else taught))
            if t >= activate_s:
                s = LowState.deserialize(relay)
                q = np.array([m.q for m in s.motor_state])
                dq = np.array([m.dq for m in s.motor_state])
                ep.obs.append(np.asarray(student.observation(), dtype=np.float32))
                ep.actions.append(
                    label_action(JointTargets.deserialize(taught), q, dq, contract, policy_index)
                )
                if t >= commands_s:
                    truth = sim.ground_truth()
                    ep.commanded.append(command.copy())
                    ep.measured.append(np.array([*truth.lin_vel_body[:2], truth.ang_vel_body[2]]))
        while pending and pending[0][0] <= tick:
            bridge.command(pending.pop(0)[1], now)
        if t >= next_push:
            if randomization.push_lateral:
                angle, force = math.copysign(math.pi / 2, rng.random() - 0.5), randomization.push_n
            else:
                angle = rng.uniform(0.0, 2.0 * math.pi)
                force = rng.uniform(1.0 / 3.0, 1.0) * randomization.push_n
            sim.data.xfrc_applied[base, :2] = force * np.array([math.cos(angle), math.sin(angle)])
            push_end = t + randomization.push_s
            next_push = t + rng.uniform(*randomization.push_every_s)
        elif t >= push_end:
            sim.data.xfrc_applied[base, :3] = 0.0
        state = sim.step_tick(weaken(lowcmd, strength))
        truth = sim.ground_truth()
        tilt = truth.tilt_rad()
        ep.max_tilt_rad = max(ep.max_tilt_rad, tilt)
        if intervene and tilt > INTERVENE_TILT_RAD:
            teacher_until = t + INTERVENE_S
        if tilt > FALL_TILT_RAD or truth.pos[2] < FALL_HEIGHT_M:
            ep.fell = True
            break
    ep.seconds = sim.time_s
    return ep
