"""The graph's topics, declared once in ``msgs/topics.yaml`` (Rust reads the same file at build time:
``abot_msgs::topics``).

API::

    from abot_msgs_py import topics
    topics.TUTU_LOWSTATE.name == "/tutu/lowstate"     # one constant per entry, named by its key
    topics.TUTU_LOWSTATE.type == "abot_msgs/LowState"
    topics.TUTU_LOWSTATE.dds_name == "rt/tutu/lowstate"
    topics.TUTU_LOWSTATE.msg_type()                   # the generated class
    topics.TUTU_LOWSTATE.dds_qos()                    # cyclonedds Qos of its preset
    topics.ALL                                        # every Topic, in the file's order
    topics.by_name("/clock")                          # KeyError for an undeclared name
    topics.dds_qos("sensor")                          # a preset by name
    topics.load(path)                                 # another file, validated the same way

Every entry is checked on load (the same rules as ``msgs/rust/build.rs``): exactly the fields
``key, name, type, qos, foreign, rate_hz``; unique keys and names; a ROS name starting with ``/``;
a ``pkg/Name`` type this package defines; a known QoS preset; ``rate_hz`` > 0 or null. A bad entry
is a ``ValueError`` naming the file and the entry.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml
from cyclonedds.qos import Policy, Qos
from cyclonedds.util import duration

from . import dds_topic, get

TOPICS_FILE = Path(__file__).resolve().parents[2] / "topics.yaml"
"""``msgs/topics.yaml``: next to the ``<pkg>/msg`` folders the message types come from."""

PRESETS = ("default", "sensor", "command", "latched")
"""The QoS presets an entry may name (``abot_runtime::qos`` has the same four)."""

_FIELDS = ("key", "name", "type", "qos", "foreign", "rate_hz")
_KEY = re.compile(r"[a-z][a-z0-9_]*")
_ROS_NAME = re.compile(r"(/[A-Za-z_][A-Za-z0-9_]*)+")
_TYPE = re.compile(r"[A-Za-z_][A-Za-z0-9_]*/[A-Za-z_][A-Za-z0-9_]*")
# Module attributes a key must not shadow once upper-cased.
_RESERVED = {"ALL", "PRESETS", "PRESET_POLICIES", "TOPICS_FILE"}


def _reliable() -> Policy.Reliability.Reliable:
    return Policy.Reliability.Reliable(max_blocking_time=duration(milliseconds=100))


# Per preset: (reliable, transient local, keep-last depth); both DDS stacks' QoS are made from it.
PRESET_POLICIES = {
    "default": (True, False, 10),
    "sensor": (False, False, 1),
    "command": (True, False, 1),
    "latched": (True, True, 1),
}


def preset_policies(preset: str) -> tuple[bool, bool, int]:
    """``(reliable, transient_local, depth)`` of a preset."""
    if preset not in PRESET_POLICIES:
        raise ValueError(f"unknown QoS preset {preset!r} (known: {', '.join(PRESETS)})")
    return PRESET_POLICIES[preset]


def dds_qos(preset: str) -> Qos:
    """The cyclonedds ``Qos`` of a preset:

    - ``default``: ROS 2's default profile, reliable, volatile, keep last 10;
    - ``sensor``: best effort, volatile, keep last 1;
    - ``command``: reliable, volatile, keep last 1 (only the newest command matters);
    - ``latched``: reliable, transient local, keep last 1 (a late reader gets the current value).

    Reliable writers block at most 100 ms for send-window space (cyclonedds' own default)."""
    reliable, transient_local, depth = preset_policies(preset)
    return Qos(
        _reliable() if reliable else Policy.Reliability.BestEffort,
        Policy.Durability.TransientLocal if transient_local else Policy.Durability.Volatile,
        Policy.History.KeepLast(depth),
    )


@dataclass(frozen=True)
class Topic:
    """One declared topic."""

    key: str
    name: str
    type: str
    """``pkg/Name``"""
    qos: str
    """The preset its writers in this repository use (``PRESETS``)."""
    foreign: bool
    """Writers from outside the graph are expected: our readers accept any sensible QoS."""
    rate_hz: float | None
    """The writer's nominal rate; None when on demand."""

    @property
    def dds_name(self) -> str:
        """``/tutu/lowstate`` -> ``rt/tutu/lowstate``."""
        return dds_topic(self.name)

    def msg_type(self) -> type:
        """The generated message class of ``type``."""
        return get(self.type)

    def dds_qos(self) -> Qos:
        """The cyclonedds ``Qos`` of its preset."""
        return dds_qos(self.qos)


def load(path: str | Path = TOPICS_FILE) -> tuple[Topic, ...]:
    """Every entry of a topics file, in its order, validated (``ValueError`` naming the entry)."""
    path = Path(path)
    try:
        doc = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise ValueError(f"{path}: cannot read: {exc}") from exc
    if not isinstance(doc, list):
        raise ValueError(f"{path}: the top level must be a list of topics")
    out: list[Topic] = []
    keys: set[str] = set()
    names: set[str] = set()
    for i, entry in enumerate(doc):
        topic = _entry(entry, f"{path}: entry {i}")
        where = f"{path}: entry {i} ({topic.key})"
        if topic.key in keys:
            raise ValueError(f"{where}: duplicate key {topic.key!r}")
        if topic.name in names:
            raise ValueError(f"{where}: duplicate name {topic.name!r}")
        keys.add(topic.key)
        names.add(topic.name)
        out.append(topic)
    return tuple(out)


def _entry(entry: Any, where: str) -> Topic:
    if not isinstance(entry, dict):
        raise ValueError(f"{where}: must be a mapping with {', '.join(_FIELDS)}, got {entry!r}")
    key = entry.get("key")
    if isinstance(key, str):
        where = f"{where} ({key})"
    unknown = [k for k in entry if k not in _FIELDS]
    if unknown:
        raise ValueError(
            f"{where}: unknown field(s) {', '.join(map(repr, unknown))} (known: {', '.join(_FIELDS)})"
        )
    missing = [k for k in _FIELDS if k not in entry]
    if missing:
        raise ValueError(f"{where}: missing field(s) {', '.join(missing)}")
    name, type_name, qos, foreign, rate = (entry[k] for k in _FIELDS[1:])
    if not (isinstance(key, str) and _KEY.fullmatch(key)) or key.upper() in _RESERVED:
        raise ValueError(
            f"{where}: key must be a lower-case identifier (and not all, presets, topics_file), got {key!r}"
        )
    if not (isinstance(name, str) and _ROS_NAME.fullmatch(name)):
        raise ValueError(f"{where}: name must be a ROS topic name starting with '/', got {name!r}")
    if not (isinstance(type_name, str) and _TYPE.fullmatch(type_name)):
        raise ValueError(f"{where}: type must be pkg/Name, got {type_name!r}")
    try:
        get(type_name)
    except KeyError as exc:
        raise ValueError(f"{where}: {exc.args[0]}") from exc
    if qos not in PRESETS:
        raise ValueError(f"{where}: unknown qos {qos!r} (known: {', '.join(PRESETS)})")
    if not isinstance(foreign, bool):
        raise ValueError(f"{where}: foreign must be true or false, got {foreign!r}")
    if rate is not None and (
        isinstance(rate, bool) or not isinstance(rate, int | float) or not (math.isfinite(rate) and rate > 0)
    ):
        raise ValueError(f"{where}: rate_hz must be a number > 0 or null, got {rate!r}")
    return Topic(key, name, type_name, qos, foreign, None if rate is None else float(rate))


ALL: tuple[Topic, ...] = load()
"""Every topic of ``msgs/topics.yaml``, in the file's order."""

_BY_NAME = {t.name: t for t in ALL}
globals().update({t.key.upper(): t for t in ALL})


def by_name(name: str) -> Topic:
    """The declared topic of this ROS name (``/tutu/lowstate``)."""
    try:
        return _BY_NAME[name]
    except KeyError:
        raise KeyError(f"topic {name!r} is not declared in {TOPICS_FILE}") from None


def __getattr__(attr: str) -> Any:
    # Only reached for a missing attribute: say so when it looks like a topic constant.
    hint = f" (no topic with key {attr.lower()!r} in {TOPICS_FILE})" if attr.isupper() else ""
    raise AttributeError(f"module {__name__!r} has no attribute {attr!r}{hint}")
