#!/usr/bin/env python3
"""DDS echo node for interop tests: republishes every sample of ROS topic --sub on ROS topic --pub.

    dds_echo.py --type abot_msgs/LowState --sub /ping --pub /pong [--count N]

A cyclonedds participant on domain ``$ROS_DOMAIN_ID`` (default 0) reads ``rt/ping`` and writes each sample
unchanged to ``rt/pong``; both endpoints are reliable, volatile, keep-last 10. It prints ``ready`` (flushed)
once the reader and the writer exist, and exits 0 after N echoes (``--count``) or on SIGTERM/SIGINT.
It blocks in a waitset (woken by data), so an echo costs one take + one write, no polling delay.

``--ping N`` turns it into the other side: it waits until both topics are matched, then sends N samples on
--pub one at a time, waits for each to come back on --sub and prints one JSON line with round-trip
statistics in microseconds. Two processes on a random domain measure Python->Python latency::

    ROS_DOMAIN_ID=$d dds_echo.py --type abot_msgs/LowState --sub /ping --pub /pong &
    ROS_DOMAIN_ID=$d dds_echo.py --type abot_msgs/LowState --ping 1000 --pub /ping --sub /pong

Unless CYCLONEDDS_URI is already set, it is set (before cyclonedds is imported) to
``launch_configs/cyclonedds-loopback.xml`` of this repository: interface ``lo`` only, no multicast, unicast
discovery to 127.0.0.1, so no traffic leaves the machine.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
LOOPBACK_CONFIG = ROOT / "launch_configs" / "cyclonedds-loopback.xml"

# Must happen before cyclonedds (imported by abot_msgs_py) creates anything.
if not os.environ.get("CYCLONEDDS_URI"):
    os.environ["CYCLONEDDS_URI"] = LOOPBACK_CONFIG.as_uri()

sys.path.insert(0, str(ROOT / "msgs" / "python"))

from cyclonedds.core import GuardCondition, InstanceState, ReadCondition, SampleState, ViewState, WaitSet  # noqa: E402
from cyclonedds.domain import DomainParticipant  # noqa: E402
from cyclonedds.pub import DataWriter  # noqa: E402
from cyclonedds.qos import Policy, Qos  # noqa: E402
from cyclonedds.sub import DataReader  # noqa: E402
from cyclonedds.topic import Topic  # noqa: E402
from cyclonedds.util import duration  # noqa: E402

import abot_msgs_py as msgs  # noqa: E402

QOS = Qos(
    Policy.Reliability.Reliable(max_blocking_time=duration(milliseconds=100)),
    Policy.Durability.Volatile,
    Policy.History.KeepLast(10),
)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--type", required=True, help="message type, e.g. abot_msgs/LowState")
    p.add_argument("--sub", required=True, help="ROS topic to read, e.g. /ping (DDS rt/ping)")
    p.add_argument("--pub", required=True, help="ROS topic to write, e.g. /pong (DDS rt/pong)")
    p.add_argument("--count", type=int, default=None, help="exit 0 after this many echoes")
    p.add_argument("--ping", type=int, default=None, metavar="N", help="send N pings and report round trips")
    p.add_argument("--timeout", type=float, default=30.0, help="--ping: seconds to wait for matching")
    return p.parse_args(argv)


class Node:
    def __init__(self, type_name: str, sub: str, pub: str) -> None:
        self.cls = msgs.get(type_name)
        domain = int(os.environ.get("ROS_DOMAIN_ID") or 0)
        self.participant = DomainParticipant(domain)
        sub_name, pub_name = msgs.dds_topic(sub), msgs.dds_topic(pub)
        sub_topic = Topic(self.participant, sub_name, self.cls)
        pub_topic = sub_topic if pub_name == sub_name else Topic(self.participant, pub_name, self.cls)
        self.reader = DataReader(self.participant, sub_topic, qos=QOS)
        self.writer = DataWriter(self.participant, pub_topic, qos=QOS)
        self.waitset = WaitSet(self.participant)
        self.data = ReadCondition(self.reader, SampleState.NotRead | ViewState.Any | InstanceState.Any)
        self.waitset.attach(self.data)
        self.wake = GuardCondition(self.participant)
        self.waitset.attach(self.wake)
        self.stop = False

    def request_stop(self, *_: object) -> None:
        self.stop = True
        self.wake.set(True)

    def take(self, timeout_s: float) -> list:
        """Data samples that arrived, blocking up to timeout_s for the first one. Instance-state
        notifications (e.g. "no writers" when the peer exits) carry no data and are dropped."""
        samples = self.reader.take(N=64)
        if not samples:
            self.waitset.wait(duration(seconds=timeout_s))
            samples = self.reader.take(N=64)
        return [s for s in samples if s.sample_info.valid_data]


def echo(node: Node, count: int | None) -> int:
    echoed = 0
    while not node.stop:
        # The timeout only bounds how late a signal is noticed; data wakes the waitset at once.
        for sample in node.take(0.2):
            node.writer.write(sample)
            echoed += 1
            if count is not None and echoed >= count:
                return 0
    return 0


def ping(node: Node, n: int, match_timeout: float) -> int:
    deadline = time.monotonic() + match_timeout
    while (
        node.writer.get_publication_matched_status().current_count < 1
        or node.reader.get_subscription_matched_status().current_count < 1
    ):
        if time.monotonic() > deadline or node.stop:
            print(json.dumps({"error": "no echo peer matched"}), flush=True)
            return 1
        time.sleep(0.01)
    time.sleep(0.2)  # let the peer's reader/writer pair finish matching in both directions
    has_stamp = "header" in {f.name for f in node.cls.__ros_spec__.fields}
    rtts: list[float] = []
    lost = 0
    for i in range(n):
        if node.stop:
            break
        sample = node.cls()
        if has_stamp:
            sample.header.stamp.sec = i
        t0 = time.perf_counter()
        node.writer.write(sample)
        got = False
        while not got and time.perf_counter() - t0 < 1.0:
            for s in node.take(0.2):
                if not has_stamp or s.header.stamp.sec == i:
                    got = True
        if got:
            rtts.append((time.perf_counter() - t0) * 1e6)
        else:
            lost += 1
    if not rtts:
        print(json.dumps({"error": "no echo received", "lost": lost}), flush=True)
        return 1
    rtts.sort()

    def pct(q: float) -> float:
        return round(rtts[min(len(rtts) - 1, int(q * len(rtts)))], 1)

    result = {
        "type": node.cls.__ros_name__,
        "payload_bytes": len(msgs.encode(node.cls())),
        "n": len(rtts),
        "lost": lost,
        "rtt_us": {
            "min": round(rtts[0], 1),
            "p50": round(statistics.median(rtts), 1),
            "p90": pct(0.90),
            "p99": pct(0.99),
            "max": round(rtts[-1], 1),
            "mean": round(statistics.fmean(rtts), 1),
        },
    }
    print(json.dumps(result), flush=True)
    return 0 if lost == 0 else 1


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    node = Node(args.type, args.sub, args.pub)
    signal.signal(signal.SIGTERM, node.request_stop)
    signal.signal(signal.SIGINT, node.request_stop)
    print("ready", flush=True)
    if args.ping is not None:
        return ping(node, args.ping, args.timeout)
    return echo(node, args.count)


if __name__ == "__main__":
    sys.exit(main())
