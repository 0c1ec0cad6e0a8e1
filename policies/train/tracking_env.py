"""Training rollouts of the flow-matching tracker: the sim node's physics and the graph's own cores.

As env.py does for locomotion: `Sim` (the sim node's core) at the motor rate, the motor bridge's
core, and two motion-tracker cores fed the same robot states, arbiter state and clip request: the
teacher (the `reference` backend: PD on the clip with gravity feed-forward) and the student (the
`flow` backend on the student's current graphs). Both come from `abot_py`, configured from the
tracking launch config, so the student's inputs here are what the node computes on the robot.

What reaches the bridge is the teacher's targets or the student's (DAgger's mixture, `beta`, in
stretches); what is recorded is the student's inputs and the teacher's command as a student action
(env.label_action: the target whose PD under the student's gains gives the teacher's torque).
The simulator's ground truth ends a rollout (a fall), lets the teacher step in (training only) and
measures; no core reads it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from . import env, flow

LAUNCH = "launch_configs/sim_track.yaml"
TrackingStatus = env.msgs.get("abot_msgs/TrackingStatus")
# The robot stands this long before the tracker is handed the motors, then the clip starts.
ACTIVATE_S, PLAY_S = 0.5, 1.0
# And it tracks the standing pose this long after the clip (the hand-back).
AFTER_S = 0.6
# DAgger's mixture switches driver in stretches of this many decisions (a switch every tick
# shakes the robot: the two PDs differ).
MIX_DECISIONS = 10


# Domain randomisation drawn once per rollout: env's ranges, milder and without shoves (`abot eval
# tracking` runs the nominal robot; `env.Randomization.none()` for that).
RANDOMIZATION = env.Randomization(
    friction=(0.7, 1.2),
    payload_kg=(0.0, 1.5),
    com_offset_m=(0.015, 0.015, 0.005),
    motor_strength=(0.95, 1.05),
    latency_ticks=1,
    push_every_s=(1e9, 1e9),
    push_n=0.0,
    push_s=0.0,
)


@dataclass
class Episode:
    obs: list[np.ndarray] = field(default_factory=list)
    actions: list[np.ndarray] = field(default_factory=list)
    fell: bool = False
    # Per decision while the clip plays: the RMS joint error to the reference (rad).
    joint_error: list[float] = field(default_factory=list)


def behavior_state(active: bool, time_in_state: float) -> bytes:
    runner = "tracking" if active else "locomotion"
    return env.BehaviorState(
        state="play" if active else "stand", active_runner=runner, time_in_state=time_in_state, blend_s=0.0
    ).serialize()


def raw_window(window: list[float], contract: dict) -> np.ndarray:
    """The lookahead window without the contract's normalisation."""
    t = contract["tracking"]
    reps = len(window) // len(t["window_mean"])
    return np.asarray(window) * np.tile(t["window_std"], reps) + np.tile(t["window_mean"], reps)


def rollout(
    policy: Path | None,
    contract: dict | None,
    clip: str,
    seed: int,
    beta: float,
    randomization: env.Randomization = RANDOMIZATION,
    intervene: bool = True,
    motions: str = "motions",
) -> Episode:
    """One rollout from standing: the clip `clip` of the library in `motions` from PLAY_S, the
    student (graphs in `policy`) driving in stretches with probability 1 − `beta`. Without a
    policy the teacher drives alone and nothing is recorded but its joint error (the data
    engine's validation)."""
    rng = np.random.default_rng(seed)
    r = randomization
    model = env.randomized_model(r, rng)
    sim = env.Sim(env.SimConfig(model=model))
    sim.place("nominal")
    mujoco.mj_forward(sim.model, sim.data)
    bridge = env.abot_py.Bridge(LAUNCH)
    teacher = env.abot_py.Tracker(LAUNCH, overrides=json.dumps({"motions": motions}))
    trackers = [teacher]
    if policy is not None:
        overrides = json.dumps({"backend": "flow", "policy": str(policy), "seed": seed, "motions": motions})
        trackers.append(env.abot_py.Tracker(LAUNCH, overrides=overrides))
        urdf_names = bridge.joint_names
        policy_index = np.array([urdf_names.index(n) for n in contract["joint_names"]])
    student = trackers[-1]
    duration = dict(teacher.clips)[clip]
    latency = int(rng.integers(0, r.latency_ticks + 1))
    strength = rng.uniform(*r.motor_strength, 12)
    pending: list[tuple[int, bytes]] = []
    ep = Episode()
    state = sim.lowstate()
    relay = None
    use_student = False
    teacher_until = 0.0
    end_s = PLAY_S + duration + AFTER_S
    for tick in range(round(end_s / env.TICK_S)):
        now = tick * env.TICK_NS
        t = tick * env.TICK_S
        lowcmd, fresh = bridge.tick(now, state.serialize())
        relay = fresh or relay
        if fresh is not None:
            for tracker in trackers:
                tracker.lowstate(fresh, now)
        decision = tick // env.TICKS_PER_DECISION
        if tick % env.TICKS_PER_DECISION == 0:
            active = t >= ACTIVATE_S
            for tracker in trackers:
                tracker.behavior(behavior_state(active, max(0.0, t - ACTIVATE_S)))
                if abs(t - PLAY_S) < 0.5 * env.TICK_S:
                    tracker.play(clip, now)
            out = [tracker.step(now) for tracker in trackers]
            if any(o is None for o in out):
                errors = "; ".join(tracker.last_error for tracker in trackers)
                raise RuntimeError(f"a tracker produced no targets at {t:.3f} s: {errors}")
            taught, learned = out[0], out[-1]
            if decision % MIX_DECISIONS == 0:
                use_student = active and policy is not None and rng.random() >= beta
            drive = use_student and t >= teacher_until
            pending.append((tick + latency, learned if drive else taught))
            if PLAY_S <= t < PLAY_S + duration:
                ep.joint_error.append(TrackingStatus.deserialize(student.status()).joint_error_rad)
            if active and policy is not None:
                s = env.LowState.deserialize(relay)
                q = np.array([m.q for m in s.motor_state])
                dq = np.array([m.dq for m in s.motor_state])
                window, history, proprio, reference = student.flow_inputs()
                ep.obs.append(
                    np.concatenate([raw_window(window, contract), history, proprio, reference]).astype(
                        np.float32
                    )
                )
                ep.actions.append(
                    env.label_action(env.JointTargets.deserialize(taught), q, dq, contract, policy_index)
                )
        while pending and pending[0][0] <= tick:
            bridge.command(pending.pop(0)[1], now)
        state = sim.step_tick(env.weaken(lowcmd, strength))
        truth = sim.ground_truth()
        if intervene and truth.tilt_rad() > env.INTERVENE_TILT_RAD:
            teacher_until = t + env.INTERVENE_S
        if truth.tilt_rad() > env.FALL_TILT_RAD or truth.pos[2] < env.FALL_HEIGHT_M:
            ep.fell = True
            break
    assert not ep.obs or len(ep.obs[0]) == flow.OBS
    return ep
