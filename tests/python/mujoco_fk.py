#!/usr/bin/env python3
"""World poses of every URDF link, computed by MuJoCo, for checking Rust forward kinematics.

Reads one JSON document on stdin:

    {"urdf": "<path>", "configs": [{"<joint name>": angle_rad, ...}, ...]}

and prints one JSON document on stdout:

    {"bodies": [{"<link name>": {"pos": [x, y, z], "quat_wxyz": [w, x, y, z]}, ...}, ...]}

with one dict per config, in input order, holding every link of the URDF. The URDF root
(``base``) is fixed at the world origin with identity orientation: no free joint is added, so
MuJoCo welds the root to the world. Joints are set by name; joints a config leaves out are 0.
Quaternions are MuJoCo's ``xquat`` as computed (unit, scalar first); q and -q are the same
rotation, so compare them up to sign.

Errors (bad input, unknown joint, a URDF link MuJoCo did not keep as a body) go to stderr
and the exit status is 1.
"""

from __future__ import annotations

import json
import math
import sys
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

HINGE = mujoco.mjtJoint.mjJNT_HINGE
SLIDE = mujoco.mjtJoint.mjJNT_SLIDE


class FkError(Exception):
    """A problem with the input or the model; the message says what."""


def urdf_link_names(urdf_path: str | Path) -> list[str]:
    """Link names in file order, read straight from the URDF XML."""
    try:
        root = ET.parse(urdf_path).getroot()
    except (OSError, ET.ParseError) as exc:
        raise FkError(f"cannot read URDF {urdf_path}: {exc}") from exc
    names = [link.get("name") for link in root.findall("link")]
    if not names or any(not n for n in names):
        raise FkError(f"URDF {urdf_path} has no links or a link without a name")
    return [str(n) for n in names]


def load_model(urdf_path: str | Path) -> mujoco.MjModel:
    """Compile the URDF with MuJoCo, as is (root welded to the world)."""
    try:
        spec = mujoco.MjSpec.from_file(str(urdf_path))
        return spec.compile()
    except Exception as exc:  # MuJoCo raises ValueError or its own error types
        raise FkError(f"MuJoCo cannot compile {urdf_path}: {exc}") from exc


def check_links_are_bodies(model: mujoco.MjModel, links: list[str]) -> None:
    """Every URDF link must be a MuJoCo body (fused fixed-joint links would vanish)."""
    missing = [name for name in links if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name) < 0]
    if missing:
        raise FkError(
            "URDF links missing from the compiled MuJoCo model (is fusestatic off?): " + ", ".join(missing)
        )


def joint_qpos_addresses(model: mujoco.MjModel) -> dict[str, int]:
    """qpos address of every 1-DoF (hinge or slide) joint, by name."""
    addresses: dict[str, int] = {}
    for j in range(model.njnt):
        # int(): MuJoCo's enum objects do not match numpy ints under `in`.
        if int(model.jnt_type[j]) in (int(HINGE), int(SLIDE)):
            addresses[model.joint(j).name] = int(model.jnt_qposadr[j])
    return addresses


def body_poses(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    addresses: dict[str, int],
    links: list[str],
    config: dict[str, float],
) -> dict[str, dict[str, list[float]]]:
    """World pose of each link for one joint configuration."""
    data.qpos[:] = 0.0
    for name, angle in config.items():
        if name not in addresses:
            raise FkError(f"unknown joint name {name!r} (known: {', '.join(sorted(addresses))})")
        data.qpos[addresses[name]] = angle
    mujoco.mj_kinematics(model, data)
    poses: dict[str, dict[str, list[float]]] = {}
    for link in links:
        body = data.body(link)
        poses[link] = {
            "pos": [float(v) for v in body.xpos],
            "quat_wxyz": [float(v) for v in body.xquat],
        }
    return poses


def parse_request(text: str) -> tuple[str, list[dict[str, float]]]:
    """Validate the stdin document; return the URDF path and the configs."""
    try:
        request = json.loads(text)
    except json.JSONDecodeError as exc:
        raise FkError(f"stdin is not valid JSON: {exc}") from exc
    if not isinstance(request, dict):
        raise FkError("stdin must be a JSON object with keys 'urdf' and 'configs'")
    urdf = request.get("urdf")
    configs = request.get("configs")
    if not isinstance(urdf, str) or not urdf:
        raise FkError("'urdf' must be a non-empty string path")
    if not isinstance(configs, list):
        raise FkError("'configs' must be a list of {joint name: angle} objects")
    checked: list[dict[str, float]] = []
    for i, config in enumerate(configs):
        if not isinstance(config, dict):
            raise FkError(f"configs[{i}] must be an object of joint name -> angle")
        angles: dict[str, float] = {}
        for name, value in config.items():
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise FkError(f"configs[{i}][{name!r}] must be a number, got {value!r}")
            if not math.isfinite(value):
                raise FkError(f"configs[{i}][{name!r}] is not finite")
            angles[name] = float(value)
        checked.append(angles)
    return urdf, checked


def compute(urdf: str | Path, configs: list[dict[str, float]]) -> dict[str, Any]:
    """The whole job: the output document for a URDF and a list of configs."""
    links = urdf_link_names(urdf)
    model = load_model(urdf)
    check_links_are_bodies(model, links)
    addresses = joint_qpos_addresses(model)
    data = mujoco.MjData(model)
    bodies = []
    for i, config in enumerate(configs):
        try:
            bodies.append(body_poses(model, data, addresses, links, config))
        except FkError as exc:
            raise FkError(f"configs[{i}]: {exc}") from exc
    for poses in bodies:
        for link, pose in poses.items():
            if not np.all(np.isfinite(pose["pos"] + pose["quat_wxyz"])):
                raise FkError(f"non-finite pose for link {link!r}")
    return {"bodies": bodies}


def main() -> int:
    try:
        urdf, configs = parse_request(sys.stdin.read())
        result = compute(urdf, configs)
    except FkError as exc:
        print(f"mujoco_fk: error: {exc}", file=sys.stderr)
        return 1
    json.dump(result, sys.stdout)
    sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
