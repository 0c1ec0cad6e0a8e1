"""The robot profile (``urdf/tutu.yaml``): facts about the robot that the URDF cannot hold, the one
source for both languages (Rust: ``abot_robot::profile``).

API::

    from abot_msgs_py.profile import RobotProfile
    p = RobotProfile.load()                       # urdf/tutu.yaml; RobotProfile.load(path) for another
    p.motor_order                                 # the driver's 12 joints: index i of LowState.motor_state
    p.foot_order                                  # the driver's 4 feet (URDF links): LowState.foot_force
    p.poses["nominal"]["thigh"]                   # named poses per joint kind (rad), the same on every leg
    p.pose("lying", p.motor_order)                # a pose over joint names, by their kind
    p.stand_kp, p.stand_kd, p.max_kp, p.max_kd, p.damping_kd
    p.motor_hz, p.decision_hz
    p.cameras["front"].project((x, y, z))        # pixel (u, v) of a point in the camera link's frame

A joint's kind is the suffix of its name: ``*_hip_joint``, ``*_thigh_joint``, ``*_calf_joint``.
Loading validates every field; an error is a ``ValueError`` naming the file and the field.
``command_envelope`` (the locomotion runner's, read by Rust) is accepted and not interpreted here.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

import yaml

PROFILE_FILE = Path(__file__).resolve().parents[3] / "urdf" / "tutu.yaml"
"""``urdf/tutu.yaml`` of this repository."""

KINDS = ("hip", "thigh", "calf")
"""Joint kinds, by the suffix ``_<kind>_joint`` of a joint's name."""

N_MOTORS = 12
N_FEET = 4
# Sections of the file; command_envelope is Rust's (the locomotion runner's) and passed over here.
_SECTIONS = (
    "motor_order",
    "foot_order",
    "poses",
    "gains",
    "rates",
    "command_envelope",
    "cameras",
    "lidar",
    "unitree_go",
)
_REQUIRED_POSES = ("nominal", "lying")


def joint_kind(joint: str) -> str | None:
    """``hip``, ``thigh`` or ``calf`` from the name's ``_<kind>_joint`` suffix; None for another joint."""
    return next((k for k in KINDS if joint.endswith(f"_{k}_joint")), None)


@dataclass(frozen=True)
class Camera:
    """A pinhole camera on a URDF link that looks along its x axis (y left, z up); pixels: u right
    from the left edge, v down from the top, principal point in the centre (as abot_robot's)."""

    link: str
    width: int
    height: int
    hfov_deg: float
    vfov_deg: float

    def intrinsics(self) -> tuple[float, float, float, float]:
        """(fx, fy, cx, cy) in pixels."""
        fx = self.width / 2.0 / math.tan(math.radians(self.hfov_deg) / 2.0)
        fy = self.height / 2.0 / math.tan(math.radians(self.vfov_deg) / 2.0)
        return fx, fy, self.width / 2.0, self.height / 2.0

    def project(self, p) -> tuple[float, float] | None:
        """The pixel of a point (x, y, z) in the camera link's frame; None behind it or off the image."""
        x, y, z = p
        if x <= 0.0:
            return None
        fx, fy, cx, cy = self.intrinsics()
        u, v = cx - fx * y / x, cy - fy * z / x
        return (u, v) if 0.0 <= u <= self.width and 0.0 <= v <= self.height else None


@dataclass(frozen=True)
class Lidar:
    """A spinning LiDAR on a URDF link: ``channels`` rings about the link's x axis, from
    ``fov_deg`` off the axis (the rim) to the axis, each swept through 360 degrees in
    ``horizontal_steps`` steps per scan, ``rate_hz`` scans a second (as abot_robot's)."""

    link: str
    channels: int
    horizontal_steps: int
    rate_hz: float
    fov_deg: float
    range_m: tuple[float, float]

    @property
    def points_per_scan(self) -> int:
        return self.channels * self.horizontal_steps


@dataclass(frozen=True)
class RobotProfile:
    motor_order: tuple[str, ...]
    """The driver's joint order: index i of LowState.motor_state and LowCmd.motor_cmd (URDF names)."""
    foot_order: tuple[str, ...]
    """The driver's foot order in LowState.foot_force and foot_names (URDF links)."""
    poses: Mapping[str, Mapping[str, float]]
    """Pose name -> joint kind -> angle (rad), the same on every leg (read-only)."""
    stand_kp: float
    stand_kd: float
    max_kp: float
    max_kd: float
    damping_kd: float
    motor_hz: float
    decision_hz: float
    cameras: Mapping[str, Camera] = field(default_factory=dict)
    """Camera name -> camera (read-only); empty without the section."""
    lidar: Lidar | None = None
    """The LiDAR; None without the section."""
    foot_force_n_per_count: float | None = None
    """Unitree's low-level interface: N per count of ``LowState.foot_force``; None without the
    ``unitree_go`` section."""
    path: Path = field(default=PROFILE_FILE, compare=False)
    """The file it was read from."""

    @classmethod
    def load(cls, path: str | Path = PROFILE_FILE) -> RobotProfile:
        """Reads and validates a profile file."""
        path = Path(path)
        try:
            doc = yaml.safe_load(path.read_text())
        except (OSError, yaml.YAMLError) as exc:
            raise ValueError(f"{path}: cannot read: {exc}") from exc
        try:
            return cls._parse(doc, path)
        except ValueError as exc:
            raise ValueError(f"{path}: {exc}") from None

    @classmethod
    def _parse(cls, doc: Any, path: Path) -> RobotProfile:
        if not isinstance(doc, dict):
            raise ValueError("the top level must be a mapping")
        unknown = [k for k in doc if k not in _SECTIONS]
        if unknown:
            raise ValueError(
                f"unknown section(s) {', '.join(map(repr, unknown))} (known: {', '.join(_SECTIONS)})"
            )
        motor_order = _names(doc, "motor_order", N_MOTORS)
        for name in motor_order:
            if joint_kind(name) is None:
                raise ValueError(
                    f"motor_order: {name!r} is of no joint kind (*_hip_joint, *_thigh_joint, *_calf_joint)"
                )
        foot_order = _names(doc, "foot_order", N_FEET)
        poses = _poses(_mapping(doc, "poses", "poses"))
        gains = _mapping(doc, "gains", "gains")
        _only(gains, ("stand", "max", "damping_kd"), "gains")
        stand = _mapping(gains, "stand", "gains.stand")
        peak = _mapping(gains, "max", "gains.max")
        for section, where in ((stand, "gains.stand"), (peak, "gains.max")):
            _only(section, ("kp", "kd"), where)
        stand_kp, stand_kd = (_number(stand, k, f"gains.stand.{k}") for k in ("kp", "kd"))
        max_kp, max_kd = (_number(peak, k, f"gains.max.{k}") for k in ("kp", "kd"))
        damping_kd = _number(gains, "damping_kd", "gains.damping_kd")
        # As abot_robot::profile: every gain in (0, gains.max].
        for where, v, limit in (
            ("gains.stand.kp", stand_kp, max_kp),
            ("gains.stand.kd", stand_kd, max_kd),
            ("gains.damping_kd", damping_kd, max_kd),
        ):
            if not 0.0 < v <= limit:
                raise ValueError(f"{where} must be in (0, gains.max], got {v}")
        rates = _mapping(doc, "rates", "rates")
        _only(rates, ("motor_hz", "decision_hz"), "rates")
        motor_hz, decision_hz = (
            _number(rates, k, f"rates.{k}", positive=True) for k in ("motor_hz", "decision_hz")
        )
        ratio = motor_hz / decision_hz
        if ratio < 1.0 or abs(ratio - round(ratio)) > 1e-9:
            raise ValueError(f"rates: motor_hz must be a multiple of decision_hz, got {ratio}x")
        if "command_envelope" in doc and not isinstance(doc["command_envelope"], dict):
            raise ValueError("command_envelope must be a mapping")
        cameras = _cameras(doc.get("cameras", {}))
        lidar = _lidar(doc["lidar"]) if "lidar" in doc else None
        foot_force_scale = None
        if "unitree_go" in doc:
            go = _mapping(doc, "unitree_go", "unitree_go")
            _only(go, ("foot_force_n_per_count",), "unitree_go")
            key = "foot_force_n_per_count"
            foot_force_scale = _number(go, key, f"unitree_go.{key}", positive=True)
        return cls(
            motor_order=motor_order,
            foot_order=foot_order,
            poses=poses,
            stand_kp=stand_kp,
            stand_kd=stand_kd,
            max_kp=max_kp,
            max_kd=max_kd,
            damping_kd=damping_kd,
            motor_hz=motor_hz,
            decision_hz=decision_hz,
            cameras=cameras,
            lidar=lidar,
            foot_force_n_per_count=foot_force_scale,
            path=path,
        )

    def pose(self, name: str, joint_names: Iterable[str]) -> list[float]:
        """The named pose over these joints, each by its kind (``*_hip_joint`` -> the pose's hip...).
        ``KeyError`` for an unknown pose, ``ValueError`` for a joint of no kind."""
        if name not in self.poses:
            raise KeyError(f"no pose {name!r} in {self.path} (poses: {', '.join(self.poses)})")
        by_kind = self.poses[name]
        out = []
        for joint in joint_names:
            kind = joint_kind(joint)
            if kind is None:
                raise ValueError(
                    f"pose {name!r}: joint {joint!r} is of no kind (*_hip_joint, *_thigh_joint, *_calf_joint)"
                )
            out.append(by_kind[kind])
        return out

    @property
    def motor_period_s(self) -> float:
        return 1.0 / self.motor_hz

    @property
    def decision_period_s(self) -> float:
        return 1.0 / self.decision_hz


def _mapping(d: dict, key: str, where: str) -> dict:
    if key not in d:
        raise ValueError(f"{where} is missing")
    if not isinstance(d[key], dict):
        raise ValueError(f"{where} must be a mapping, got {d[key]!r}")
    return d[key]


def _only(d: dict, keys: tuple[str, ...], where: str) -> None:
    unknown = [k for k in d if k not in keys]
    if unknown:
        raise ValueError(
            f"{where}: unknown key(s) {', '.join(map(repr, unknown))} (known: {', '.join(keys)})"
        )


def _number(d: dict, key: str, where: str, positive: bool = False) -> float:
    if key not in d:
        raise ValueError(f"{where} is missing")
    v = d[key]
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise ValueError(f"{where} must be a finite number, got {v!r}")
    if positive and not v > 0:
        raise ValueError(f"{where} must be > 0, got {v}")
    return float(v)


def _names(d: dict, key: str, n: int) -> tuple[str, ...]:
    v = d.get(key)
    if key not in d:
        raise ValueError(f"{key} is missing")
    if not (isinstance(v, list) and len(v) == n and all(isinstance(x, str) and x for x in v)):
        raise ValueError(f"{key} must be a list of {n} names, got {v!r}")
    dup = sorted({x for x in v if v.count(x) > 1})
    if dup:
        raise ValueError(f"{key}: {', '.join(dup)} listed more than once")
    return tuple(v)


def _poses(poses: dict) -> Mapping[str, Mapping[str, float]]:
    out: dict[str, Mapping[str, float]] = {}
    for name, by_kind in poses.items():
        where = f"poses.{name}"
        if not isinstance(by_kind, dict):
            raise ValueError(f"{where} must be a mapping {{hip, thigh, calf}}, got {by_kind!r}")
        _only(by_kind, KINDS, where)
        out[str(name)] = MappingProxyType({k: _number(by_kind, k, f"{where}.{k}") for k in KINDS})
    for name in _REQUIRED_POSES:
        if name not in out:
            raise ValueError(f"poses.{name} is missing")
    return MappingProxyType(out)


def _lidar(lidar: Any) -> Lidar:
    if not isinstance(lidar, dict):
        raise ValueError(f"lidar must be a mapping, got {lidar!r}")
    _only(lidar, ("link", "channels", "horizontal_steps", "rate_hz", "fov_deg", "range_m"), "lidar")
    if not (isinstance(lidar.get("link"), str) and lidar["link"]):
        raise ValueError(f"lidar.link must be a link name, got {lidar.get('link')!r}")
    counts = {k: lidar.get(k) for k in ("channels", "horizontal_steps")}
    for k, v in counts.items():
        if isinstance(v, bool) or not isinstance(v, int) or v <= 0:
            raise ValueError(f"lidar.{k} must be a positive whole number, got {v!r}")
    rate_hz = _number(lidar, "rate_hz", "lidar.rate_hz", positive=True)
    fov_deg = _number(lidar, "fov_deg", "lidar.fov_deg")
    if not 0.0 < fov_deg <= 180.0:
        raise ValueError(f"lidar.fov_deg must be in (0, 180], got {fov_deg}")
    span = lidar.get("range_m")
    ok = isinstance(span, list) and len(span) == 2
    ok = ok and all(
        isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in span
    )
    if not (ok and 0.0 <= span[0] < span[1]):
        raise ValueError(f"lidar.range_m must be [min, max] with 0 <= min < max, got {span!r}")
    return Lidar(
        link=lidar["link"],
        channels=counts["channels"],
        horizontal_steps=counts["horizontal_steps"],
        rate_hz=rate_hz,
        fov_deg=fov_deg,
        range_m=(float(span[0]), float(span[1])),
    )


def _cameras(cameras: Any) -> Mapping[str, Camera]:
    if not isinstance(cameras, dict):
        raise ValueError(f"cameras must be a mapping, got {cameras!r}")
    out = {}
    keys = ("link", "width", "height", "hfov_deg", "vfov_deg")
    for name, c in cameras.items():
        where = f"cameras.{name}"
        if not isinstance(c, dict):
            raise ValueError(f"{where} must be a mapping, got {c!r}")
        _only(c, keys, where)
        if not (isinstance(c.get("link"), str) and c["link"]):
            raise ValueError(f"{where}.link must be a link name, got {c.get('link')!r}")
        size = {k: c.get(k) for k in ("width", "height")}
        for k, v in size.items():
            if isinstance(v, bool) or not isinstance(v, int) or v <= 0:
                raise ValueError(f"{where}.{k} must be a positive whole number of pixels, got {v!r}")
        fov = {k: _number(c, k, f"{where}.{k}") for k in ("hfov_deg", "vfov_deg")}
        for k, v in fov.items():
            if not 0.0 < v < 180.0:
                raise ValueError(f"{where}.{k} must be in (0, 180), got {v}")
        out[name] = Camera(link=c["link"], width=size["width"], height=size["height"], **fov)
    return MappingProxyType(out)
