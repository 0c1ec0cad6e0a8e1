"""The sim's ROS 2 side: one rclpy node (``rmw_fastrtps``), so the sim is a node of the graph as
ROS 2's tools see it (``ros2 node list``, its publishers and subscriptions).

Messages cross as their CDR payloads: rclpy publishes the bytes ``abot_msgs_py`` encodes and hands
received samples over undecoded (``raw``), so the sim's core keeps the one message code the rest
of the Python side uses, and a malformed sample is rejected by our decoder with a reason instead of
being dropped unseen inside the middleware. rclpy still needs each type's generated type support:
``abot_msgs`` and ``unitree_go`` come from ``tools/build-ros-msgs.sh``, the standard types from the
ROS 2 wheels.
"""

from __future__ import annotations

import importlib
import os
from collections import deque
from pathlib import Path

import rclpy
import yaml
from rcl_interfaces.msg import SetParametersResult
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

import abot_msgs_py as msgs
from abot_msgs_py import topics

LOOPBACK_PROFILE = Path(__file__).resolve().parents[3] / "launch_configs" / "fastdds-loopback.xml"


def require_loopback() -> None:
    """The sim stands in for a robot on this machine only: refuse a Fast DDS set-up that would
    reach other hosts (``dds.networks: loopback`` must mean loopback; the package sets both when
    unset)."""
    scope = os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "")
    profile = os.environ.get("FASTDDS_DEFAULT_PROFILES_FILE", "")
    if scope != "LOCALHOST" or Path(profile).resolve() != LOOPBACK_PROFILE:
        raise RuntimeError(
            f"ROS_AUTOMATIC_DISCOVERY_RANGE={scope!r}, FASTDDS_DEFAULT_PROFILES_FILE={profile!r}: not "
            f"LOCALHOST and {LOOPBACK_PROFILE}, refusing to leave loopback"
        )


def qos(preset: str) -> QoSProfile:
    """The rclpy profile of a ``msgs/topics.yaml`` preset (``topics.preset_policies``, which
    ``topics.dds_qos`` reads too)."""
    reliable, transient_local, depth = topics.preset_policies(preset)
    return QoSProfile(
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if transient_local else DurabilityPolicy.VOLATILE,
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
    )


def ros_type(name: str) -> type:
    """The rclpy message class of ``pkg/Name``."""
    package, _, cls = name.partition("/")
    try:
        return getattr(importlib.import_module(f"{package}.msg"), cls)
    except (ImportError, AttributeError) as exc:
        raise RuntimeError(f"no rclpy type support for {name} (run tools/setup-python.sh): {exc}") from exc


class Writer:
    """A publisher of one declared topic, fed the objects ``abot_msgs_py`` builds."""

    def __init__(self, node, topic: topics.Topic) -> None:
        self.pub = node.create_publisher(ros_type(topic.type), topic.name, qos(topic.qos))

    def write(self, obj) -> None:
        self.pub.publish(msgs.encode(obj))

    def readers(self) -> int:
        return self.pub.get_subscription_count()


class Reader:
    """A subscription of one declared topic; ``take`` gives the payloads received since the last
    call, oldest first (at most ``keep`` of them: a reader that is not read keeps the newest)."""

    def __init__(self, node, topic: topics.Topic, keep: int = 256) -> None:
        self.queue: deque[bytes] = deque(maxlen=keep)
        self.received = 0
        self.sub = node.create_subscription(
            ros_type(topic.type), topic.name, self._on_sample, qos(topic.qos), raw=True
        )

    def _on_sample(self, data: bytes) -> None:
        self.queue.append(data)
        self.received += 1

    def take(self) -> list[bytes]:
        taken = list(self.queue)
        self.queue.clear()
        return taken

    def writers(self) -> int:
        return self.sub.get_publisher_count()


# Turns of the executor in a row that deliver no sample before `RosNode.drain` takes the queue as
# empty (one was not enough: another callback can take a turn while samples wait).
QUIET_TURNS = 4

REFUSED = "the sim's parameters are read once at start, from its launch config"


def ros_parameters(given: dict, prefix: str = "") -> dict:
    """The launch config's parameters as ROS parameter values: a mapping becomes dotted names
    (as the Rust nodes declare theirs), a list of numbers a double array; a list ROS cannot type
    (empty, or of mappings: pushes) is given as its YAML flow text."""
    out = {}
    for key, value in given.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(ros_parameters(value, f"{name}."))
        elif isinstance(value, list):
            if value and all(isinstance(v, str) for v in value):
                out[name] = list(value)
            elif value and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
                out[name] = [float(v) for v in value]
            elif value and all(isinstance(v, bool) for v in value):
                out[name] = list(value)
            else:
                out[name] = yaml.safe_dump(value, default_flow_style=True).strip()
        elif value is not None:
            out[name] = value
    return out


class RosNode:
    """An rclpy node with its own context on ``domain`` and a single-threaded executor, spun by
    the sim's loop (no thread of its own: the sim decides when samples are taken)."""

    def __init__(self, name: str, namespace: str, domain: int, use_sim_time: bool) -> None:
        self.context = rclpy.Context()
        # The sim handles SIGINT/SIGTERM itself (a clean stop between ticks).
        rclpy.init(context=self.context, domain_id=domain, signal_handler_options=SignalHandlerOptions.NO)
        # use_sim_time as the launch config gives every node (the sim's own clock is its ticks).
        self.node = rclpy.create_node(
            name,
            namespace=namespace or None,
            context=self.context,
            parameter_overrides=[Parameter("use_sim_time", value=use_sim_time)],
        )
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.readers: list[Reader] = []

    def declare(self, given: dict) -> None:
        """Declares the launch config's parameters (``ros2 param list/get`` show them); every set
        is refused with the reason."""
        for name, value in ros_parameters(given).items():
            self.node.declare_parameter(name, value)
        self.node.add_on_set_parameters_callback(
            lambda _: SetParametersResult(successful=False, reason=REFUSED)
        )

    def writer(self, topic: topics.Topic) -> Writer:
        return Writer(self.node, topic)

    def reader(self, topic: topics.Topic) -> Reader:
        reader = Reader(self.node, topic)
        self.readers.append(reader)
        return reader

    def _received(self) -> int:
        return sum(r.received for r in self.readers)

    def spin(self, timeout_s: float) -> None:
        """Waits up to ``timeout_s`` for a sample, then delivers those already waiting (each
        ``spin_once`` runs one callback) until a turn delivers none."""
        self.executor.spin_once(timeout_sec=timeout_s)
        self._deliver_waiting(quiet_turns=1)

    def drain(self) -> None:
        """Delivers every sample already waiting, without waiting for more: spins until a few
        turns in a row deliver none. ``spin(0.0)`` stops at the first turn that runs some other
        callback, and in real time that left LowCmds queued: a backlog the loop never caught up
        with, which applied each command 2 to 5 ticks after the state it answered (10 to 25 ms;
        0 to 1 with this)."""
        self._deliver_waiting(quiet_turns=QUIET_TURNS)

    def _deliver_waiting(self, quiet_turns: int) -> None:
        """Turns the executor without waiting until ``quiet_turns`` turns in a row deliver no
        sample."""
        quiet = 0
        for _ in range(256):  # bounded: a flood cannot hold the sim's tick
            before = self._received()
            self.executor.spin_once(timeout_sec=0.0)
            quiet = quiet + 1 if self._received() == before else 0
            if quiet >= quiet_turns:
                return

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)
