"""The node's parameter file (written by the launcher) and its validation.

File layout: ``{name, namespace, use_sim_time, dds: {networks}, params: {...}}``. Every key is
checked: an unknown or ill-typed one is a ``ParamError`` whose message names it, and the node
exits non-zero with that message rather than run with a setting it did not understand.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from .model import DEFAULT_URDF
from .sim import UNITREE_FOOT_NAMES, UNITREE_JOINT_ORDER

MODES = ("lockstep", "realtime")


class ParamError(ValueError):
    pass


@dataclass(frozen=True)
class NodeParams:
    name: str = "mujoco_sim"
    namespace: str = ""
    use_sim_time: bool = True
    networks: str = "loopback"
    mode: str = "lockstep"
    lockstep_timeout_s: float = 1.0
    max_ticks: int = 0  # 0: run until stopped
    duration_s: float = 0.0  # sim seconds; 0: run until stopped
    wait_for_peer_s: float = 10.0  # lockstep: wait this long for a LowCmd writer before tick 0
    watchdog_s: float = 0.1
    damping_kd: float = 1.0
    urdf: str = str(DEFAULT_URDF)
    robot_joint_order: list[str] = field(default_factory=lambda: list(UNITREE_JOINT_ORDER))
    foot_names: list[str] = field(default_factory=lambda: list(UNITREE_FOOT_NAMES))

    def tick_limit(self) -> int | None:
        """Ticks after which the node exits 0, or None (both limits off)."""
        limits = [n for n in (self.max_ticks, round(self.duration_s / 0.005)) if n > 0]
        return min(limits) if limits else None


# Expected type of each `params:` key; bool is excluded from numbers on purpose (YAML `yes`).
_PARAM_TYPES: dict[str, tuple[type, ...]] = {
    "mode": (str,),
    "lockstep_timeout_s": (int, float),
    "max_ticks": (int,),
    "duration_s": (int, float),
    "wait_for_peer_s": (int, float),
    "watchdog_s": (int, float),
    "damping_kd": (int, float),
    "urdf": (str,),
    "robot_joint_order": (list,),
    "foot_names": (list,),
}
_TOP_TYPES: dict[str, tuple[type, ...]] = {
    "name": (str,),
    "namespace": (str,),
    "use_sim_time": (bool,),
    "dds": (dict,),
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
    top = {k: doc[k] for k in ("name", "namespace", "use_sim_time") if k in doc}
    p = NodeParams(**top, networks=networks, **values)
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
        if key != "networks":
            raise ParamError(f"unknown parameter dds.{key!r} (known: networks)")
    networks = dds.get("networks", "loopback")
    if networks != "loopback":
        # Only the loopback profile exists for this node; anything else would leak discovery traffic.
        raise ParamError(f"parameter dds.networks must be 'loopback', got {networks!r}")
    return networks


def _check_values(p: NodeParams) -> None:
    if p.mode not in MODES:
        raise ParamError(f"parameter params.mode must be one of {MODES}, got {p.mode!r}")
    for key in ("lockstep_timeout_s", "watchdog_s"):
        if not getattr(p, key) > 0:
            raise ParamError(f"parameter params.{key} must be > 0, got {getattr(p, key)}")
    for key in ("max_ticks", "duration_s", "wait_for_peer_s", "damping_kd"):
        if getattr(p, key) < 0:
            raise ParamError(f"parameter params.{key} must be >= 0, got {getattr(p, key)}")
    _check_names(p.robot_joint_order, 12, "robot_joint_order")
    _check_names(p.foot_names, 4, "foot_names")


def _check_names(names: list, n: int, key: str) -> None:
    if len(names) != n or not all(isinstance(x, str) for x in names) or len(set(names)) != n:
        raise ParamError(f"parameter params.{key} must be a list of {n} distinct names, got {names!r}")
