"""Python (cyclonedds) types of every ROS 2 message defined by the ``.msg`` files in ``msgs/``.

At import this parses ``msgs/**/<pkg>/msg/*.msg`` (the directory two levels above this package) and builds
one cyclonedds ``IdlStruct`` dataclass per message, with the DDS type name ROS 2 uses
(``abot_msgs::msg::dds_::LowState_``), so the classes interoperate with ROS 2 (rmw_cyclonedds) and with
ros2-client/RustDDS. Nothing repeats a layout by hand.

API::

    import abot_msgs_py as m
    LowState = m.get("abot_msgs/LowState")        # also "abot_msgs/msg/LowState" or the DDS name
    m.all_types()                                 # {"abot_msgs/LowState": LowState, ...}
    m.abot_msgs.LowState, m.geometry_msgs.Twist   # the same classes, by package
    msg = LowState()                              # ROS defaults (0, "", False, Quaternion w=1, ...)
    LowCmd.MODE_SERVO == 1                        # constants are class attributes (+ __ros_constants__)
    m.to_dict(msg); m.from_dict("abot_msgs/LowState", d)
    data = m.encode(msg)                          # b"\\x00\\x01\\x00\\x00" + little-endian XCDR1 body
    m.decode("abot_msgs/LowState", data)          # strict: ValueError on anything malformed
    m.dds_topic("/motor_bridge/lowstate") == "rt/motor_bridge/lowstate"

The project's other shared declarations live here too: ``abot_msgs_py.topics`` (every topic of the graph,
from ``msgs/topics.yaml``) and ``abot_msgs_py.profile`` (the robot profile, ``urdf/tutu.yaml``).

Field values: see ``_build`` (uint8/byte/char arrays and sequences are ``bytes``). Encoding details and what
cyclonedds does about XCDR1/XCDR2 and padding: see ``_cdr``.
"""

from __future__ import annotations

import difflib
import sys
from pathlib import Path
from types import SimpleNamespace
from typing import Any

from cyclonedds.idl import IdlStruct
from cyclonedds.idl._support import Endianness

from . import _convert
from ._build import build_all
from ._cdr import ENCAPSULATIONS, Codec
from ._parse import Constant, Field, FieldType, MsgParseError, MsgSpec, load_specs, parse_msg

__all__ = [
    "MSGS_DIR",
    "ENCAPSULATIONS",
    "Constant",
    "Field",
    "FieldType",
    "MsgParseError",
    "MsgSpec",
    "all_types",
    "dds_topic",
    "decode",
    "encode",
    "from_dict",
    "get",
    "parse_msg",
    "spec",
    "to_dict",
]

_LITTLE = sys.byteorder == "little"

MSGS_DIR = Path(__file__).resolve().parent.parent.parent
"""The directory whose ``<pkg>/msg/*.msg`` files define the types (``/work/main/msgs``)."""

_SPECS: dict[str, MsgSpec] = load_specs(MSGS_DIR)
_TYPES: dict[str, type] = build_all(_SPECS)
_BY_DDS_NAME: dict[str, type] = {cls.__idl_typename__: cls for cls in _TYPES.values()}
for _cls in _TYPES.values():
    _cls.__ros_registry__ = _TYPES
_CODEC = Codec(_TYPES)


def _serialize(
    self: Any, buffer: Any = None, endianness: Any = None, use_version_2: bool | None = None
) -> bytes:
    # What cyclonedds' DataWriter calls: XCDR1 little-endian goes through our faster, byte-identical encoder.
    if buffer is None and not use_version_2 and endianness in (None, Endianness.Little) and _LITTLE:
        return _CODEC.encode(self)
    return IdlStruct.serialize(self, buffer=buffer, endianness=endianness, use_version_2=use_version_2)


def _deserialize(cls: type, data: bytes, has_header: bool = True, use_version_2: bool | None = None) -> Any:
    # What cyclonedds' DataReader calls: XCDR1 goes through the strict decoder (ValueError when malformed);
    # XCDR2, which only a non-ROS peer would send, is left to cyclonedds.
    if has_header and use_version_2 is None and len(data) >= 2 and data[0] == 0 and data[1] in (0, 1):
        return _CODEC.decode(cls, data)
    return cls.__idl__.deserialize(data, has_header=has_header, use_version_2=use_version_2)


for _cls in _TYPES.values():
    _cls.serialize = _serialize
    _cls.deserialize = classmethod(_deserialize)

# Package namespaces: abot_msgs_py.abot_msgs.LowState, abot_msgs_py.std_msgs.Header, ...
for _name, _cls in _TYPES.items():
    _pkg = _name.split("/")[0]
    if _pkg not in globals():
        globals()[_pkg] = SimpleNamespace()
    setattr(globals()[_pkg], _cls.__name__, _cls)
del _name, _cls, _pkg


def get(name: str | type) -> type:
    """The class of ``pkg/Type``, ``pkg/msg/Type`` or ``pkg::msg::dds_::Type_`` (a class: returned as is)."""
    if isinstance(name, type):
        if _TYPES.get(getattr(name, "__ros_name__", "")) is name:
            return name
        raise TypeError(f"{name!r} is not a generated message class")
    if not isinstance(name, str):
        raise TypeError(f"message type name must be a str, got {type(name).__name__}")
    cls = _TYPES.get(name) or _BY_DDS_NAME.get(name)
    if cls is None:
        parts = name.split("/")
        if len(parts) == 3 and parts[1] == "msg":
            cls = _TYPES.get(f"{parts[0]}/{parts[2]}")
    if cls is None:
        close = difflib.get_close_matches(name, list(_TYPES), n=3)
        hint = f"; did you mean {', '.join(close)}?" if close else ""
        raise KeyError(f"unknown message type {name!r}{hint}")
    return cls


def all_types() -> dict[str, type]:
    """Every message class, keyed by ``pkg/Type``, sorted by name."""
    return dict(sorted(_TYPES.items()))


def spec(name: str | type) -> MsgSpec:
    """The parsed ``.msg`` definition of a type."""
    return get(name).__ros_spec__


def to_dict(obj: Any) -> dict[str, Any]:
    """Plain JSON-able dict of a message (field names as in the .msg; bytes data as lists of ints)."""
    return _convert.to_dict(obj)


def from_dict(name_or_cls: str | type, d: dict[str, Any]) -> Any:
    """Message instance from a plain dict. Missing fields take their defaults; unknown fields, wrong types,
    out-of-range integers and wrong fixed-array lengths raise ValueError. float32 values are rounded to
    float32; ``None`` for a float means NaN (serde_json writes NaN as null)."""
    return _convert.from_dict(get(name_or_cls), d)


def encode(obj: Any) -> bytes:
    """Full serialized payload: encapsulation header ``00 01 00 00`` (CDR_LE) + XCDR1 body, no padding."""
    return _CODEC.encode(obj)


def decode(name_or_cls: str | type, data: bytes | bytearray | memoryview) -> Any:
    """Instance from a full payload (header + body). Raises ValueError naming the type and the problem
    on truncated data, bad lengths, invalid bools/UTF-8, trailing garbage or an unsupported encapsulation."""
    return _CODEC.decode(get(name_or_cls), data)


def dds_topic(ros_topic: str) -> str:
    """DDS topic name of a ROS topic: ``/ping`` -> ``rt/ping``."""
    name = ros_topic.lstrip("/")
    if not name:
        raise ValueError(f"invalid ROS topic name {ros_topic!r}")
    return "rt/" + name
