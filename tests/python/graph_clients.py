"""Foreign clients of a running graph, as a ROS 2 user's tools are: real ROS 2 rclpy (Fast DDS) for
the standard types, a cyclonedds participant for ours (`abot_msgs`: rclpy could load them now that
setup generates them for the sim, but a second foreign DDS implementation on the wire tests more).
Both are pinned to loopback on the test's own domain.

`Graph` launches a launch config with `target/release/abot launch` and collects its log lines.
"""

from __future__ import annotations

import os
import queue
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path[:0] = [str(ROOT / "msgs" / "python")]
# Both DDS stacks on loopback only, set before either starts.
os.environ.setdefault("CYCLONEDDS_URI", (ROOT / "launch_configs" / "cyclonedds-loopback.xml").as_uri())
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("FASTDDS_DEFAULT_PROFILES_FILE", str(ROOT / "launch_configs" / "fastdds-loopback.xml"))

import rclpy  # noqa: E402
import rclpy.qos as rq  # noqa: E402
import yaml  # noqa: E402
from cyclonedds.core import Policy, Qos  # noqa: E402
from cyclonedds.domain import DomainParticipant  # noqa: E402
from cyclonedds.pub import DataWriter  # noqa: E402
from cyclonedds.sub import DataReader  # noqa: E402
from cyclonedds.topic import Topic  # noqa: E402
from cyclonedds.util import duration  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402

import abot_msgs_py as msgs  # noqa: E402
from abot_msgs_py import topics  # noqa: E402

# The four writer profiles a foreign tool may use: {reliable, best effort} x {volatile, transient local}.
QOS_MATRIX = [(rel, dur) for rel in ("reliable", "best_effort") for dur in ("volatile", "transient_local")]


def rclpy_qos(reliability: str, durability: str, depth: int = 10) -> rq.QoSProfile:
    return rq.QoSProfile(
        depth=depth,
        reliability=rq.ReliabilityPolicy.RELIABLE
        if reliability == "reliable"
        else rq.ReliabilityPolicy.BEST_EFFORT,
        durability=(
            rq.DurabilityPolicy.VOLATILE if durability == "volatile" else rq.DurabilityPolicy.TRANSIENT_LOCAL
        ),
    )


def cyclone_qos(reliability: str, durability: str, depth: int = 10, *extra) -> Qos:
    rel = (
        Policy.Reliability.Reliable(max_blocking_time=duration(milliseconds=100))
        if reliability == "reliable"
        else Policy.Reliability.BestEffort
    )
    dur = Policy.Durability.Volatile if durability == "volatile" else Policy.Durability.TransientLocal
    return Qos(rel, dur, Policy.History.KeepLast(depth), *extra)


class Graph:
    """`abot launch CONFIG` on `domain`; stopped with SIGINT by `stop()` (or the context manager)."""

    def __init__(
        self, config: str | Path, domain: int, params: dict | None = None, record: bool = False
    ) -> None:
        self.domain = domain
        self.run_dir = Path(tempfile.mkdtemp(prefix="abot-pytest-"))
        # A copy of the config with some node parameters changed ({node: {param: value}}), and
        # recording off unless asked for.
        spec = yaml.safe_load((ROOT / config).read_text())
        for node in spec["nodes"]:
            node.setdefault("params", {}).update((params or {}).get(node["name"], {}))
        spec.setdefault("record", {})["enabled"] = record
        # Inside the repository (the launcher runs nodes from the folder that holds launch_configs/).
        folder = ROOT / "runs" / "pytest"
        folder.mkdir(parents=True, exist_ok=True)
        config = folder / f"{Path(config).stem}-{domain}.yaml"
        config.write_text(yaml.safe_dump(spec))
        abot = ROOT / "target" / "release" / "abot"
        assert abot.exists(), f"{abot} is missing: run `cargo build --release` first"
        env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
        self.proc = subprocess.Popen(
            [str(abot), "launch", str(config), "--run-dir", str(self.run_dir / "run")],
            cwd=ROOT,
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        self.lines: list[str] = []
        self._queue: queue.Queue[str] = queue.Queue()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))

    def log(self, contains: str) -> list[str]:
        return [line for line in self.lines if contains in line]

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()

    def __enter__(self) -> Graph:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


class RosClient:
    """A real ROS 2 node (rclpy, Fast DDS), spun on a thread of its own."""

    def __init__(self, domain: int, name: str = "foreign_client") -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._stop.is_set() and self.context.ok():
            self.executor.spin_once(timeout_sec=0.01)

    def publisher(self, msg_type, topic: str, qos: rq.QoSProfile):
        return self.node.create_publisher(msg_type, topic, qos)

    def subscribe(self, msg_type, topic: str, qos: rq.QoSProfile, callback):
        return self.node.create_subscription(msg_type, topic, callback, qos)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


class OurTypes:
    """A cyclonedds participant that reads the graph's status topics (newest of each) and writes
    our own message types with any QoS."""

    STATUS = (
        topics.BEHAVIOR_STATE,
        topics.BRIDGE_STATUS,
        topics.LOCOMOTION_STATUS,
        topics.TRACKING_STATUS,
        topics.IK_STATUS,
    )

    def __init__(self, domain: int) -> None:
        self.dp = DomainParticipant(domain)
        self.newest: dict[str, object] = {}
        self.keep: list[object] = []  # writers a test keeps alive
        self._lock = threading.Lock()
        self._readers = []
        for topic in self.STATUS:
            # Reliable, and transient local for a latched topic, to get its current value at once.
            qos = cyclone_qos("reliable", "transient_local" if topic.qos == "latched" else "volatile")
            reader = DataReader(self.dp, Topic(self.dp, topic.dds_name, topic.msg_type()), qos=qos)
            self._readers.append((topic.name, reader))
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._poll, daemon=True)
        self._thread.start()

    def _poll(self) -> None:
        while not self._stop.is_set():
            for topic, reader in self._readers:
                for sample in reader.take(N=50):
                    with self._lock:
                        self.newest[topic] = sample
            time.sleep(0.005)

    def get(self, topic: str):
        with self._lock:
            return self.newest.get(topic)

    def wait_for(self, predicate, timeout: float, what: str, seen=None):
        """Polls `predicate(self)` until true; returns its value or fails naming `what`, and what
        `seen()` reports then (the state that did not satisfy it)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            value = predicate(self)
            if value:
                return value
            time.sleep(0.02)
        raise AssertionError(
            f"timed out after {timeout} s waiting for {what}" + (f"; {seen()}" if seen else "")
        )

    def input_stats(self, status_topic: str, topic: str):
        """The `inputs` entry for `topic` in the newest status message of `status_topic`."""
        status = self.get(status_topic)
        if status is None:
            return None
        return next((s for s in status.inputs if s.topic == topic), None)

    def writer(self, type_name: str, topic: str, qos: Qos) -> DataWriter:
        cls = msgs.get(type_name)
        return DataWriter(self.dp, Topic(self.dp, msgs.dds_topic(topic), cls), qos=qos)

    def command(self, writer: DataWriter, skill: str, **fields) -> None:
        cls = msgs.get("abot_msgs/BehaviorCommand")
        writer.write(cls(skill=skill, **fields))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
