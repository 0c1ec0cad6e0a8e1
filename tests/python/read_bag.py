"""Reads a rosbag2 bag made by `abot record` with two independent ROS tools' readers and prints
what they decoded, for tests/record_replay.rs to compare against the published values.

Usage: read_bag.py BAG_DIR --topic /tutu/lowcmd [--topic ...] [--limit N]
Prints one JSON document: {"mcap_ros2": {topic: [values...]}, "rosbags": {topic: [values...]}},
each value the message as a plain dict (arrays as lists), in recorded order.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader


def plain(value):
    """A decoded message (from either reader) as JSON-able plain data."""
    if isinstance(value, np.ndarray):
        return [plain(v) for v in value.tolist()]
    if isinstance(value, (bytes, bytearray)):
        return list(value)
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, (bool, int, float, str)) or value is None:
        return value
    if isinstance(value, np.generic):
        return value.item()
    if dataclasses.is_dataclass(value):
        fields = [f.name for f in dataclasses.fields(value)]
    else:
        fields = getattr(value, "__slots__", None) or [k for k in vars(value) if not k.startswith("_")]
    # ROS 2 field names are lower case; upper-case names are the message's constants.
    return {
        name: plain(getattr(value, name))
        for name in fields
        if not name.startswith("_") and not name.isupper()
    }


def with_mcap_ros2(bag: Path, topics: list[str], limit: int) -> dict:
    out: dict[str, list] = {t: [] for t in topics}
    mcap_file = next(bag.glob("*.mcap"))
    with mcap_file.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _schema, channel, _message, decoded in reader.iter_decoded_messages(topics=topics):
            if len(out[channel.topic]) < limit:
                out[channel.topic].append(plain(decoded))
    return out


def with_rosbags(bag: Path, topics: list[str], limit: int) -> dict:
    out: dict[str, list] = {t: [] for t in topics}
    with AnyReader([bag]) as reader:
        connections = [c for c in reader.connections if c.topic in topics]
        for connection, _timestamp, raw in reader.messages(connections=connections):
            if len(out[connection.topic]) < limit:
                out[connection.topic].append(plain(reader.deserialize(raw, connection.msgtype)))
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("bag", type=Path)
    parser.add_argument("--topic", action="append", required=True)
    parser.add_argument("--limit", type=int, default=1 << 30)
    args = parser.parse_args()
    result = {
        "mcap_ros2": with_mcap_ros2(args.bag, args.topic, args.limit),
        "rosbags": with_rosbags(args.bag, args.topic, args.limit),
    }
    json.dump(result, sys.stdout)
    return 0


if __name__ == "__main__":
    sys.exit(main())
