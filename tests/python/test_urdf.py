"""Checks of urdf/tutu.urdf as MuJoCo compiles it, and of the mujoco_fk.py tool."""

from __future__ import annotations

import json
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import mujoco
import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "msgs" / "python"))

from abot_msgs_py.profile import RobotProfile

URDF = REPO / "urdf" / "tutu.urdf"
FK_TOOL = Path(__file__).resolve().parent / "mujoco_fk.py"

LEGS = ("FL", "FR", "RL", "RR")
PARTS = ("hip", "thigh", "calf")
JOINTS = [f"{leg}_{part}_joint" for leg in LEGS for part in PARTS]
# (lower, upper, effort, velocity, axis) per joint kind, as urdf/README.md states them.
SPEC = {
    "hip": (-1.0472, 1.0472, 23.7, 30.1, (1.0, 0.0, 0.0)),
    "thigh": (-1.5708, 3.4907, 23.7, 30.1, (0.0, 1.0, 0.0)),
    "calf": (-2.7227, -0.8378, 45.4, 15.7, (0.0, 1.0, 0.0)),
}
SENSORS = ("imu", "lidar", "camera_front", "camera_left", "camera_right")
LINKS = ["base", *(f"{leg}_{p}" for leg in LEGS for p in (*PARTS, "foot")), *SENSORS]
NOMINAL = RobotProfile.load().poses["nominal"]  # the robot profile's standing pose, per joint kind
HIP_X, HIP_Y, THIGH_Y, LEG_LEN = 0.1934, 0.0465, 0.0955, 0.213


def nominal_config() -> dict[str, float]:
    return {f"{leg}_{part}_joint": NOMINAL[part] for leg in LEGS for part in PARTS}


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    return mujoco.MjSpec.from_file(str(URDF)).compile()


@pytest.fixture(scope="module")
def urdf_root() -> ET.Element:
    return ET.parse(URDF).getroot()


def direct_fk(model: mujoco.MjModel, config: dict[str, float]) -> dict[str, tuple]:
    """In-process reference: set joints by name, run kinematics, read every link body."""
    data = mujoco.MjData(model)
    for name, angle in config.items():
        data.qpos[model.joint(name).qposadr[0]] = angle
    mujoco.mj_kinematics(model, data)
    return {link: (data.body(link).xpos.copy(), data.body(link).xquat.copy()) for link in LINKS}


def run_tool(request: dict) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(FK_TOOL)],
        input=json.dumps(request),
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )


def quat_close(a, b, tol: float) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    return min(np.abs(a - b).max(), np.abs(a + b).max()) < tol


def test_urdf_links_all_become_bodies(model, urdf_root):
    urdf_links = [link.get("name") for link in urdf_root.findall("link")]
    assert sorted(urdf_links) == sorted(LINKS)
    bodies = [model.body(i).name for i in range(1, model.nbody)]  # 0 is the world
    assert sorted(bodies) == sorted(LINKS)
    assert model.body("base").parentid[0] == 0
    # The root is welded to the world: no free joint, only the 12 hinges.
    assert model.nq == 12 and model.nv == 12


def test_total_mass(model):
    total = float(model.body_mass.sum())
    assert 14.0 <= total <= 16.0, total
    assert 6.5 <= float(model.body("base").mass[0]) <= 7.5
    for link in LINKS:
        assert model.body(link).mass[0] > 0.0, link
    for link in (*SENSORS, *(f"{leg}_foot" for leg in LEGS)):
        assert 1e-3 <= model.body(link).mass[0] <= 0.05, link


def test_joint_names_order_and_limits(model, urdf_root):
    urdf_moving = [j.get("name") for j in urdf_root.findall("joint") if j.get("type") != "fixed"]
    assert urdf_moving == JOINTS
    assert [model.joint(j).name for j in range(model.njnt)] == JOINTS
    by_name = {j.get("name"): j for j in urdf_root.findall("joint")}
    for name in JOINTS:
        lower, upper, effort, velocity, axis = SPEC[name.split("_")[1]]
        jnt = model.joint(name)
        assert int(jnt.type[0]) == int(mujoco.mjtJoint.mjJNT_HINGE), name
        np.testing.assert_allclose(jnt.range, [lower, upper], atol=1e-9, err_msg=name)
        np.testing.assert_allclose(jnt.axis, axis, atol=1e-12, err_msg=name)
        limit = by_name[name].find("limit")
        assert by_name[name].get("type") == "revolute", name
        assert float(limit.get("effort")) == pytest.approx(effort), name
        assert float(limit.get("velocity")) == pytest.approx(velocity), name
        # MuJoCo turns the URDF effort into a joint actuator force limit.
        frc = model.jnt_actfrcrange[jnt.id]
        np.testing.assert_allclose(frc, [-effort, effort], err_msg=name)
    for leg in LEGS:
        foot_joint = by_name[f"{leg}_foot_joint"]
        assert foot_joint.get("type") == "fixed"
        assert foot_joint.find("parent").get("link") == f"{leg}_calf"
        xyz = [float(v) for v in foot_joint.find("origin").get("xyz").split()]
        assert xyz == pytest.approx([0.0, 0.0, -LEG_LEN])


def test_nominal_pose_feet_level_symmetric_and_below_base(model):
    fk = direct_fk(model, nominal_config())
    feet = {leg: fk[f"{leg}_foot"][0] for leg in LEGS}
    heights = [feet[leg][2] for leg in LEGS]
    assert max(heights) - min(heights) < 1e-6
    base_z = fk["base"][0][2]
    assert 0.28 < base_z - heights[0] < 0.34
    for front, rear in (("FL", "RL"), ("FR", "RR")):
        assert feet[front][0] > 0.1 and feet[rear][0] < -0.1
    for left, right in (("FL", "FR"), ("RL", "RR")):
        assert feet[left][1] > 0.1
        np.testing.assert_allclose(feet[left] * [1, -1, 1], feet[right], atol=1e-9)
    # Independent closed form: hip at 0 keeps the leg in a sagittal plane.
    t, c = NOMINAL["thigh"], NOMINAL["calf"]
    dx = -LEG_LEN * (np.sin(t) + np.sin(t + c))
    dz = -LEG_LEN * (np.cos(t) + np.cos(t + c))
    np.testing.assert_allclose(feet["FL"], [HIP_X + dx, HIP_Y + THIGH_Y, dz], atol=1e-9)


def test_hip_abduction_moves_foot_outward(model):
    config = nominal_config()
    config["FL_hip_joint"] = 0.3
    config["FR_hip_joint"] = -0.3
    fk0, fk = direct_fk(model, nominal_config()), direct_fk(model, config)
    # Positive roll about +x lifts the left foot outward (+y); mirrored for the right leg.
    assert fk["FL_foot"][0][1] > fk0["FL_foot"][0][1]
    assert fk["FR_foot"][0][1] < fk0["FR_foot"][0][1]
    np.testing.assert_allclose(fk["FL_foot"][0] * [1, -1, 1], fk["FR_foot"][0], atol=1e-9)
    # The distance from the hip axis is preserved by a rotation about that axis.
    hip = np.array([HIP_X, HIP_Y, 0.0])
    r0 = np.linalg.norm((fk0["FL_foot"][0] - hip)[1:])
    r1 = np.linalg.norm((fk["FL_foot"][0] - hip)[1:])
    assert r1 == pytest.approx(r0, abs=1e-9)


def test_sensor_frames_point_where_stated(model):
    fk = direct_fk(model, {})

    def x_axis(link):
        mat = np.zeros(9)
        mujoco.mju_quat2Mat(mat, fk[link][1])
        return mat.reshape(3, 3)[:, 0]

    assert x_axis("camera_front") @ [1, 0, 0] > 0.95
    assert x_axis("camera_left") @ [0, 1, 0] > 0.95
    assert x_axis("camera_right") @ [0, -1, 0] > 0.95
    lidar_x = x_axis("lidar")
    assert lidar_x[0] > 0.95 and lidar_x[2] < -0.1  # pitched down a little
    assert fk["lidar"][0][2] > 0.057  # above the trunk's top face
    assert np.linalg.norm(fk["imu"][0]) < 0.05


def test_tool_matches_in_process_fk(model):
    rng = np.random.default_rng(7)
    configs = [{}, nominal_config()]
    for _ in range(5):
        config = {}
        for name in JOINTS:
            lower, upper = SPEC[name.split("_")[1]][:2]
            config[name] = float(rng.uniform(lower, upper))
        configs.append(config)
    configs.append({"RR_calf_joint": -1.2})  # a partial config: the rest stay at 0
    proc = run_tool({"urdf": str(URDF), "configs": configs})
    assert proc.returncode == 0, proc.stderr
    bodies = json.loads(proc.stdout)["bodies"]
    assert len(bodies) == len(configs)
    for config, got in zip(configs, bodies, strict=True):
        assert sorted(got) == sorted(LINKS)
        want = direct_fk(model, config)
        for link in LINKS:
            np.testing.assert_allclose(got[link]["pos"], want[link][0], atol=1e-12)
            assert quat_close(got[link]["quat_wxyz"], want[link][1], 1e-12), link
            assert np.linalg.norm(got[link]["quat_wxyz"]) == pytest.approx(1.0, abs=1e-9)
    # Base welded at the origin with identity orientation.
    assert bodies[0]["base"] == {
        "pos": [0.0, 0.0, 0.0],
        "quat_wxyz": [1.0, 0.0, 0.0, 0.0],
    }


def test_tool_rejects_unknown_joint():
    proc = run_tool({"urdf": str(URDF), "configs": [{"FL_knee_joint": 0.1}]})
    assert proc.returncode == 1
    assert "FL_knee_joint" in proc.stderr and proc.stdout == ""


@pytest.mark.parametrize(
    "request_text",
    [
        "not json",
        json.dumps({"configs": []}),
        json.dumps({"urdf": str(URDF), "configs": [[1]]}),
    ],
)
def test_tool_rejects_malformed_input(request_text):
    proc = subprocess.run(
        [sys.executable, str(FK_TOOL)],
        input=request_text,
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert proc.returncode == 1
    assert "mujoco_fk: error" in proc.stderr


def test_tool_reports_links_lost_to_fusing(tmp_path):
    fused = tmp_path / "fused.urdf"
    fused.write_text(URDF.read_text().replace('fusestatic="false"', 'fusestatic="true"'))
    proc = run_tool({"urdf": str(fused), "configs": [{}]})
    assert proc.returncode == 1
    for link in ("FL_foot", "imu", "lidar", "camera_front"):
        assert link in proc.stderr
