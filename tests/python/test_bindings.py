"""Training computes what the graph computes: `abot_py` (nodes/py, the node cores for training)
against the running `perceptive_locomotion` and `motion_tracker` nodes.

The test drives the sim through the bindings (bridge and a `gait` runner), and feeds every robot
state the bridge relays, the arbiter's state, `/cmd_vel` and `/clock` both to a runner core of
the bindings and, over DDS, to the node process itself, in lockstep. At every decision tick the
node's `/joint_targets/locomotion` must equal the bindings' targets exactly, field for field: with
the `onnx` backend these are the policy's output on the observation it built (a random-weight test
policy whose contract also feeds back its last action), so an observation that differed in any
term, order, scale or history frame would show; with the `gait` backend they are the teacher's
labels; with the trained student, the trot stepped beside it for its teacher's state as well. Needs
the bindings: tools/build-bindings.sh (tools/test.sh runs it).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import pytest
import yaml

from graph_clients import ROOT, Graph

sys.path[:0] = [str(ROOT / "policies")]

from cyclonedds.domain import DomainParticipant  # noqa: E402
from cyclonedds.pub import DataWriter  # noqa: E402
from cyclonedds.sub import DataReader  # noqa: E402
from cyclonedds.topic import Topic  # noqa: E402

import abot_msgs_py as msgs  # noqa: E402
from abot_msgs_py import topics  # noqa: E402

try:
    import abot_py  # noqa: F401
except ImportError as exc:  # a setup step missing, not a reason to skip
    raise ImportError(f"{exc}: build the bindings with tools/build-bindings.sh") from exc

from train import env  # noqa: E402

TEST_POLICY = "policies/locomotion_test/policy.onnx"  # random weights: a contract fixture
# The trained student: its observation also holds the state of a trot stepped beside it.
STUDENT = "policies/locomotion_student/policy.onnx"
SECONDS = 4.0


def _launch_config(
    tmp: Path, params: dict, launch: str = env.LAUNCH, node: str = "perceptive_locomotion"
) -> Path:
    """Node `node` of launch config `launch` (the walking graph's runner) alone, on sim time."""
    base = yaml.safe_load((ROOT / launch).read_text())
    runner = next(n for n in base["nodes"] if n["name"] == node)
    runner["params"] = runner.get("params", {}) | params
    spec = {
        "graph": "parity",
        "use_sim_time": True,
        "dds": {"networks": "loopback"},
        "nodes": [runner],
    }
    path = tmp / "parity.yaml"
    path.write_text(yaml.safe_dump(spec))
    return path


def _command(t: float) -> tuple[float, float, float]:
    if t < 1.0:
        return (0.0, 0.0, 0.0)
    if t < 2.5:
        return (0.4, 0.0, 0.3)
    if t < 3.5:
        return (0.0, 0.3, 0.0)
    return (0.0, 0.0, 0.0)


@pytest.mark.parametrize(
    ("backend", "policy"),
    [("onnx", TEST_POLICY), ("onnx", STUDENT), ("gait", None)],
    ids=["test-policy", "student", "gait"],
)
def test_the_bindings_compute_the_nodes_targets_exactly(backend, policy, ros_domain, tmp_path):
    params = {"backend": backend} | ({"policy": policy} if policy else {})
    config = _launch_config(tmp_path, params)
    dp = DomainParticipant(ros_domain)

    def writer(topic):
        return DataWriter(dp, Topic(dp, topic.dds_name, topic.msg_type()), qos=topic.dds_qos())

    w_state, w_behavior, w_cmd, w_clock = (
        writer(t) for t in (topics.LOWSTATE, topics.BEHAVIOR_STATE, topics.CMD_VEL, topics.CLOCK)
    )
    out = topics.JOINT_TARGETS_LOCOMOTION
    r_targets = DataReader(dp, Topic(dp, out.dds_name, out.msg_type()), qos=out.dds_qos())
    JointTargets, Twist = (msgs.get(n) for n in ("abot_msgs/JointTargets", "geometry_msgs/Twist"))
    LowState, BehaviorState = msgs.get("abot_msgs/LowState"), msgs.get("abot_msgs/BehaviorState")

    sim = env.Sim(env.SimConfig())
    sim.place("nominal")
    env.mujoco.mj_forward(sim.model, sim.data)
    bridge = abot_py.Bridge(env.LAUNCH)
    driver = abot_py.Runner(env.LAUNCH)
    subject = abot_py.Runner(env.LAUNCH, overrides=json.dumps(params))
    with Graph(config, ros_domain) as graph:
        _matched(r_targets, w_state, graph)
        state, compared = sim.lowstate(), 0
        for tick in range(round(SECONDS / env.TICK_S)):
            now, t = tick * env.TICK_NS, tick * env.TICK_S
            lowcmd, relay = bridge.tick(now, state.serialize())
            for runner in (driver, subject):
                runner.lowstate(relay, now)
            w_state.write(LowState.deserialize(relay))
            if tick % env.TICKS_PER_DECISION == 0:
                if t >= 0.5:
                    behavior = env.behavior_state(t - 0.5)
                    for runner in (driver, subject):
                        runner.behavior(behavior)
                    w_behavior.write(BehaviorState.deserialize(behavior))
                vx, vy, wz = _command(t)
                if t >= 1.0:
                    for runner in (driver, subject):
                        runner.cmd_vel(vx, vy, wz, now)
                    w_cmd.write(
                        Twist(
                            linear=msgs.get("geometry_msgs/Vector3")(x=vx, y=vy),
                            angular=msgs.get("geometry_msgs/Vector3")(z=wz),
                        )
                    )
                drive, want = driver.step(now), subject.step(now)
                assert drive is not None and want is not None, driver.last_error or subject.last_error
                bridge.command(drive, now)
                want = JointTargets.deserialize(want)
                # Inputs first, then the tick's clock: the node acts on exactly these.
                time.sleep(0.004)
                got = _tick_output(w_clock, r_targets, now, graph, "targets")
                assert got == want, (
                    f"t = {t:.3f} s: the node's targets differ from the bindings'\n"
                    f" node: {got}\n bindings: {want}"
                )
                compared += 1
            state = sim.step_tick(env.LowCmd.deserialize(lowcmd))
        assert compared == round(SECONDS * env.PROFILE.decision_hz)
        truth = sim.ground_truth()
        assert truth.pos[0] > 0.2, "the driven robot should have walked: the comparison covered a walk"


def _matched(reader, writer, graph) -> None:
    """Waits until the node has matched the test's writer and reader."""
    deadline = time.monotonic() + 30.0
    while time.monotonic() < deadline:
        if reader.get_matched_publications() and writer.get_matched_subscriptions():
            time.sleep(0.5)
            return
        time.sleep(0.05)
    pytest.fail(f"the node never matched the test's endpoints; log: {graph.lines[-20:]}")


def _tick_output(w_clock, reader, now: int, graph, what: str):
    """Sends /clock for `now` (best effort: again until the tick is seen) and returns the node's
    sample stamped `now`."""
    Clock = msgs.get("rosgraph_msgs/Clock")
    stamp = msgs.get("builtin_interfaces/Time")(sec=now // 1_000_000_000, nanosec=now % 1_000_000_000)
    for _ in range(10):
        w_clock.write(Clock(clock=stamp))
        until = time.monotonic() + 0.3
        while time.monotonic() < until:
            for sample in reader.take(N=10):
                if sample.header.stamp == stamp:
                    return sample
            time.sleep(0.0005)
    pytest.fail(f"no {what} from the node for t = {now / 1e9:.3f} s; log: {graph.lines[-20:]}")


def test_the_trackers_bindings_compute_the_nodes_flow_targets_exactly(ros_domain, tmp_path):
    """The `motion_tracker` node on the trained flow student (seeded noise) beside the bindings'
    tracker core with the same parameters, fed the same robot states, arbiter states, the same
    clip request and clock; the `reference` backend of the bindings drives. Every tick's
    `/joint_targets/tracking` must equal the bindings' exactly: the student's inputs in training
    (window, history, proprio, reference, last action, the ODE's noise) are the node's."""
    from train import tracking_env

    params = {"backend": "flow", "policy": "policies/tracking_student", "seed": 3}
    config = _launch_config(tmp_path, params, tracking_env.LAUNCH, "motion_tracker")
    dp = DomainParticipant(ros_domain)

    def writer(topic):
        return DataWriter(dp, Topic(dp, topic.dds_name, topic.msg_type()), qos=topic.dds_qos())

    w_state, w_behavior, w_request, w_clock = (
        writer(t) for t in (topics.LOWSTATE, topics.BEHAVIOR_STATE, topics.MOTION_REQUEST, topics.CLOCK)
    )
    out = topics.JOINT_TARGETS_TRACKING
    r_targets = DataReader(dp, Topic(dp, out.dds_name, out.msg_type()), qos=out.dds_qos())
    JointTargets, LowState = msgs.get("abot_msgs/JointTargets"), msgs.get("abot_msgs/LowState")
    BehaviorState, MotionReference = (
        msgs.get("abot_msgs/BehaviorState"),
        msgs.get("abot_msgs/MotionReference"),
    )

    sim = env.Sim(env.SimConfig())
    sim.place("nominal")
    env.mujoco.mj_forward(sim.model, sim.data)
    bridge = abot_py.Bridge(tracking_env.LAUNCH)
    driver = abot_py.Tracker(tracking_env.LAUNCH)
    subject = abot_py.Tracker(tracking_env.LAUNCH, overrides=json.dumps(params))
    seconds, compared = 3.0, 0
    with Graph(config, ros_domain) as graph:
        _matched(r_targets, w_state, graph)
        state = sim.lowstate()
        for tick in range(round(seconds / env.TICK_S)):
            now, t = tick * env.TICK_NS, tick * env.TICK_S
            lowcmd, relay = bridge.tick(now, state.serialize())
            for tracker in (driver, subject):
                tracker.lowstate(relay, now)
            w_state.write(LowState.deserialize(relay))
            if tick % env.TICKS_PER_DECISION == 0:
                behavior = tracking_env.behavior_state(t >= 0.5, max(0.0, t - 0.5))
                for tracker in (driver, subject):
                    tracker.behavior(behavior)
                w_behavior.write(BehaviorState.deserialize(behavior))
                if abs(t - 1.0) < 1e-9:
                    for tracker in (driver, subject):
                        tracker.play("bow", now)
                    w_request.write(MotionReference(name="bow"))
                drive, want = driver.step(now), subject.step(now)
                assert drive is not None and want is not None, driver.last_error or subject.last_error
                bridge.command(drive, now)
                want = JointTargets.deserialize(want)
                time.sleep(0.004)  # inputs first, then the tick's clock
                got = _tick_output(w_clock, r_targets, now, graph, "tracking targets")
                assert got == want, (
                    f"t = {t:.3f} s: the node's targets differ\n node: {got}\n bindings: {want}"
                )
                compared += 1
            state = sim.step_tick(env.LowCmd.deserialize(lowcmd))
    assert compared == round(seconds * env.PROFILE.decision_hz)
    assert subject.flow_inputs() is not None
