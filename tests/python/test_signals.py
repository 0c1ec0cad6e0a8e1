"""Every node survives being stopped and continued (SIGSTOP, then SIGCONT), as a debugger, a
container pause or a busy host does to it: within 100 ms of SIGCONT it talks again on its
output topic and keeps talking. Before tools/patches/rustdds-0.15.1-retry-interrupted-poll.patch,
RustDDS's event loops ended on the EINTR such a pair causes and the node went deaf and mute for
good. Runs the realtime demo and the lockstep walk graph, each on its own ROS_DOMAIN_ID, on loopback.

.venv/bin/python -m pytest tests/python/test_signals.py -s   # -s prints the measured figures
"""

from __future__ import annotations

import os
import signal
import threading
import time
from pathlib import Path

import pytest
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic

from graph_clients import Graph, OurTypes, cyclone_qos, topics

STOPPED_S = 0.5
BACK_WITHIN_S = 0.1  # the bound: talking again within 100 ms of SIGCONT
# What each node says most often: its output, with the rate it says it at (msgs/topics.yaml).
OUTPUT = {
    "mujoco_sim": topics.TUTU_LOWSTATE,
    "motor_bridge": topics.TUTU_LOWCMD,
    "behavior_arbiter": topics.ARBITER_COMMAND,
    "perceptive_locomotion": topics.JOINT_TARGETS_LOCOMOTION,
    "motion_tracker": topics.JOINT_TARGETS_TRACKING,
    "ik_reference": topics.IK_STATUS,
}


class Arrivals:
    """When each sample of some topics arrived here (monotonic s), read on a thread of its own."""

    def __init__(self, ours: OurTypes, watched) -> None:
        self.times: dict[str, list[float]] = {t.name: [] for t in watched}
        qos = cyclone_qos("reliable", "volatile")
        self._readers = [
            (t.name, DataReader(ours.dp, Topic(ours.dp, t.dds_name, t.msg_type()), qos=qos)) for t in watched
        ]
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._poll, daemon=True)
        self._thread.start()

    def _poll(self) -> None:
        while not self._stop.is_set():
            for name, reader in self._readers:
                n = len(reader.take(N=500))
                if n:
                    self.times[name].extend([time.monotonic()] * n)
            time.sleep(0.001)

    def first_after(self, name: str, t: float, timeout: float) -> float | None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            later = [x for x in self.times[name] if x > t]
            if later:
                return later[0]
            time.sleep(0.002)
        return None

    def count_between(self, name: str, t0: float, t1: float) -> int:
        return sum(1 for x in self.times[name] if t0 < x <= t1)

    def close(self) -> None:
        self._stop.set()
        self._thread.join()


def node_pids(launcher: int) -> dict[str, int]:
    """The launcher's children by node name (their command line names the node's params file)."""
    pids = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            cmdline = (entry / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if int(stat.rsplit(")", 1)[1].split()[1]) != launcher:
            continue
        for node in OUTPUT:
            if any(node.encode() in arg for arg in cmdline):
                pids[node] = int(entry.name)
    return pids


def stop_and_continue_each(config: str, domain: int, nodes: list[str]) -> None:
    with Graph(config, domain) as graph:
        ours = OurTypes(domain)
        arrivals = Arrivals(ours, [OUTPUT[n] for n in nodes])
        try:
            for node in nodes:
                name = OUTPUT[node].name
                arrivals.first_after(name, time.monotonic(), 60) or pytest.fail(f"{node}: no {name}")
            pids = node_pids(graph.proc.pid)
            assert sorted(pids) == sorted(nodes), f"{pids}\n" + "\n".join(graph.lines[-30:])
            for node in nodes:
                name, rate = OUTPUT[node].name, OUTPUT[node].rate_hz
                os.kill(pids[node], signal.SIGSTOP)
                time.sleep(STOPPED_S)
                resumed = time.monotonic()
                os.kill(pids[node], signal.SIGCONT)
                back = arrivals.first_after(name, resumed, 5.0)
                time.sleep(1.0)
                # Still talking a second later, at a good part of its rate.
                steady = arrivals.count_between(name, resumed + 0.5, resumed + 1.0)
                delay = "never" if back is None else f"{(back - resumed) * 1e3:.1f} ms"
                print(f"{config} {node}: {name} again {delay} after SIGCONT, {steady / 0.5:.0f}/s after")
                assert back is not None and back - resumed <= BACK_WITHIN_S, (
                    f"{node} silent on {name} after SIGCONT ({delay})\n" + "\n".join(graph.log(node)[-10:])
                )
                half = 0.5 * rate * 0.5
                assert steady >= half, f"{node}: {steady} samples of {name} in 0.5 s (rate {rate} Hz)"
                assert graph.proc.poll() is None, "the graph went away"
            assert not graph.log("poll failed") and not graph.log("DDS stopped working"), graph.log("poll")
        finally:
            arrivals.close()
            ours.close()


def test_every_node_of_the_realtime_demo_talks_again_after_sigstop_sigcont(ros_domain):
    stop_and_continue_each("launch_configs/sim.yaml", ros_domain, list(OUTPUT))


def test_every_node_of_the_lockstep_graph_talks_again_after_sigstop_sigcont(ros_domain):
    nodes = ["mujoco_sim", "motor_bridge", "behavior_arbiter", "perceptive_locomotion"]
    stop_and_continue_each("launch_configs/sim_walk.yaml", ros_domain, nodes)
