"""The graph's shared-memory channels, declared once in ``msgs/shm.yaml`` (Rust reads the same file
at build time: ``abot_msgs::shm``), and the ctypes layouts of their elements and headers (the same
``#[repr(C)]`` layouts as ``abot_runtime::shm``; iceoryx2 refuses a peer whose type name or size
differs).

API::

    from abot_msgs_py import shm
    shm.LIDAR_SCAN.service(domain=7) == "abot/domain7/lidar/scan"
    shm.LidarPoint, shm.ScanHeader      # the ctypes types, each with the type name iceoryx2 checks
"""

from __future__ import annotations

import ctypes
import math
import re
from dataclasses import dataclass
from pathlib import Path

import yaml

SHM_FILE = Path(__file__).resolve().parents[2] / "shm.yaml"
_FIELDS = ("key", "name", "element", "header", "rate_hz")
_KEY = re.compile(r"[a-z][a-z0-9_]*")


@dataclass(frozen=True)
class Channel:
    key: str
    name: str
    element: str
    header: str
    rate_hz: float | None

    def service(self, domain: int) -> str:
        """The iceoryx2 service name of this channel on a DDS domain."""
        return f"abot/domain{domain}/{self.name}"


class LidarPoint(ctypes.Structure):
    """One LiDAR return, m, in the frame of the scan's ``frame`` link."""

    _fields_ = [("x", ctypes.c_float), ("y", ctypes.c_float), ("z", ctypes.c_float)]

    @staticmethod
    def type_name() -> str:
        return "abot::LidarPoint"


class ScanHeader(ctypes.Structure):
    """A scan's header: capture time (the sensor's clock, ns), sequence number, and the URDF link
    whose frame the points are in (NUL-padded)."""

    _fields_ = [("stamp_ns", ctypes.c_int64), ("seq", ctypes.c_uint64), ("frame", ctypes.c_char * 32)]

    @staticmethod
    def type_name() -> str:
        return "abot::ScanHeader"


def load(path: str | Path = SHM_FILE) -> list[Channel]:
    """Reads and checks a channel file (the rules of ``msgs/rust/build.rs``)."""
    entries = yaml.safe_load(Path(path).read_text()) or []
    out: list[Channel] = []
    for e in entries:
        if not isinstance(e, dict) or set(e) != set(_FIELDS):
            raise ValueError(f"{path}: every entry has exactly {', '.join(_FIELDS)}, got {e!r}")
        rate = e["rate_hz"]
        if not _KEY.fullmatch(str(e["key"])) or str(e["name"]).startswith("/"):
            raise ValueError(f"{path}: {e['key']!r}: a lower-case key and a relative name")
        if rate is not None and not (isinstance(rate, (int, float)) and math.isfinite(rate) and rate > 0):
            raise ValueError(f"{path}: {e['key']}: rate_hz must be > 0 or null")
        out.append(Channel(e["key"], e["name"], e["element"], e["header"], rate))
    if len({c.key for c in out}) != len(out) or len({c.name for c in out}) != len(out):
        raise ValueError(f"{path}: keys and names are unique")
    return out


ALL = load()
LIDAR_SCAN = next(c for c in ALL if c.key == "lidar_scan")
_TYPES = {t.type_name(): t for t in (LidarPoint, ScanHeader)}
for _c in ALL:
    for _t in (_c.element, _c.header):
        if _t not in _TYPES:
            raise ValueError(f"{SHM_FILE}: {_c.key}: no ctypes layout for {_t!r} in abot_msgs_py.shm")
