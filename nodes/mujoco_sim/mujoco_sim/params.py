"""The node's parameter file (written by the launcher) and its validation.

File layout: ``{name, namespace, use_sim_time, dds: {networks}, params: {...}}``. Every key is
checked: an unknown or ill-typed one is a ``ParamError`` whose message names it, and the node
exits non-zero with that message rather than run with a setting it did not understand.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from .lidar import LidarConfig, LidarNoise
from .model import DEFAULT_URDF
from .person import Detector, Person
from .sim import PROFILE, TICK_S, UNITREE_FOOT_NAMES, UNITREE_JOINT_ORDER, Push
from .terrain import check_scene

MODES = ("lockstep", "realtime")
# The robot's low-level interface: its own /tutu/lowstate and /tutu/lowcmd, or a Unitree Go2's
# rt/lowstate and rt/lowcmd (unitree_go.py).
BACKENDS = ("tutu", "go2")


class ParamError(ValueError):
    pass


@dataclass(frozen=True)
class NodeParams:
    name: str = "mujoco_sim"
    namespace: str = ""
    use_sim_time: bool = True
    networks: str = "loopback"
    given: dict = field(default_factory=dict, compare=False, repr=False)
    """The launch config's ``params`` as written: what the node declares as its ROS parameters."""
    mode: str = "lockstep"
    backend: str = "tutu"
    lockstep_timeout_s: float = 1.0
    max_ticks: int = 0  # 0: run until stopped
    duration_s: float = 0.0  # sim seconds; 0: run until stopped
    wait_for_peer_s: float = 10.0  # lockstep: wait this long for a LowCmd writer before tick 0
    watchdog_s: float = 0.1
    # The damping mode's kd (SimConfig.damping_kd): the firmware watchdog's (realtime) and a refused
    # command's. Default: the robot profile's damping_kd.
    damping_kd: float = PROFILE.damping_kd
    urdf: str = str(DEFAULT_URDF)
    robot_joint_order: list[str] = field(default_factory=lambda: list(UNITREE_JOINT_ORDER))
    foot_names: list[str] = field(default_factory=lambda: list(UNITREE_FOOT_NAMES))
    # Scene (terrain.py) and disturbances.
    scene: str = "flat"
    scene_level: int = 0
    scene_seed: int = 0
    # Where the robot boots: [x m, y m, yaw rad] from the scene's start (the terrain evaluation's
    # seeded repeats each start elsewhere).
    boot_at: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    payload_kg: float = 0.0
    com_offset: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    friction: float | None = None  # None: the model's default ground friction (1.0)
    pushes: tuple[Push, ...] = ()
    # Fault injection: [start, end) sim seconds in which /tutu/lowstate is not published (the
    # robot's state link failing while its physics goes on). Empty: off.
    lowstate_dropout: list[float] = field(default_factory=list)
    # A person holding out a hand, seen by the robot's cameras (person.py); None: nobody there.
    person: Person | None = None
    # The robot's LiDAR (lidar.py): off unless `lidar.enabled`; its scans go out over shared memory.
    lidar: LidarConfig = field(default_factory=LidarConfig)
    # Grading for the terrain evaluation (grading.py): the JSON file it goes to; None: no grading.
    grading_out: str | None = None
    grading_from_s: float = 0.0  # sim time from which the rollout is graded (before: standing up)

    def tick_limit(self) -> int | None:
        """Ticks after which the node exits 0, or None (both limits off)."""
        # Any positive duration runs at least one tick.
        duration_ticks = max(1, round(self.duration_s / TICK_S)) if self.duration_s > 0 else 0
        limits = [n for n in (self.max_ticks, duration_ticks) if n > 0]
        return min(limits) if limits else None


# Expected type of each `params:` key; bool is excluded from numbers on purpose (YAML `yes`).
_PARAM_TYPES: dict[str, tuple[type, ...]] = {
    "mode": (str,),
    "backend": (str,),
    "lockstep_timeout_s": (int, float),
    "max_ticks": (int,),
    "duration_s": (int, float),
    "wait_for_peer_s": (int, float),
    "watchdog_s": (int, float),
    "damping_kd": (int, float),
    "urdf": (str,),
    "robot_joint_order": (list,),
    "foot_names": (list,),
    "scene": (str,),
    "scene_level": (int,),
    "scene_seed": (int,),
    "boot_at": (list,),
    "payload_kg": (int, float),
    "com_offset": (list,),
    "friction": (int, float),
    "pushes": (list,),
    "lowstate_dropout": (list,),
    "person": (dict,),
    "lidar": (dict,),
    "grading_out": (str,),
    "grading_from_s": (int, float),
}
MAX_PAYLOAD_KG = 20.0  # more than the robot's own ~15 kg is not a payload test any more
MAX_COM_OFFSET_M = 0.2  # inside the trunk
MAX_FRICTION = 5.0
MAX_PUSH_N = 2000.0
MAX_BOOT_OFFSET_M = 0.5  # on the scene's start area, short of its features
_TOP_TYPES: dict[str, tuple[type, ...]] = {
    "name": (str,),
    "namespace": (str,),
    "use_sim_time": (bool,),
    "dds": (dict,),
    "frames": (dict,),  # the graph's frame names: the sim's ground truth is in its own (world, base)
    "params": (dict,),
}


def load(path: str | Path) -> NodeParams:
    try:
        doc = yaml.safe_load(Path(path).read_text()) or {}
    except (OSError, yaml.YAMLError) as exc:
        raise ParamError(f"cannot read params file {path}: {exc}") from exc
    return parse(doc)


def parse(doc: Any) -> NodeParams:
    if not isinstance(doc, dict):
        raise ParamError("params file: top level must be a mapping")
    _check_types(doc, _TOP_TYPES, "")
    networks = _parse_dds(doc.get("dds", {}))
    params = doc.get("params", {}) or {}
    _check_types(params, _PARAM_TYPES, "params.")
    values = {k: (float(v) if float in _PARAM_TYPES[k] else v) for k, v in params.items()}
    if "com_offset" in values:
        values["com_offset"] = _vector(values["com_offset"], "params.com_offset", MAX_COM_OFFSET_M)
    if "boot_at" in values:
        values["boot_at"] = _boot_at(values["boot_at"])
    if "pushes" in values:
        values["pushes"] = tuple(_push(x, i) for i, x in enumerate(values["pushes"]))
    if "person" in values:
        values["person"] = _person(values["person"])
    if "lidar" in values:
        values["lidar"] = _lidar(values["lidar"])
    top = {k: doc[k] for k in ("name", "namespace", "use_sim_time") if k in doc}
    p = NodeParams(**top, networks=networks, given=dict(params), **values)
    _check_values(p)
    return p


def _check_types(d: dict, types: dict[str, tuple[type, ...]], prefix: str) -> None:
    for key, value in d.items():
        if key not in types:
            raise ParamError(f"unknown parameter {prefix}{key!r} (known: {', '.join(types)})")
        ok = isinstance(value, types[key]) and not (isinstance(value, bool) and bool not in types[key])
        if not ok:
            want = " or ".join(t.__name__ for t in types[key])
            raise ParamError(f"parameter {prefix}{key} must be {want}, got {type(value).__name__} {value!r}")


def _parse_dds(dds: dict) -> str:
    for key in dds:
        if key not in ("networks", "security"):
            raise ParamError(f"unknown parameter dds.{key!r} (known: networks, security)")
    # A secured graph's keystore (`dds.security`) is not the sim's business: the sim stands in for
    # the robot, whose interface (launch_configs/security_policy.yaml's open_topics) holds no DDS
    # identity; it speaks only those topics.
    networks = dds.get("networks", "loopback")
    if networks != "loopback":
        # Only the loopback profile exists for this node; anything else would leak discovery traffic.
        raise ParamError(f"parameter dds.networks must be 'loopback', got {networks!r}")
    return networks


def _check_values(p: NodeParams) -> None:
    if p.backend not in BACKENDS:
        raise ParamError(f"parameter params.backend must be one of {BACKENDS}, got {p.backend!r}")
    if p.backend == "go2" and PROFILE.foot_force_n_per_count is None:
        raise ParamError("parameter params.backend go2 needs the robot profile's unitree_go section")
    if p.mode not in MODES:
        raise ParamError(f"parameter params.mode must be one of {MODES}, got {p.mode!r}")
    for key in ("lockstep_timeout_s", "watchdog_s"):
        if not getattr(p, key) > 0:
            raise ParamError(f"parameter params.{key} must be > 0, got {getattr(p, key)}")
    for key in ("max_ticks", "duration_s", "wait_for_peer_s", "damping_kd", "grading_from_s"):
        if getattr(p, key) < 0:
            raise ParamError(f"parameter params.{key} must be >= 0, got {getattr(p, key)}")
    for key in (
        "lockstep_timeout_s",
        "duration_s",
        "wait_for_peer_s",
        "watchdog_s",
        "damping_kd",
        "payload_kg",
        "grading_from_s",
    ):
        if not math.isfinite(getattr(p, key)):
            raise ParamError(f"parameter params.{key} must be finite, got {getattr(p, key)}")
    try:
        check_scene(p.scene, p.scene_level)
    except ValueError as exc:
        raise ParamError(str(exc)) from exc
    if not 0.0 <= p.payload_kg <= MAX_PAYLOAD_KG:
        raise ParamError(f"parameter params.payload_kg must be in [0, {MAX_PAYLOAD_KG}], got {p.payload_kg}")
    if p.friction is not None and not (math.isfinite(p.friction) and 0.0 < p.friction <= MAX_FRICTION):
        raise ParamError(f"parameter params.friction must be in (0, {MAX_FRICTION}], got {p.friction}")
    _check_names(p.robot_joint_order, 12, "robot_joint_order")
    _check_names(p.foot_names, 4, "foot_names")
    if p.lowstate_dropout and p.mode == "lockstep":
        # Lockstep waits for the answer to every LowState: a dropped one would stall every tick.
        raise ParamError("parameter params.lowstate_dropout needs mode: realtime")
    if p.lowstate_dropout:
        window = [_number(x, "params.lowstate_dropout") for x in p.lowstate_dropout]
        if len(window) != 2 or not 0.0 <= window[0] < window[1]:
            rule = "[start, end] with 0 <= start < end"
            raise ParamError(f"parameter params.lowstate_dropout must be {rule}, got {p.lowstate_dropout}")


def _check_names(names: list, n: int, key: str) -> None:
    if len(names) != n or not all(isinstance(x, str) for x in names) or len(set(names)) != n:
        raise ParamError(f"parameter params.{key} must be a list of {n} distinct names, got {names!r}")


def _number(x: Any, name: str) -> float:
    if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
        raise ParamError(f"parameter {name} must be a finite number, got {x!r}")
    return float(x)


def _vector(v: Any, name: str, bound: float) -> list[float]:
    if not isinstance(v, list) or len(v) != 3:
        raise ParamError(f"parameter {name} must be a list [x, y, z], got {v!r}")
    out = [_number(x, name) for x in v]
    if max(abs(x) for x in out) > bound:
        raise ParamError(f"parameter {name} must be within +-{bound} per axis, got {v!r}")
    return out


def _boot_at(v: Any) -> list[float]:
    """``boot_at``: ``[x, y, yaw]``, m and rad, within MAX_BOOT_OFFSET_M and a half turn."""
    name = "params.boot_at"
    if not isinstance(v, list) or len(v) != 3:
        raise ParamError(f"parameter {name} must be a list [x m, y m, yaw rad], got {v!r}")
    x, y, yaw = (_number(k, name) for k in v)
    if max(abs(x), abs(y)) > MAX_BOOT_OFFSET_M or abs(yaw) > math.pi:
        raise ParamError(f"parameter {name} must be within +-{MAX_BOOT_OFFSET_M} m and +-pi rad, got {v!r}")
    return [x, y, yaw]


def _push(x: Any, i: int) -> Push:
    """One entry of ``pushes``: ``{t: s, force: [fx, fy, fz] N, duration: s}``."""
    name = f"params.pushes[{i}]"
    if not isinstance(x, dict) or set(x) != {"t", "force", "duration"}:
        raise ParamError(f"parameter {name} must be a mapping with keys t, force, duration, got {x!r}")
    t, dur = _number(x["t"], f"{name}.t"), _number(x["duration"], f"{name}.duration")
    if t < 0:
        raise ParamError(f"parameter {name}.t must be >= 0, got {t}")
    if not 0 < dur <= 10.0:
        raise ParamError(f"parameter {name}.duration must be in (0, 10] s, got {dur}")
    return Push(t_s=t, force=tuple(_vector(x["force"], f"{name}.force", MAX_PUSH_N)), duration_s=dur)


_PERSON_KEYS = {
    "hand": "[x, y, z] m, world",
    "appear_s": "s",
    "withdraw_s": "s or null",
    "drift": "[vx, vy, vz] m/s",
    "shake_amplitude_m": "m",
    "shake_hz": "Hz",
    "grab_radius_m": "m",
    "shake_for_s": "s from the grab, or null",
    "withdraw_after_shake_s": "s, or null",
    "reoffer_after_s": "s after the withdrawal, or null",
    "pull_n": "N",
    "pull_after_s": "s after the grab",
    "pull_s": "s",
    "pull_m": "m",
    "occluded": "[[start, end], ...] s",
    "hide_near_m": "m, or null",
    "withdraw_near_m": "m, or null",
    "hand_length_m": "m",
    "stiffness": "N/m",
    "max_force_n": "N",
    "detector": "mapping",
}
_DETECTOR_KEYS = ("rate_hz", "pixel_sigma", "miss_rate", "false_rate", "delay_s", "score", "seed")


def _person(x: dict) -> Person:
    """``params.person``: where the hand is and how the detector sees it; every key checked."""
    for key in x:
        if key not in _PERSON_KEYS:
            raise ParamError(f"unknown parameter params.person.{key} (known: {', '.join(_PERSON_KEYS)})")
    where = "params.person"
    kw: dict[str, Any] = {}
    if "hand" in x:
        kw["hand"] = tuple(_vector(x["hand"], f"{where}.hand", 20.0))
    if "drift" in x:
        kw["drift"] = tuple(_vector(x["drift"], f"{where}.drift", 2.0))
    kw.update(
        _in_ranges(
            x,
            where,
            ("appear_s", 0.0, math.inf),
            ("shake_amplitude_m", 0.0, 0.2),
            ("shake_hz", 0.0, 10.0),
            ("hand_length_m", 0.04, 0.2),
            ("stiffness", 1.0, 1e5),
            ("max_force_n", 0.1, 500.0),
            ("grab_radius_m", 0.0, 0.5),
            ("pull_n", 0.0, 500.0),
            ("pull_after_s", 0.0, 60.0),
            ("pull_s", 0.0, 10.0),
            ("pull_m", 0.0, 1.0),
        )
    )
    for key in ("shake_for_s", "withdraw_after_shake_s", "reoffer_after_s", "hide_near_m", "withdraw_near_m"):
        if x.get(key) is not None:
            kw[key] = _number(x[key], f"{where}.{key}")
            if kw[key] < 0:
                raise ParamError(f"parameter {where}.{key} must be >= 0, got {kw[key]}")
    if x.get("withdraw_s") is not None:
        kw["withdraw_s"] = _number(x["withdraw_s"], f"{where}.withdraw_s")
        if kw["withdraw_s"] <= kw.get("appear_s", 0.0):
            raise ParamError(f"parameter {where}.withdraw_s must be after appear_s")
    if "occluded" in x:
        windows = x["occluded"]
        if not isinstance(windows, list):
            raise ParamError(f"parameter {where}.occluded must be a list of [start, end], got {windows!r}")
        out = []
        for i, w in enumerate(windows):
            if not (isinstance(w, list) and len(w) == 2):
                raise ParamError(f"parameter {where}.occluded[{i}] must be [start, end], got {w!r}")
            a, b = (_number(v, f"{where}.occluded[{i}]") for v in w)
            if not 0.0 <= a < b:
                raise ParamError(f"parameter {where}.occluded[{i}] must have 0 <= start < end, got {w!r}")
            out.append((a, b))
        kw["occluded"] = tuple(out)
    if "detector" in x:
        kw["detector"] = _detector(x["detector"])
    return Person(**kw)


def _detector(x: Any) -> Detector:
    where = "params.person.detector"
    if not isinstance(x, dict):
        raise ParamError(f"parameter {where} must be a mapping, got {x!r}")
    for key in x:
        if key not in _DETECTOR_KEYS:
            raise ParamError(f"unknown parameter {where}.{key} (known: {', '.join(_DETECTOR_KEYS)})")
    kw: dict[str, Any] = {}
    kw.update(
        _in_ranges(
            x,
            where,
            ("rate_hz", 1.0, 200.0),
            ("pixel_sigma", 0.0, 50.0),
            ("miss_rate", 0.0, 1.0),
            ("false_rate", 0.0, 1.0),
            ("delay_s", 0.0, 1.0),
            ("score", 0.0, 1.0),
        )
    )
    if "rate_hz" in kw:
        ticks = (1.0 / kw["rate_hz"]) / TICK_S
        if abs(ticks - round(ticks)) > 1e-9:
            raise ParamError(f"parameter {where}.rate_hz must divide the motor rate ({1.0 / TICK_S:.0f} Hz)")
    if "seed" in x:
        if isinstance(x["seed"], bool) or not isinstance(x["seed"], int):
            raise ParamError(f"parameter {where}.seed must be an integer, got {x['seed']!r}")
        kw["seed"] = x["seed"]
    return Detector(**kw)


def _in_ranges(x: dict, where: str, *ranges: tuple[str, float, float]) -> dict[str, float]:
    """The keys of `x` that `ranges` name, each a number in its [low, high]."""
    out = {}
    for key, low, high in ranges:
        if key in x:
            v = _number(x[key], f"{where}.{key}")
            if not low <= v <= high:
                raise ParamError(f"parameter {where}.{key} must be in [{low}, {high}], got {v}")
            out[key] = v
    return out


_LIDAR_KEYS = ("enabled", "rate_hz", "seed", "noise", "stop", "nan_at_s", "empty_at_s", "oversized_at_s")
_LIDAR_NOISE_RANGES = (
    ("range_sigma_m", 0.0, 0.5),
    ("dropout", 0.0, 1.0),
    ("hole_deg", 0.0, 90.0),
    ("pose_sigma_m", 0.0, 0.5),
    ("pose_sigma_rad", 0.0, 0.5),
    ("delay_s", 0.0, 1.0),
)


def _lidar(x: dict) -> LidarConfig:
    """``params.lidar``: on or off, the scan rate, the randomisation and the fault injections."""
    where = "params.lidar"
    for key in x:
        if key not in _LIDAR_KEYS:
            raise ParamError(f"unknown parameter {where}.{key} (known: {', '.join(_LIDAR_KEYS)})")
    kw: dict[str, Any] = {}
    if "enabled" in x:
        if not isinstance(x["enabled"], bool):
            raise ParamError(f"parameter {where}.enabled must be true or false, got {x['enabled']!r}")
        kw["enabled"] = x["enabled"]
    if x.get("rate_hz") is not None:
        rate = _number(x["rate_hz"], f"{where}.rate_hz")
        ticks = (1.0 / rate) / TICK_S if rate > 0 else 0.0
        if not (0.0 < rate <= 50.0 and abs(ticks - round(ticks)) < 1e-9):
            raise ParamError(
                f"parameter {where}.rate_hz must be in (0, 50] and divide the motor rate, got {rate}"
            )
        kw["rate_hz"] = rate
    if "seed" in x:
        if isinstance(x["seed"], bool) or not isinstance(x["seed"], int):
            raise ParamError(f"parameter {where}.seed must be an integer, got {x['seed']!r}")
        kw["seed"] = x["seed"]
    if "noise" in x:
        kw["noise"] = _lidar_noise(x["noise"])
    if x.get("stop") is not None:
        w = [_number(v, f"{where}.stop") for v in x["stop"]] if isinstance(x["stop"], list) else []
        if len(w) != 2 or not 0.0 <= w[0] < w[1]:
            raise ParamError(
                f"parameter {where}.stop must be [start, end] s with 0 <= start < end, got {x['stop']!r}"
            )
        kw["stop"] = (w[0], w[1])
    for key in ("nan_at_s", "empty_at_s", "oversized_at_s"):
        if x.get(key) is not None:
            kw[key] = _number(x[key], f"{where}.{key}")
            if kw[key] < 0:
                raise ParamError(f"parameter {where}.{key} must be >= 0, got {kw[key]}")
    return LidarConfig(**kw)


def _lidar_noise(x: Any) -> LidarNoise:
    where = "params.lidar.noise"
    known = [k for k, _, _ in _LIDAR_NOISE_RANGES] + ["holes", "extrinsic_m", "extrinsic_rad"]
    if not isinstance(x, dict):
        raise ParamError(f"parameter {where} must be a mapping, got {x!r}")
    for key in x:
        if key not in known:
            raise ParamError(f"unknown parameter {where}.{key} (known: {', '.join(known)})")
    kw: dict[str, Any] = _in_ranges(x, where, *_LIDAR_NOISE_RANGES)
    if "holes" in x:
        if isinstance(x["holes"], bool) or not isinstance(x["holes"], int) or not 0 <= x["holes"] <= 100:
            raise ParamError(f"parameter {where}.holes must be an integer in [0, 100], got {x['holes']!r}")
        kw["holes"] = x["holes"]
    if "extrinsic_m" in x:
        kw["extrinsic_m"] = tuple(_vector(x["extrinsic_m"], f"{where}.extrinsic_m", 0.2))
    if "extrinsic_rad" in x:
        kw["extrinsic_rad"] = tuple(_vector(x["extrinsic_rad"], f"{where}.extrinsic_rad", 0.5))
    return LidarNoise(**kw)
