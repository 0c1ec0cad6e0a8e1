"""Pauses in the motor loop's streams, read from an `abot soak` run folder's bag.

For the robot's state (`/tutu/lowstate`), the bridge's relay of it (`/motor_bridge/lowstate`) and
the motor commands (`/tutu/lowcmd`), as the recorder received them: every gap between two samples
longer than `--gap-ms`, with (for the states) how far the stamps moved across it (one tick: the
sample came late; more: samples were skipped), and the nearest return of a node the soak had
killed or stopped: the end of a silence of its status topic (`NODES`), read from the same bag.
Times are seconds since the bag's first sample.

Usage: .venv/bin/python tools/soak_gaps.py runs/soak-<time> [--gap-ms 40]
"""

from __future__ import annotations

import argparse
import struct
from pathlib import Path

from mcap.reader import make_reader

STREAMS = ["/tutu/lowstate", "/motor_bridge/lowstate", "/tutu/lowcmd"]
# LowState's CDR starts with the encapsulation header (4 bytes), then std_msgs/Header's stamp.
STAMPED = {"/tutu/lowstate", "/motor_bridge/lowstate"}
# The nodes the soak faults, by a status topic each publishes at 10 Hz while it runs.
NODES = {
    "/behavior/state": "behavior_arbiter",
    "/locomotion/status": "perceptive_locomotion",
    "/motion_tracker/status": "motion_tracker",
}
# A status topic silent this long: its node was killed or stopped (ns).
SILENCE = 500_000_000


def read(bag: Path) -> tuple[dict[str, list[tuple[int, int]]], list[tuple[int, str, int]], int]:
    """Per stream (receipt time, stamp) in ns; the returns of the faulted nodes (time back, node,
    how long it was silent); the bag's first receipt time."""
    samples: dict[str, list[tuple[int, int]]] = {t: [] for t in STREAMS}
    last_status: dict[str, int] = {}
    returns = []
    first = None
    with bag.open("rb") as f:
        for _, channel, message in make_reader(f).iter_messages(topics=[*STREAMS, *NODES]):
            t = message.log_time
            first = t if first is None else first
            if channel.topic in NODES:
                before = last_status.get(channel.topic)
                if before is not None and t - before > SILENCE:
                    returns.append((t, NODES[channel.topic], t - before))
                last_status[channel.topic] = t
                continue
            stamp = 0
            if channel.topic in STAMPED:
                sec, nanosec = struct.unpack_from("<iI", message.data, 4)
                stamp = sec * 1_000_000_000 + nanosec
            samples[channel.topic].append((t, stamp))
    return samples, returns, first or 0


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("run", type=Path, help="an `abot soak` run folder")
    parser.add_argument("--gap-ms", type=float, default=40.0, help="report gaps longer than this")
    args = parser.parse_args()
    bag = next((args.run / "graph" / "bag").glob("*.mcap"))
    samples, returns, first = read(bag)
    limit = int(args.gap_ms * 1e6)
    for topic in STREAMS:
        stream = samples[topic]
        gaps = [(a, b) for a, b in zip(stream, stream[1:], strict=False) if b[0] - a[0] > limit]
        longest = max((b[0] - a[0] for a, b in gaps), default=0) / 1e6
        print(
            f"{topic}: {len(stream)} samples, {len(gaps)} gaps > {args.gap_ms:g} ms "
            f"(longest {longest:.1f} ms)"
        )
        for a, b in gaps:
            moved = f", stamps {(b[1] - a[1]) / 1e6:5.1f} ms apart" if topic in STAMPED else ""
            back = min(returns, key=lambda r: abs(r[0] - a[0]), default=None)
            near = (
                f"; {back[1]} back after {back[2] / 1e9:.1f} s silent, {(a[0] - back[0]) / 1e9:+.2f} s"
                if back
                else ""
            )
            print(f"  at {(a[0] - first) / 1e9:8.2f} s: {(b[0] - a[0]) / 1e6:6.1f} ms{moved}{near}")
    print(f"{len(returns)} returns of faulted nodes")


if __name__ == "__main__":
    main()
