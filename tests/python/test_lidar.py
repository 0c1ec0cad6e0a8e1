"""The sim's LiDAR (nodes/mujoco_sim/mujoco_sim/lidar.py): the profile's hemispherical pattern swept
over a scan period, the robot excluded, the report's randomisation and the fault injections; the
scene's true heights; and the shared-memory channel declarations (abot_msgs_py.shm).

.venv/bin/python -m pytest tests/python/test_lidar.py
"""

from __future__ import annotations

import ctypes
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path[:0] = [str(ROOT / "nodes" / "mujoco_sim"), str(ROOT / "msgs" / "python")]

from mujoco_sim import params as sim_params
from mujoco_sim.__main__ import make_sim
from mujoco_sim.lidar import directions, terrain_truth

from abot_msgs_py import shm
from abot_msgs_py.profile import RobotProfile

PROFILE = RobotProfile.load()


def sim_with(lidar: dict, scene: str = "flat", level: int = 0):
    return make_sim(
        sim_params.parse(
            {"params": {"lidar": {"enabled": True, **lidar}, "scene": scene, "scene_level": level}}
        )
    )


def scans(sim, seconds: float) -> list:
    out = []
    for _ in range(round(seconds / 0.005)):
        sim.step_tick(None)
        out.extend(sim.take_scans())
    return out


def in_world(sim, scan) -> np.ndarray:
    """A scan's points in the world, through the LiDAR link's pose now (the robot lies still)."""
    body = sim.model.body(PROFILE.lidar.link).id
    rot = sim.data.xmat[body].reshape(3, 3)
    return scan.points.astype(float) @ rot.T + sim.data.xpos[body]


def test_the_pattern_is_the_profiles_hemisphere():
    rays = directions(PROFILE.lidar)
    assert rays.shape == (900, 96, 3) and PROFILE.lidar.points_per_scan == 86_400
    assert np.allclose(np.linalg.norm(rays, axis=-1), 1.0)
    # Rim ring 90 degrees off the x axis, the last ring on it: a hemisphere about x.
    assert np.allclose(rays[:, 0, 0], 0.0, atol=1e-12) and np.allclose(rays[:, -1], [1.0, 0.0, 0.0])
    assert rays[..., 0].min() >= -1e-12


def test_a_scan_per_period_stamped_mid_sweep_of_the_ground_not_the_robot():
    sim = sim_with({})
    got = scans(sim, 0.3)
    assert [s.seq for s in got] == [0, 1, 2]
    # A sweep over ticks 1..20 (5 ms each): its middle.
    assert [s.stamp_ns for s in got] == [52_500_000, 152_500_000, 252_500_000]
    points = in_world(sim, got[-1])
    assert len(points) > 20_000
    # Flat ground: every return is on the floor (the robot's own geoms are not in the scan).
    assert np.abs(points[:, 2]).max() < 1e-3
    assert got[-1].points.dtype == np.float32


def test_randomisation_dropout_noise_holes_and_delay():
    clean = scans(sim_with({}), 0.2)[-1]
    noisy = scans(sim_with({"seed": 3, "noise": {"dropout": 0.3, "range_sigma_m": 0.01, "holes": 3}}), 0.2)[
        -1
    ]
    assert 0.5 * len(clean.points) < len(noisy.points) < 0.72 * len(clean.points)
    delayed = scans(sim_with({"noise": {"delay_s": 0.05}}), 0.2)
    # Captured at the same times, delivered 50 ms later: one scan fewer within 0.2 s.
    assert [s.stamp_ns for s in delayed] == [52_500_000]


def test_an_extrinsic_error_is_what_the_robot_does_not_know():
    good = scans(sim_with({}), 0.1)[-1]
    sim = sim_with({"noise": {"extrinsic_m": [0.0, 0.0, 0.05]}})
    shifted = scans(sim, 0.1)[-1]
    # The sensor sits 5 cm higher than the URDF says: the floor looks 5 cm lower to the robot.
    assert np.median(in_world(sim, shifted)[:, 2]) == pytest.approx(-0.05, abs=2e-3)
    assert np.median(in_world(sim, good)[:, 2]) == pytest.approx(0.0, abs=1e-3)


def test_fault_injections_stop_nan_empty_and_oversized():
    sim = sim_with({"stop": [0.2, 0.4], "nan_at_s": 0.05, "empty_at_s": 0.45, "oversized_at_s": 0.55})
    got = {round(s.stamp_ns / 1e6): s for s in scans(sim, 0.7)}
    assert sorted(got) == [52, 352, 452, 552, 652]  # the sweeps ending at 0.2 s and 0.3 s are lost
    assert not np.all(np.isfinite(got[52].points))
    assert len(got[452].points) == 0
    assert len(got[552].points) == 10 * len(got[652].points) or len(got[552].points) > 5 * len(
        got[652].points
    )


def test_the_true_terrain_is_the_scenes():
    sim = sim_with({}, scene="stairs_up", level=3)
    truth = terrain_truth(sim.model, sim.data, (0.0, 3.0), (-0.5, 0.5), 0.05)
    row = truth.elevation[truth.ny // 2]
    step = 0.1 + (0.3 - 0.1) * 3 / 9
    assert row[0] == pytest.approx(0.0, abs=1e-6)  # the robot stands here: not in the truth
    assert row[round(1.1 / 0.05)] == pytest.approx(step, abs=1e-5)
    assert row[round(1.4 / 0.05)] == pytest.approx(2 * step, abs=1e-5)


@pytest.mark.parametrize(
    ("lidar", "names"),
    [
        ({"rate_hz": 7.0}, "params.lidar.rate_hz"),
        ({"noise": {"dropout": 1.5}}, "params.lidar.noise.dropout"),
        ({"noise": {"holez": 1}}, "params.lidar.noise.holez"),
        ({"stop": [2.0, 1.0]}, "params.lidar.stop"),
        ({"lens": 1}, "params.lidar.lens"),
    ],
)
def test_bad_lidar_parameters_are_named(lidar: dict, names: str):
    with pytest.raises(sim_params.ParamError, match=names.replace(".", r"\.")):
        sim_params.parse({"params": {"lidar": lidar}})


def test_the_shared_memory_layouts_and_names():
    assert shm.LIDAR_SCAN.service(7) == "abot/domain7/lidar/scan"
    assert (shm.LIDAR_SCAN.element, shm.LIDAR_SCAN.header) == ("abot::LidarPoint", "abot::ScanHeader")
    # The #[repr(C)] layouts of abot_runtime::shm.
    assert ctypes.sizeof(shm.LidarPoint) == 12 and ctypes.alignment(shm.LidarPoint) == 4
    assert ctypes.sizeof(shm.ScanHeader) == 48 and ctypes.alignment(shm.ScanHeader) == 8
    assert [f[0] for f in shm.ScanHeader._fields_] == ["stamp_ns", "seq", "frame"]
